//! Checks that a dataset folder written by the host follows LeRobotDataset v3.0: the file
//! layout, `meta/info.json` (codebase version, robot type, fps, totals, path templates,
//! features with their dtypes, shapes and names), `meta/stats.json`, the episodes and tasks
//! tables, and that every data file's Parquet columns are exactly info.json's features.
//! Also reads a data file's columns with the Parquet reader directly, independently of the
//! dataset crate, so values can be compared with what was recorded.

use arrow_array::{Array, FixedSizeListArray, Float32Array, Int64Array, ListArray, StringArray};
use arrow_schema::DataType;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use serde_json::{json, Value};
use std::collections::BTreeSet;
use std::fs::File;
use std::path::Path;

/// What the folder is expected to hold.
pub struct Expected<'a> {
    /// `robot_type` (the robot file's name).
    pub robot: &'a str,
    /// Joint names in the recorded order.
    pub joints: &'a [String],
    /// Recording rate, frames/s.
    pub fps: u64,
    /// Each episode's length in frames, in episode order.
    pub lengths: &'a [usize],
    /// Each episode's task text, in episode order.
    pub tasks: &'a [&'a str],
}

/// A data file's columns as stored: one entry per row (vectors flattened row-major).
#[derive(Debug, Clone, PartialEq)]
pub struct Columns {
    /// `timestamp`, s (float32 as LeRobot stores it).
    pub timestamp: Vec<f32>,
    /// `frame_index`.
    pub frame_index: Vec<i64>,
    /// `episode_index`.
    pub episode_index: Vec<i64>,
    /// `index` (frame index in the whole dataset).
    pub index: Vec<i64>,
    /// `task_index`.
    pub task_index: Vec<i64>,
    /// `observation.state`: follower θ, ω, τ.
    pub state: Vec<f32>,
    /// `action`: leader θ, ω, τ.
    pub action: Vec<f32>,
    /// `observation.command`: follower references and compensation torque.
    pub command: Vec<f32>,
}

