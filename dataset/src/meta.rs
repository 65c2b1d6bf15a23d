//! The two meta tables: `meta/tasks.parquet` (task text ↔ task index) and the episodes
//! table `meta/episodes/chunk-000/file-000.parquet` (one row per committed episode). The
//! episodes table is the commit record: an episode exists once its row is there.

use std::collections::HashMap;
use std::fs::File;
use std::path::Path;
use std::sync::Arc;

use arrow_array::builder::{Float64Builder, Int64Builder, ListBuilder, StringBuilder};
use arrow_array::{Array, ArrayRef, Float64Array, Int64Array, ListArray, RecordBatch, StringArray};
use arrow_schema::{DataType, Field, Schema};
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use parquet::arrow::ArrowWriter;
use parquet::basic::Compression;
use parquet::file::properties::{WriterProperties, WriterPropertiesBuilder};

use crate::atomic::write_atomic;
use crate::error::DatasetError;
use crate::layout::{chunk_file, EPISODE_INDEX, TASK_INDEX};
use crate::stats::{widths, Stats, LIST_STATS};

/// Episodes-table column: the episode's outcome (HPM's own, next to LeRobot's columns).
pub(crate) const OUTCOME: &str = "hpm/outcome";

/// Writer properties of every Parquet file: Snappy, LeRobot's codec (its writers pass
/// `compression="snappy"` to pyarrow).
pub(crate) fn parquet_properties() -> WriterPropertiesBuilder {
    WriterProperties::builder().set_compression(Compression::SNAPPY)
}

/// Name of the episodes-table column holding statistic `stat` of `feature` for each
/// episode, as LeRobot's `flatten_dict({"stats": ...})` names it.
pub(crate) fn stats_column(feature: &str, stat: &str) -> String {
    format!("stats/{feature}/{stat}")
}

/// One committed episode as the episodes table records it.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct EpisodeRow {
    /// Episode index (= row of the table = data file number).
    pub index: usize,
    /// Row of the tasks table.
    pub task_index: usize,
    /// Ticks in the episode.
    pub length: usize,
    /// Global `index` of its first row (`dataset_from_index`).
    pub from_index: usize,
    /// Outcome label given at commit.
    pub outcome: String,
    /// The episode's own statistics (`stats/<feature>/<stat>` columns); `None` only when
    /// read from a table written before those columns existed.
    pub stats: Option<Stats>,
}

/// Writes `meta/tasks.parquet` atomically: columns `task_index`, `task`, with pandas
/// metadata making `task` the DataFrame index, as LeRobot's `pd.read_parquet` expects.
pub(crate) fn write_tasks(path: &Path, tasks: &[String]) -> Result<(), DatasetError> {
    let pandas = serde_json::json!({
        "index_columns": ["task"],
        "column_indexes": [{"name": null, "field_name": null, "pandas_type": "unicode",
                            "numpy_type": "object", "metadata": {"encoding": "UTF-8"}}],
        "columns": [
            {"name": TASK_INDEX, "field_name": TASK_INDEX, "pandas_type": "int64",
             "numpy_type": "int64", "metadata": null},
            {"name": "task", "field_name": "task", "pandas_type": "unicode",
             "numpy_type": "object", "metadata": null},
        ],
        "creator": {"library": "hpm-dataset", "version": env!("CARGO_PKG_VERSION")},
        "pandas_version": "2.2.3",
    });
    let schema = Schema::new(vec![
        Field::new(TASK_INDEX, DataType::Int64, true),
        Field::new("task", DataType::Utf8, true),
    ])
    .with_metadata(HashMap::from([("pandas".to_string(), pandas.to_string())]));
    let columns: Vec<ArrayRef> = vec![
        Arc::new(Int64Array::from_iter_values(0..tasks.len() as i64)),
        Arc::new(StringArray::from_iter_values(tasks.iter())),
    ];
    write_table(path, schema, columns)
}

