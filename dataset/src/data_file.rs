//! One episode's data file, `data/chunk-CCC/file-FFF.parquet`: one row per tick with
//! LeRobot's index columns and HPM's three float32 vector features.

use std::fs::File;
use std::path::Path;
use std::sync::Arc;

use arrow_array::{Array, ArrayRef, FixedSizeListArray, Float32Array, Int64Array, RecordBatch};
use arrow_schema::{DataType, Field, Schema};
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use parquet::arrow::ArrowWriter;
use parquet::file::metadata::KeyValue;
use parquet::file::reader::{FileReader, SerializedFileReader};
use parquet::schema::types::ColumnPath;

use crate::atomic::write_atomic;
use crate::error::DatasetError;
use crate::layout::{
    ACTION, COMMAND, EPISODE_INDEX, FRAME_INDEX, INDEX, KV_OUTCOME, KV_TASK, STATE, TASK_INDEX,
    TIMESTAMP,
};

/// The per-tick values of one episode, column-major by feature, rows contiguous.
#[derive(Debug, Clone, Default, PartialEq)]
pub(crate) struct Columns {
    /// Seconds since the episode start, one per tick.
    pub timestamps: Vec<f32>,
    /// Follower state rows, `3J` values per tick.
    pub follower: Vec<f32>,
    /// Leader state rows, `3J` values per tick.
    pub leader: Vec<f32>,
    /// Command rows, `4J` values per tick.
    pub command: Vec<f32>,
}

impl Columns {
    /// Number of ticks.
    pub fn len(&self) -> usize {
        self.timestamps.len()
    }
}

/// Where an episode sits in the dataset; every row of its data file repeats it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Placement {
    /// Episode index (= file number).
    pub episode: usize,
    /// Row of `meta/tasks.parquet`.
    pub task_index: usize,
    /// Global `index` of the episode's first row.
    pub from_index: usize,
}

/// A data file read back: its columns, placement and the task/outcome it carries.
#[derive(Debug, Clone)]
pub(crate) struct DataFile {
    /// The tick values.
    pub columns: Columns,
    /// Episode, task index and first global index, checked constant/contiguous.
    pub placement: Placement,
    /// `hpm.task` key-value metadata, if present.
    pub task: Option<String>,
    /// `hpm.outcome` key-value metadata, if present.
    pub outcome: Option<String>,
}

/// Column kinds of a data file, in order.
fn schema(joints: usize) -> Schema {
    let list = |width: usize| {
        DataType::FixedSizeList(
            Arc::new(Field::new("item", DataType::Float32, true)),
            width as i32,
        )
    };
    Schema::new(vec![
        Field::new(STATE, list(3 * joints), true),
        Field::new(ACTION, list(3 * joints), true),
        Field::new(COMMAND, list(4 * joints), true),
        Field::new(TIMESTAMP, DataType::Float32, true),
        Field::new(FRAME_INDEX, DataType::Int64, true),
        Field::new(EPISODE_INDEX, DataType::Int64, true),
        Field::new(INDEX, DataType::Int64, true),
        Field::new(TASK_INDEX, DataType::Int64, true),
    ])
}