fn read_json(path: &Path) -> Value {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_slice(&bytes).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Every file under `dir`, relative, sorted.
fn files(dir: &Path) -> Vec<String> {
    fn walk(base: &Path, at: &Path, out: &mut Vec<String>) {
        let Ok(entries) = std::fs::read_dir(at) else {
            return;
        };
        for e in entries.flatten() {
            let p = e.path();
            if p.is_dir() {
                walk(base, &p, out);
            } else if let Ok(rel) = p.strip_prefix(base) {
                out.push(rel.to_string_lossy().into_owned());
            }
        }
    }
    let mut out = Vec::new();
    walk(dir, dir, &mut out);
    out.sort();
    out
}

/// The feature names LeRobot-style: quantity-major (`joint1.theta`, …, `joint1.omega`, …).
fn feature_names(joints: &[String], quantities: &[&str]) -> Vec<String> {
    quantities
        .iter()
        .flat_map(|q| joints.iter().map(move |j| format!("{j}.{q}")))
        .collect()
}

/// Asserts the whole folder against LeRobotDataset v3.0 and `expected`; prints what it
/// checked.
pub fn check(dir: &Path, expected: &Expected) {
    let n = expected.lengths.len();
    let total: usize = expected.lengths.iter().sum();
    let j = expected.joints.len();

    let mut want: Vec<String> = (0..n)
        .map(|e| format!("data/chunk-{:03}/file-{:03}.parquet", e / 1000, e % 1000))
        .collect();
    want.extend(
        [
            "meta/episodes/chunk-000/file-000.parquet",
            "meta/info.json",
            "meta/stats.json",
            "meta/tasks.parquet",
        ]
        .map(String::from),
    );
    want.sort();
    assert_eq!(files(dir), want, "folder layout");

    let info = read_json(&dir.join("meta/info.json"));
    assert_eq!(info["codebase_version"], "v3.0");
    assert_eq!(info["robot_type"], expected.robot);
    assert!(info["fps"].is_u64(), "fps is an integer: {}", info["fps"]);
    assert_eq!(info["fps"], json!(expected.fps));
    assert_eq!(info["total_episodes"], json!(n));
    assert_eq!(info["total_frames"], json!(total));
    let distinct: BTreeSet<&str> = expected.tasks.iter().copied().collect();
    assert_eq!(info["total_tasks"], json!(distinct.len()));
    assert_eq!(info["chunks_size"], 1000);
    assert_eq!(info["splits"], json!({ "train": format!("0:{n}") }));
    assert_eq!(
        info["data_path"],
        "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    );
    assert_eq!(info["video_path"], Value::Null);

    let features = info["features"].as_object().expect("features object");
    let keys: BTreeSet<&str> = features.keys().map(String::as_str).collect();
    let want_keys: BTreeSet<&str> = [
        "timestamp",
        "frame_index",
        "episode_index",
        "index",
        "task_index",
        "observation.state",
        "action",
        "observation.command",
    ]
    .into_iter()
    .collect();
    assert_eq!(keys, want_keys, "feature names");
    for (name, dtype) in [
        ("timestamp", "float32"),
        ("frame_index", "int64"),
        ("episode_index", "int64"),
        ("index", "int64"),
        ("task_index", "int64"),
    ] {
        assert_eq!(
            features[name],
            json!({"dtype": dtype, "shape": [1], "names": null}),
            "{name}"
        );
    }
    let state_names = feature_names(expected.joints, &["theta", "omega", "tau"]);
    let command_names = feature_names(
        expected.joints,
        &["theta_ref", "omega_ref", "tau_ref", "tau_comp"],
    );
    for (name, names) in [
        ("observation.state", &state_names),
        ("action", &state_names),
        ("observation.command", &command_names),
    ] {
        assert_eq!(features[name]["dtype"], "float32", "{name}");
        assert_eq!(features[name]["shape"], json!([names.len()]), "{name}");
        assert_eq!(features[name]["names"], json!(names), "{name}");
    }
    assert_eq!(state_names.len(), 3 * j);

    // stats.json: min/max/mean/std of every feature's width, counted over every frame.
    let stats = read_json(&dir.join("meta/stats.json"));
    for (name, feature) in features {
        let width = feature["shape"][0].as_u64().expect("shape") as usize;
        for stat in ["min", "max", "mean", "std"] {
            let values = stats[name][stat]
                .as_array()
                .unwrap_or_else(|| panic!("stats {name}.{stat}"));
            assert_eq!(values.len(), width, "stats {name}.{stat}");
            assert!(
                values
                    .iter()
                    .all(|v| v.as_f64().is_some_and(f64::is_finite)),
                "stats {name}.{stat} finite"
            );
        }
        assert_eq!(stats[name]["count"], json!([total]), "stats {name}.count");
    }

    // Tasks table: task texts in task-index order, `task` as the pandas index.
    let (schema, tasks) = table(&dir.join("meta/tasks.parquet"));
    let pandas: Value = serde_json::from_str(&schema.metadata()["pandas"]).expect("pandas");
    assert_eq!(pandas["index_columns"], json!(["task"]));
    let texts = strings(tasks.column_by_name("task").expect("task column"));
    let task_index = |t: &str| texts.iter().position(|x| x == t).expect("task listed") as i64;

    // Episodes table.
    let (schema, episodes) = table(&dir.join("meta/episodes/chunk-000/file-000.parquet"));
    let names: Vec<&str> = schema.fields().iter().map(|f| f.name().as_str()).collect();
    for col in [
        "episode_index",
        "tasks",
        "length",
        "data/chunk_index",
        "data/file_index",
        "dataset_from_index",
        "dataset_to_index",
        "meta/episodes/chunk_index",
        "meta/episodes/file_index",
    ] {
        assert!(
            names.contains(&col),
            "episodes table column {col}: {names:?}"
        );
    }
    let lengths: Vec<usize> = ints(&episodes, "length")
        .iter()
        .map(|&l| l as usize)
        .collect();
    assert_eq!(lengths, expected.lengths, "episode lengths");
    assert_eq!(
        ints(&episodes, "episode_index"),
        (0..n as i64).collect::<Vec<_>>()
    );
    let list = episodes
        .column_by_name("tasks")
        .and_then(|c| c.as_any().downcast_ref::<ListArray>())
        .expect("tasks is a list of strings");
    for (e, t) in expected.tasks.iter().enumerate() {
        assert_eq!(
            strings(&list.value(e)),
            [t.to_string()],
            "episode {e} tasks"
        );
    }

    // Each data file: exactly info.json's features with their dtypes and widths, and the
    // index columns LeRobot expects.
    let mut offset = 0i64;
    for e in 0..n {
        let path = dir.join(format!(
            "data/chunk-{:03}/file-{:03}.parquet",
            e / 1000,
            e % 1000
        ));
        let builder = ParquetRecordBatchReaderBuilder::try_new(
            File::open(&path).unwrap_or_else(|err| panic!("{}: {err}", path.display())),
        )
        .expect("parquet");
        let schema = builder.schema().clone();
        assert_eq!(schema.fields().len(), features.len(), "{}", path.display());
        for (name, feature) in features {
            let field = schema
                .field_with_name(name)
                .unwrap_or_else(|_| panic!("{} has no column {name}", path.display()));
            let width = feature["shape"][0].as_u64().expect("shape") as i32;
            let scalar = match feature["dtype"].as_str() {
                Some("float32") => DataType::Float32,
                Some("int64") => DataType::Int64,
                other => panic!("dtype {other:?}"),
            };
            match field.data_type() {
                DataType::FixedSizeList(item, w) => {
                    assert_eq!((item.data_type(), *w), (&scalar, width), "{name}")
                }
                t => assert_eq!((t, width), (&scalar, 1), "{name}"),
            }
        }
        let c = columns(&path);
        let len = expected.lengths[e];
        assert_eq!(c.frame_index, (0..len as i64).collect::<Vec<_>>());
        assert!(c.episode_index.iter().all(|&x| x == e as i64));
        assert_eq!(c.index, (offset..offset + len as i64).collect::<Vec<_>>());
        let ti = task_index(expected.tasks[e]);
        assert!(c.task_index.iter().all(|&x| x == ti));
        assert!(
            c.timestamp.windows(2).all(|w| w[1] > w[0]),
            "timestamps rise"
        );
        assert_eq!(
            (c.state.len(), c.action.len(), c.command.len()),
            (len * 3 * j, len * 3 * j, len * 4 * j)
        );
        offset += len as i64;
    }
    println!(
        "LeRobotDataset v3.0 checks passed: {n} episodes, {total} frames, {} features, fps {}",
        features.len(),
        expected.fps
    );
}

fn table(path: &Path) -> (arrow_schema::SchemaRef, arrow_array::RecordBatch) {
    let f = File::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let b = ParquetRecordBatchReaderBuilder::try_new(f).expect("parquet");
    let schema = b.schema().clone();
    let batch = b
        .build()
        .expect("reader")
        .next()
        .expect("one batch")
        .expect("batch");
    (schema, batch)
}

fn strings(a: &dyn Array) -> Vec<String> {
    let s = a
        .as_any()
        .downcast_ref::<StringArray>()
        .expect("string column");
    (0..s.len()).map(|i| s.value(i).to_string()).collect()
}

fn ints(batch: &arrow_array::RecordBatch, name: &str) -> Vec<i64> {
    batch
        .column_by_name(name)
        .and_then(|c| c.as_any().downcast_ref::<Int64Array>())
        .unwrap_or_else(|| panic!("int64 column {name}"))
        .values()
        .to_vec()
}

/// Reads a data file's columns with the Parquet reader (all row groups / batches).
pub fn columns(path: &Path) -> Columns {
    let f = File::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let reader = ParquetRecordBatchReaderBuilder::try_new(f)
        .expect("parquet")
        .build()
        .expect("reader");
    let mut c = Columns {
        timestamp: vec![],
        frame_index: vec![],
        episode_index: vec![],
        index: vec![],
        task_index: vec![],
        state: vec![],
        action: vec![],
        command: vec![],
    };
    for batch in reader {
        let batch = batch.expect("batch");
        let floats = |name: &str| -> Vec<f32> {
            let col = batch
                .column_by_name(name)
                .unwrap_or_else(|| panic!("column {name}"));
            let values = match col.as_any().downcast_ref::<FixedSizeListArray>() {
                Some(list) => list.values().clone(),
                None => col.clone(),
            };
            values
                .as_any()
                .downcast_ref::<Float32Array>()
                .unwrap_or_else(|| panic!("float32 column {name}"))
                .values()
                .to_vec()
        };
        c.timestamp.extend(floats("timestamp"));
        c.state.extend(floats("observation.state"));
        c.action.extend(floats("action"));
        c.command.extend(floats("observation.command"));
        c.frame_index.extend(ints(&batch, "frame_index"));
        c.episode_index.extend(ints(&batch, "episode_index"));
        c.index.extend(ints(&batch, "index"));
        c.task_index.extend(ints(&batch, "task_index"));
    }
    c
}
