//! The two meta tables: `meta/tasks.parquet` (task text ↔ task index) and the episodes
//! table `meta/episodes/chunk-000/file-000.parquet` (one row per committed episode). The
//! episodes table is the commit record: an episode exists once its row is there.

use std::collections::HashMap;
use std::fs::File;
use std::path::Path;
use std::sync::Arc;

use arrow_array::builder::{ListBuilder, StringBuilder};
use arrow_array::{Array, ArrayRef, Int64Array, ListArray, RecordBatch, StringArray};
use arrow_schema::{DataType, Field, Schema};
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use parquet::arrow::ArrowWriter;

use crate::atomic::write_atomic;
use crate::error::DatasetError;
use crate::layout::{chunk_file, EPISODE_INDEX, TASK_INDEX};

/// Episodes-table column: the episode's outcome (HPM's own, next to LeRobot's columns).
pub(crate) const OUTCOME: &str = "hpm/outcome";

/// One committed episode as the episodes table records it.
#[derive(Debug, Clone, PartialEq, Eq)]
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

/// Writes the episodes table atomically with LeRobot v3's columns plus [`OUTCOME`].
pub(crate) fn write_episodes(
    path: &Path,
    rows: &[EpisodeRow],
    tasks: &[String],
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
    let columns: Vec<ArrayRef> = vec![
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
    write_table(path, schema, columns)
}

/// Reads and checks the episodes table against the task list: rows in episode order,
/// data files where the layout puts them, frame ranges contiguous from 0, one known task each.
/// `file` is the table opened beforehand (so a concurrent writer's later tasks are visible).
pub(crate) fn read_episodes(
    path: &Path,
    file: File,
    tasks: &[String],
) -> Result<Vec<EpisodeRow>, DatasetError> {
    let mut rows: Vec<EpisodeRow> = Vec::new();
    for batch in read_table(path, file)? {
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
            rows.push(EpisodeRow {
                index,
                task_index,
                length: length.value(r) as usize,
                from_index,
                outcome: outcome.value(r).to_string(),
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
        let mut writer = ArrowWriter::try_new(&mut *file, schema, None)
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