/// Writes an episode's data file at `path` atomically (temp + fsync + rename + dir fsync).
pub(crate) fn write(
    path: &Path,
    joints: usize,
    placement: Placement,
    task: &str,
    outcome: &str,
    columns: &Columns,
) -> Result<(), DatasetError> {
    let n = columns.len();
    let schema = Arc::new(schema(joints));
    let arrow_err = |source| DatasetError::Arrow {
        path: path.into(),
        source,
    };
    let list = |values: &[f32], width: usize| -> Result<ArrayRef, DatasetError> {
        let item = Arc::new(Field::new("item", DataType::Float32, true));
        let values: ArrayRef = Arc::new(Float32Array::from(values.to_vec()));
        Ok(Arc::new(
            FixedSizeListArray::try_new(item, width as i32, values, None).map_err(arrow_err)?,
        ))
    };
    let constant = |v: usize| -> ArrayRef { Arc::new(Int64Array::from(vec![v as i64; n])) };
    let count_from = |start: usize| -> ArrayRef {
        Arc::new(Int64Array::from_iter_values(
            (start..start + n).map(|i| i as i64),
        ))
    };
    let arrays: Vec<ArrayRef> = vec![
        list(&columns.follower, 3 * joints)?,
        list(&columns.leader, 3 * joints)?,
        list(&columns.command, 4 * joints)?,
        Arc::new(Float32Array::from(columns.timestamps.clone())),
        count_from(0),
        constant(placement.episode),
        count_from(placement.from_index),
        constant(placement.task_index),
    ];
    let batch = RecordBatch::try_new(schema.clone(), arrays).map_err(arrow_err)?;
    // Dictionary encoding only where values repeat (constant per file); float telemetry
    // and counters would only pay for a failed dictionary attempt.
    let props = crate::meta::parquet_properties()
        .set_dictionary_enabled(false)
        .set_column_dictionary_enabled(ColumnPath::from(EPISODE_INDEX), true)
        .set_column_dictionary_enabled(ColumnPath::from(TASK_INDEX), true)
        .set_key_value_metadata(Some(vec![
            KeyValue::new(KV_TASK.into(), task.to_string()),
            KeyValue::new(KV_OUTCOME.into(), outcome.to_string()),
        ]))
        .build();
    write_atomic(path, |file| {
        let mut writer = ArrowWriter::try_new(&mut *file, schema, Some(props))
            .map_err(|e| DatasetError::parquet(path, e))?;
        writer
            .write(&batch)
            .map_err(|e| DatasetError::parquet(path, e))?;
        writer.close().map_err(|e| DatasetError::parquet(path, e))?;
        Ok(())
    })
}

/// Number of rows of a Parquet file, from its footer only (cheap; fails on a truncated file).
pub(crate) fn row_count(path: &Path) -> Result<usize, DatasetError> {
    let file = File::open(path).map_err(|e| DatasetError::io(path, e))?;
    let reader = SerializedFileReader::new(file).map_err(|e| DatasetError::parquet(path, e))?;
    let rows = reader.metadata().file_metadata().num_rows();
    usize::try_from(rows).map_err(|_| DatasetError::invalid(path, "num_rows", rows.to_string()))
}

/// Reads and checks a data file: exact schema for `joints`, no nulls, finite values,
/// `frame_index` = 0.., `index` contiguous, `episode_index` and `task_index` constant.
pub(crate) fn read(path: &Path, joints: usize) -> Result<DataFile, DatasetError> {
    let file = File::open(path).map_err(|e| DatasetError::io(path, e))?;
    let builder = ParquetRecordBatchReaderBuilder::try_new(file)
        .map_err(|e| DatasetError::parquet(path, e))?;
    let kv = |key: &str| {
        builder
            .metadata()
            .file_metadata()
            .key_value_metadata()
            .and_then(|kvs| kvs.iter().find(|kv| kv.key == key))
            .and_then(|kv| kv.value.clone())
    };
    let (task, outcome) = (kv(KV_TASK), kv(KV_OUTCOME));
    check_schema(path, builder.schema(), &schema(joints))?;
    let reader = builder
        .with_batch_size(64 * 1024)
        .build()
        .map_err(|e| DatasetError::parquet(path, e))?;

    let mut columns = Columns::default();
    let mut frame = Vec::new();
    let mut episode = Vec::new();
    let mut index = Vec::new();
    let mut task_index = Vec::new();
    for batch in reader {
        let batch = batch.map_err(|source| DatasetError::Arrow {
            path: path.into(),
            source,
        })?;
        extend_list(path, &batch, STATE, 3 * joints, &mut columns.follower)?;
        extend_list(path, &batch, ACTION, 3 * joints, &mut columns.leader)?;
        extend_list(path, &batch, COMMAND, 4 * joints, &mut columns.command)?;
        let ts = column::<Float32Array>(path, &batch, TIMESTAMP)?;
        columns.timestamps.extend(ts.values().iter().copied());
        frame.extend(
            column::<Int64Array>(path, &batch, FRAME_INDEX)?
                .values()
                .iter(),
        );
        episode.extend(
            column::<Int64Array>(path, &batch, EPISODE_INDEX)?
                .values()
                .iter(),
        );
        index.extend(column::<Int64Array>(path, &batch, INDEX)?.values().iter());
        task_index.extend(
            column::<Int64Array>(path, &batch, TASK_INDEX)?
                .values()
                .iter(),
        );
    }
    let n = columns.len();
    if n == 0 {
        return Err(DatasetError::invalid(
            path,
            "num_rows",
            "0: an episode has at least one tick",
        ));
    }
    for (name, values, width) in [
        (TIMESTAMP, &columns.timestamps, 1),
        (STATE, &columns.follower, 3 * joints),
        (ACTION, &columns.leader, 3 * joints),
        (COMMAND, &columns.command, 4 * joints),
    ] {
        if let Some(at) = values.iter().position(|v| !v.is_finite()) {
            return Err(DatasetError::invalid(
                path,
                format!("{name}[{}] row {}", at % width, at / width),
                format!("{} is not finite", values[at]),
            ));
        }
    }
    let non_negative = |name: &str, v: i64| {
        usize::try_from(v)
            .map_err(|_| DatasetError::invalid(path, name, format!("{v} is negative")))
    };
    let placement = Placement {
        episode: non_negative(EPISODE_INDEX, episode[0])?,
        task_index: non_negative(TASK_INDEX, task_index[0])?,
        from_index: non_negative(INDEX, index[0])?,
    };
    for row in 0..n {
        let expect = [
            (FRAME_INDEX, frame[row], row as i64),
            (EPISODE_INDEX, episode[row], episode[0]),
            (INDEX, index[row], index[0] + row as i64),
            (TASK_INDEX, task_index[row], task_index[0]),
        ];
        for (name, found, want) in expect {
            if found != want {
                return Err(DatasetError::invalid(
                    path,
                    format!("{name} row {row}"),
                    format!("expected {want}, found {found}"),
                ));
            }
        }
    }
    Ok(DataFile {
        columns,
        placement,
        task,
        outcome,
    })
}