/// Reads `meta/tasks.parquet`: the task texts in task-index order.
pub(crate) fn read_tasks(path: &Path) -> Result<Vec<String>, DatasetError> {
    let file = File::open(path).map_err(|e| DatasetError::io(path, e))?;
    let mut tasks = Vec::new();
    for batch in read_table(path, file)? {
        let index = int_column(path, &batch, TASK_INDEX)?;
        let text = string_column(path, &batch, "task")?;
        for row in 0..batch.num_rows() {
            let want = tasks.len() as i64;
            if index.value(row) != want {
                return Err(DatasetError::invalid(
                    path,
                    format!("{TASK_INDEX} row {want}"),
                    format!("expected {want}, found {}", index.value(row)),
                ));
            }
            tasks.push(text.value(row).to_string());
        }
    }
    Ok(tasks)
}

/// Writes the episodes table atomically with LeRobot v3's columns, each episode's
/// statistics for `joints` joints (`stats/<feature>/<stat>`: list of float64, `count` a
/// list of one int64) and [`OUTCOME`]. Every row must carry its statistics.
pub(crate) fn write_episodes(
    path: &Path,
    rows: &[EpisodeRow],
    tasks: &[String],
    joints: usize,
) -> Result<(), DatasetError> {
    let ints = |f: &dyn Fn(&EpisodeRow) -> usize| -> ArrayRef {
        Arc::new(Int64Array::from_iter_values(
            rows.iter().map(|r| f(r) as i64),
        ))
    };
    let mut task_lists = ListBuilder::new(StringBuilder::new());
    for row in rows {
        let text = tasks.get(row.task_index).ok_or_else(|| {
            DatasetError::invalid(
                path,
                "tasks",
                format!("task index {} unknown", row.task_index),
            )
        })?;
        task_lists.values().append_value(text);
        task_lists.append(true);
    }
    let task_lists: ArrayRef = Arc::new(task_lists.finish());
    let int = |name: &str| Field::new(name, DataType::Int64, true);
    let schema = Schema::new(vec![
        int(EPISODE_INDEX),
        Field::new("tasks", task_lists.data_type().clone(), true),
        int("length"),
        int("data/chunk_index"),
        int("data/file_index"),
        int("dataset_from_index"),
        int("dataset_to_index"),
        int("meta/episodes/chunk_index"),
        int("meta/episodes/file_index"),
        Field::new(OUTCOME, DataType::Utf8, true),
    ]);
    let mut columns: Vec<ArrayRef> = vec![
        ints(&|r| r.index),
        task_lists,
        ints(&|r| r.length),
        ints(&|r| chunk_file(r.index).0),
        ints(&|r| chunk_file(r.index).1),
        ints(&|r| r.from_index),
        ints(&|r| r.from_index + r.length),
        ints(&|_| 0),
        ints(&|_| 0),
        Arc::new(StringArray::from_iter_values(
            rows.iter().map(|r| &r.outcome),
        )),
    ];
    let mut fields: Vec<Field> = schema.fields().iter().map(|f| f.as_ref().clone()).collect();
    let stats: Vec<&Stats> = rows
        .iter()
        .map(|r| {
            r.stats.as_ref().ok_or_else(|| {
                DatasetError::invalid(path, "stats", format!("episode {} has none", r.index))
            })
        })
        .collect::<Result<_, _>>()?;
    for (feature, _) in widths(joints) {
        for stat in LIST_STATS {
            let mut lists = ListBuilder::new(Float64Builder::new());
            for s in &stats {
                lists
                    .values()
                    .append_slice(&s.list(feature, stat).unwrap_or_default());
                lists.append(true);
            }
            let array: ArrayRef = Arc::new(lists.finish());
            fields.push(Field::new(
                stats_column(feature, stat),
                array.data_type().clone(),
                true,
            ));
            columns.push(array);
            if stat == "std" {
                let mut counts = ListBuilder::new(Int64Builder::new());
                for s in &stats {
                    counts.values().append_value(s.count() as i64);
                    counts.append(true);
                }
                let array: ArrayRef = Arc::new(counts.finish());
                fields.push(Field::new(
                    stats_column(feature, "count"),
                    array.data_type().clone(),
                    true,
                ));
                columns.push(array);
            }
        }
    }
    write_table(path, Schema::new(fields), columns)
}

