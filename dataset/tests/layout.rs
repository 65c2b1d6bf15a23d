//! The folder layout and `meta/info.json` schema match LeRobotDataset v3.0: field names,
//! dtypes, shapes, fps, path templates, totals; the Parquet columns agree with info.json.

mod common;

use std::fs::File;
use std::path::PathBuf;

use arrow_array::{Array, Int64Array, ListArray, StringArray};
use arrow_schema::DataType;
use common::{record, snapshot, spec, temp_dir};
use dataset::DatasetWriter;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use serde_json::{json, Value};

fn read_json(path: PathBuf) -> Value {
    serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
}

#[test]
fn folder_and_info_json_follow_lerobot_v3() {
    let dir = temp_dir();
    let mut writer = DatasetWriter::create_or_open(dir.path(), &spec()).unwrap();
    record(&mut writer, "right-to-left", "success", 1, 300);
    record(&mut writer, "right-to-left", "failure", 2, 200);
    drop(writer);

    let files: Vec<String> = snapshot(dir.path())
        .keys()
        .map(|p| p.to_string_lossy().into_owned())
        .collect();
    assert_eq!(
        files,
        [
            "data/chunk-000/file-000.parquet",
            "data/chunk-000/file-001.parquet",
            "meta/episodes/chunk-000/file-000.parquet",
            "meta/info.json",
            "meta/stats.json",
            "meta/tasks.parquet",
        ]
    );

    let info = read_json(dir.path().join("meta/info.json"));
    assert_eq!(info["codebase_version"], "v3.0");
    assert_eq!(info["robot_type"], "crane-x7-like");
    assert_eq!(info["fps"], json!(1000));
    assert!(
        info["fps"].is_u64(),
        "fps is an integer, as LeRobot stores it"
    );
    assert_eq!(info["total_episodes"], 2);
    assert_eq!(info["total_frames"], 500);
    assert_eq!(info["total_tasks"], 1);
    assert_eq!(info["chunks_size"], 1000);
    assert_eq!(info["data_files_size_in_mb"], 100);
    assert_eq!(info["video_files_size_in_mb"], 500);
    assert_eq!(info["splits"], json!({"train": "0:2"}));
    assert_eq!(
        info["data_path"],
        "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    );
    assert_eq!(info["video_path"], Value::Null);

    let features = info["features"].as_object().unwrap();
    let mut keys: Vec<&str> = features.keys().map(String::as_str).collect();
    keys.sort();
    assert_eq!(
        keys,
        [
            "action",
            "episode_index",
            "frame_index",
            "index",
            "observation.command",
            "observation.state",
            "task_index",
            "timestamp"
        ]
    );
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
    let names = |f: &str| -> Vec<String> {
        features[f]["names"]
            .as_array()
            .unwrap()
            .iter()
            .map(|n| n.as_str().unwrap().to_string())
            .collect()
    };
    for (name, width, first, last) in [
        ("observation.state", 21, "joint1.theta", "joint7.tau"),
        ("action", 21, "joint1.theta", "joint7.tau"),
        (
            "observation.command",
            28,
            "joint1.theta_ref",
            "joint7.tau_comp",
        ),
    ] {
        assert_eq!(features[name]["dtype"], "float32", "{name}");
        assert_eq!(features[name]["shape"], json!([width]), "{name}");
        let n = names(name);
        assert_eq!(n.len(), width, "{name}");
        assert_eq!(
            (n[0].as_str(), n[width - 1].as_str()),
            (first, last),
            "{name}"
        );
    }
    assert_eq!(names("observation.state")[7], "joint1.omega");
    assert_eq!(names("observation.command")[21], "joint1.tau_comp");

    // The data_path template, filled in for episode 1, names its file.
    let template = info["data_path"].as_str().unwrap();
    let filled = template
        .replace("{chunk_index:03d}", "000")
        .replace("{file_index:03d}", "001");
    assert!(dir.path().join(filled).is_file());

    // Each data file has exactly info.json's features, with matching dtypes and shapes.
    let data = File::open(dir.path().join("data/chunk-000/file-001.parquet")).unwrap();
    let builder = ParquetRecordBatchReaderBuilder::try_new(data).unwrap();
    let schema = builder.schema().clone();
    assert_eq!(schema.fields().len(), features.len());
    for (name, feature) in features {
        let field = schema.field_with_name(name).unwrap();
        let width = feature["shape"][0].as_u64().unwrap() as i32;
        let scalar = match feature["dtype"].as_str().unwrap() {
            "float32" => DataType::Float32,
            "int64" => DataType::Int64,
            other => panic!("dtype {other}"),
        };
        match field.data_type() {
            DataType::FixedSizeList(item, w) => {
                assert_eq!((item.data_type(), *w), (&scalar, width), "{name}")
            }
            t => assert_eq!((t, width), (&scalar, 1), "{name}"),
        }
    }
    let kv = builder
        .metadata()
        .file_metadata()
        .key_value_metadata()
        .unwrap();
    assert!(kv
        .iter()
        .any(|k| k.key == "hpm.task" && k.value.as_deref() == Some("right-to-left")));
    let batch = builder.build().unwrap().next().unwrap().unwrap();
    assert_eq!(batch.num_rows(), 200);
    let column = |n: &str| {
        batch
            .column_by_name(n)
            .unwrap()
            .as_any()
            .downcast_ref::<Int64Array>()
            .unwrap()
            .clone()
    };
    assert_eq!(column("episode_index").value(0), 1);
    assert_eq!(column("index").value(0), 300);
    assert_eq!(column("index").value(199), 499);
    assert_eq!(column("frame_index").value(199), 199);
}

#[test]
fn meta_tables_and_stats_follow_lerobot_v3() {
    let dir = temp_dir();
    let mut writer = DatasetWriter::create_or_open(dir.path(), &spec()).unwrap();
    record(&mut writer, "a", "success", 1, 30);
    record(&mut writer, "b", "failure", 2, 20);
    drop(writer);

    let table = |rel: &str| {
        let f = File::open(dir.path().join(rel)).unwrap();
        let b = ParquetRecordBatchReaderBuilder::try_new(f).unwrap();
        let schema = b.schema().clone();
        let batch = b.build().unwrap().next().unwrap().unwrap();
        (schema, batch)
    };
    let (schema, episodes) = table("meta/episodes/chunk-000/file-000.parquet");
    let names: Vec<&str> = schema.fields().iter().map(|f| f.name().as_str()).collect();
    assert_eq!(
        names[..10],
        [
            "episode_index",
            "tasks",
            "length",
            "data/chunk_index",
            "data/file_index",
            "dataset_from_index",
            "dataset_to_index",
            "meta/episodes/chunk_index",
            "meta/episodes/file_index",
            "hpm/outcome"
        ]
    );
    let ints = |n: &str| -> Vec<i64> {
        episodes
            .column_by_name(n)
            .unwrap()
            .as_any()
            .downcast_ref::<Int64Array>()
            .unwrap()
            .values()
            .to_vec()
    };
    assert_eq!(ints("episode_index"), [0, 1]);
    assert_eq!(ints("length"), [30, 20]);
    assert_eq!(ints("dataset_from_index"), [0, 30]);
    assert_eq!(ints("dataset_to_index"), [30, 50]);
    assert_eq!(ints("data/file_index"), [0, 1]);
    let tasks = episodes
        .column_by_name("tasks")
        .unwrap()
        .as_any()
        .downcast_ref::<ListArray>()
        .unwrap();
    let second = tasks.value(1);
    assert_eq!(
        second
            .as_any()
            .downcast_ref::<StringArray>()
            .unwrap()
            .value(0),
        "b"
    );

    let (schema, tasks) = table("meta/tasks.parquet");
    let pandas: Value = serde_json::from_str(&schema.metadata()["pandas"]).unwrap();
    assert_eq!(
        pandas["index_columns"],
        json!(["task"]),
        "task is the DataFrame index"
    );
    let text = tasks
        .column_by_name("task")
        .unwrap()
        .as_any()
        .downcast_ref::<StringArray>()
        .unwrap();
    assert_eq!((text.value(0), text.value(1)), ("a", "b"));

    let info = read_json(dir.path().join("meta/info.json"));
    let stats = read_json(dir.path().join("meta/stats.json"));
    let list_stats = [
        "min", "max", "mean", "std", "q01", "q10", "q50", "q90", "q99",
    ];
    let features = info["features"].as_object().unwrap();
    for (name, feature) in features {
        let width = feature["shape"][0].as_u64().unwrap() as usize;
        for stat in list_stats {
            let values = stats[name][stat]
                .as_array()
                .unwrap_or_else(|| panic!("{name}.{stat}"));
            assert_eq!(values.len(), width, "{name}.{stat}");
            // The episodes table: one list of `width` float64 per episode, LeRobot's names.
            let column = format!("stats/{name}/{stat}");
            let lists = episodes
                .column_by_name(&column)
                .unwrap_or_else(|| panic!("{column} missing"))
                .as_any()
                .downcast_ref::<ListArray>()
                .unwrap_or_else(|| panic!("{column} not a list"));
            assert_eq!(lists.value_type(), DataType::Float64, "{column} item type");
            assert_eq!((lists.value(0).len(), lists.value(1).len()), (width, width));
        }
        assert_eq!(stats[name]["count"], json!([50]), "{name}.count");
        let counts = episodes
            .column_by_name(&format!("stats/{name}/count"))
            .unwrap()
            .as_any()
            .downcast_ref::<ListArray>()
            .unwrap();
        let count = |row: usize| {
            counts
                .value(row)
                .as_any()
                .downcast_ref::<Int64Array>()
                .unwrap()
                .values()
                .to_vec()
        };
        assert_eq!((count(0), count(1)), (vec![30], vec![20]), "{name} counts");
    }
    // Every feature with every statistic, nothing else.
    assert_eq!(names.len(), 10 + features.len() * (list_stats.len() + 1));
}

#[test]
fn every_parquet_file_is_snappy_compressed() {
    use parquet::basic::Compression;
    use parquet::file::reader::{FileReader, SerializedFileReader};
    let dir = temp_dir();
    let mut writer = DatasetWriter::create_or_open(dir.path(), &spec()).unwrap();
    record(&mut writer, "a", "success", 1, 500);
    drop(writer);
    for rel in [
        "data/chunk-000/file-000.parquet",
        "meta/episodes/chunk-000/file-000.parquet",
        "meta/tasks.parquet",
    ] {
        let reader = SerializedFileReader::new(File::open(dir.path().join(rel)).unwrap()).unwrap();
        for group in reader.metadata().row_groups() {
            for column in group.columns() {
                assert_eq!(
                    column.compression(),
                    Compression::SNAPPY,
                    "{rel} column {}",
                    column.column_path()
                );
            }
        }
    }
}

#[test]
fn an_empty_dataset_is_complete_and_reopens() {
    let dir = temp_dir();
    drop(DatasetWriter::create_or_open(dir.path(), &spec()).unwrap());
    let ds = dataset::Dataset::open(dir.path()).unwrap();
    assert_eq!((ds.episodes().len(), ds.total_frames()), (0, 0));
    let info = read_json(dir.path().join("meta/info.json"));
    assert_eq!(
        (info["total_episodes"].clone(), info["splits"].clone()),
        (json!(0), json!({}))
    );
}