/// Checks that `found` has exactly the fields of `want`, with the same types (child field
/// names and nullability of list items are not compared).
fn check_schema(path: &Path, found: &Schema, want: &Schema) -> Result<(), DatasetError> {
    for field in want.fields() {
        let Ok(got) = found.field_with_name(field.name()) else {
            return Err(DatasetError::invalid(path, field.name(), "column missing"));
        };
        let same = match (field.data_type(), got.data_type()) {
            (DataType::FixedSizeList(_, w), DataType::FixedSizeList(item, v)) => {
                w == v && item.data_type() == &DataType::Float32
            }
            (a, b) => a == b,
        };
        if !same {
            return Err(DatasetError::invalid(
                path,
                field.name(),
                format!("expected {}, found {}", field.data_type(), got.data_type()),
            ));
        }
    }
    if let Some(extra) = found
        .fields()
        .iter()
        .find(|f| want.field_with_name(f.name()).is_err())
    {
        return Err(DatasetError::invalid(
            path,
            extra.name(),
            "column not written by HPM",
        ));
    }
    Ok(())
}

/// The column `name` of `batch` as array type `A`, with no nulls.
fn column<'b, A: Array + 'static>(
    path: &Path,
    batch: &'b RecordBatch,
    name: &str,
) -> Result<&'b A, DatasetError> {
    let array = batch
        .column_by_name(name)
        .ok_or_else(|| DatasetError::invalid(path, name, "column missing"))?;
    if array.null_count() > 0 {
        return Err(DatasetError::invalid(
            path,
            name,
            format!("{} null values", array.null_count()),
        ));
    }
    array.as_any().downcast_ref::<A>().ok_or_else(|| {
        DatasetError::invalid(path, name, format!("unexpected type {}", array.data_type()))
    })
}

/// Appends the rows of fixed-size float32 list column `name` to `out`.
fn extend_list(
    path: &Path,
    batch: &RecordBatch,
    name: &str,
    width: usize,
    out: &mut Vec<f32>,
) -> Result<(), DatasetError> {
    let list = column::<FixedSizeListArray>(path, batch, name)?;
    if list.value_length() as usize != width {
        return Err(DatasetError::invalid(
            path,
            name,
            format!("width {}, expected {width}", list.value_length()),
        ));
    }
    let values = list
        .values()
        .as_any()
        .downcast_ref::<Float32Array>()
        .ok_or_else(|| DatasetError::invalid(path, name, "items are not float32"))?;
    if values.null_count() > 0 {
        return Err(DatasetError::invalid(path, name, "null items"));
    }
    if list.is_empty() {
        return Ok(());
    }
    let start = list.value_offset_at(0);
    let end = start + list.len() * width;
    let slice = values
        .values()
        .get(start..end)
        .ok_or_else(|| DatasetError::invalid(path, name, "item buffer shorter than its rows"))?;
    out.extend_from_slice(slice);
    Ok(())
}