/// Episode `row`'s statistics from the `stats/...` columns of `batch` (row `r` of it).
fn row_stats(
    path: &Path,
    batch: &RecordBatch,
    r: usize,
    row: usize,
    joints: usize,
) -> Result<Stats, DatasetError> {
    let cell = |feature: &str, stat: &str| -> Result<ArrayRef, DatasetError> {
        let name = stats_column(feature, stat);
        let list = batch
            .column_by_name(&name)
            .and_then(|c| c.as_any().downcast_ref::<ListArray>())
            .filter(|c| c.is_valid(r))
            .ok_or_else(|| {
                DatasetError::invalid(
                    path,
                    format!("{name} row {row}"),
                    "missing, null or not a list",
                )
            })?;
        Ok(list.value(r))
    };
    let list = |feature: &'static str, stat: &'static str, width: usize| {
        let values = cell(feature, stat)?;
        match values.as_any().downcast_ref::<Float64Array>() {
            Some(v) if v.len() == width && v.null_count() == 0 => Ok(v.values().to_vec()),
            _ => Err(DatasetError::invalid(
                path,
                format!("{} row {row}", stats_column(feature, stat)),
                format!(
                    "expected {width} float64 values, found {} of {}",
                    values.len(),
                    values.data_type()
                ),
            )),
        }
    };
    let count = |feature: &'static str| {
        let values = cell(feature, "count")?;
        match values.as_any().downcast_ref::<Int64Array>() {
            Some(v) if v.len() == 1 && v.null_count() == 0 && v.value(0) >= 0 => {
                Ok(v.value(0) as u64)
            }
            _ => Err(DatasetError::invalid(
                path,
                format!("{} row {row}", stats_column(feature, "count")),
                format!("expected [n] (int64), found {values:?}"),
            )),
        }
    };
    Stats::from_lookup(joints, list, count, |field, problem| {
        DatasetError::invalid(path, format!("stats/{field} row {row}"), problem)
    })
}

/// Reads and checks the episodes table against the task list: rows in episode order,
/// data files where the layout puts them, frame ranges contiguous from 0, one known task each.
/// `file` is the table opened beforehand (so a concurrent writer's later tasks are visible).
pub(crate) fn read_episodes(
    path: &Path,
    file: File,
    tasks: &[String],
    joints: usize,
) -> Result<Vec<EpisodeRow>, DatasetError> {
    let mut rows: Vec<EpisodeRow> = Vec::new();
    let probe = stats_column(crate::layout::STATE, "mean");
    for batch in read_table(path, file)? {
        // Tables written before per-episode statistics have none of their columns.
        let has_stats = batch.column_by_name(&probe).is_some();
        let episode = int_column(path, &batch, EPISODE_INDEX)?;
        let length = int_column(path, &batch, "length")?;
        let chunk = int_column(path, &batch, "data/chunk_index")?;
        let file = int_column(path, &batch, "data/file_index")?;
        let from = int_column(path, &batch, "dataset_from_index")?;
        let to = int_column(path, &batch, "dataset_to_index")?;
        let outcome = string_column(path, &batch, OUTCOME)?;
        let task_lists = batch
            .column_by_name("tasks")
            .and_then(|c| c.as_any().downcast_ref::<ListArray>())
            .ok_or_else(|| DatasetError::invalid(path, "tasks", "missing or not a list"))?;
        for r in 0..batch.num_rows() {
            let index = rows.len();
            let from_index = rows.last().map_or(0, |p| p.from_index + p.length);
            let (want_chunk, want_file) = chunk_file(index);
            let checks = [
                (EPISODE_INDEX, episode.value(r), index as i64),
                ("data/chunk_index", chunk.value(r), want_chunk as i64),
                ("data/file_index", file.value(r), want_file as i64),
                ("dataset_from_index", from.value(r), from_index as i64),
                (
                    "dataset_to_index",
                    to.value(r),
                    from.value(r) + length.value(r),
                ),
            ];
            for (name, found, want) in checks {
                if found != want {
                    return Err(DatasetError::invalid(
                        path,
                        format!("{name} row {index}"),
                        format!("expected {want}, found {found}"),
                    ));
                }
            }
            if length.value(r) <= 0 {
                return Err(DatasetError::invalid(
                    path,
                    format!("length row {index}"),
                    format!("{} is not positive", length.value(r)),
                ));
            }
            let list = task_lists.value(r);
            let texts = list.as_any().downcast_ref::<StringArray>();
            let task = match texts {
                Some(t) if t.len() == 1 && t.null_count() == 0 => t.value(0),
                _ => {
                    return Err(DatasetError::invalid(
                        path,
                        format!("tasks row {index}"),
                        format!("expected one task text, found {} entries", list.len()),
                    ))
                }
            };
            let task_index = tasks.iter().position(|t| t == task).ok_or_else(|| {
                DatasetError::invalid(
                    path,
                    format!("tasks row {index}"),
                    format!("{task:?} is not in meta/tasks.parquet"),
                )
            })?;
            let stats = if has_stats {
                let stats = row_stats(path, &batch, r, index, joints)?;
                if stats.count() != length.value(r) as u64 {
                    return Err(DatasetError::invalid(
                        path,
                        format!("{} row {index}", stats_column(EPISODE_INDEX, "count")),
                        format!("[{}], but length is {}", stats.count(), length.value(r)),
                    ));
                }
                Some(stats)
            } else {
                None
            };
            rows.push(EpisodeRow {
                index,
                task_index,
                length: length.value(r) as usize,
                from_index,
                outcome: outcome.value(r).to_string(),
                stats,
            });
        }
    }
    Ok(rows)
}

/// Writes one record batch as a Parquet file, atomically.
fn write_table(path: &Path, schema: Schema, columns: Vec<ArrayRef>) -> Result<(), DatasetError> {
    let schema = Arc::new(schema);
    let batch =
        RecordBatch::try_new(schema.clone(), columns).map_err(|source| DatasetError::Arrow {
            path: path.into(),
            source,
        })?;
    write_atomic(path, |file| {
        let props = parquet_properties().build();
        let mut writer = ArrowWriter::try_new(&mut *file, schema, Some(props))
            .map_err(|e| DatasetError::parquet(path, e))?;
        writer
            .write(&batch)
            .map_err(|e| DatasetError::parquet(path, e))?;
        writer.close().map_err(|e| DatasetError::parquet(path, e))?;
        Ok(())
    })
}

/// Reads a whole Parquet file (opened as `file`, named `path`) into record batches.
fn read_table(path: &Path, file: File) -> Result<Vec<RecordBatch>, DatasetError> {
    let reader = ParquetRecordBatchReaderBuilder::try_new(file)
        .and_then(|b| b.build())
        .map_err(|e| DatasetError::parquet(path, e))?;
    reader
        .collect::<Result<Vec<_>, _>>()
        .map_err(|source| DatasetError::Arrow {
            path: path.into(),
            source,
        })
}

/// Non-null int64 column `name`.
fn int_column<'b>(
    path: &Path,
    batch: &'b RecordBatch,
    name: &str,
) -> Result<&'b Int64Array, DatasetError> {
    batch
        .column_by_name(name)
        .and_then(|c| c.as_any().downcast_ref::<Int64Array>())
        .filter(|c| c.null_count() == 0)
        .ok_or_else(|| DatasetError::invalid(path, name, "missing, not int64, or has nulls"))
}

/// Non-null UTF-8 column `name`.
fn string_column<'b>(
    path: &Path,
    batch: &'b RecordBatch,
    name: &str,
) -> Result<&'b StringArray, DatasetError> {
    batch
        .column_by_name(name)
        .and_then(|c| c.as_any().downcast_ref::<StringArray>())
        .filter(|c| c.null_count() == 0)
        .ok_or_else(|| DatasetError::invalid(path, name, "missing, not a string, or has nulls"))
}
