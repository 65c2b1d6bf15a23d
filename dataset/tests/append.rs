//! Recording again appends; a different spec or a second writer is refused.

mod common;

use common::{bits, record, snapshot, spec, temp_dir};
use dataset::{Dataset, DatasetError, DatasetSpec, DatasetWriter};

#[test]
fn recording_again_appends_after_the_last_episode() {
    let dir = temp_dir();
    let mut writer = DatasetWriter::create_or_open(dir.path(), &spec()).unwrap();
    record(&mut writer, "a", "success", 1, 100);
    record(&mut writer, "b", "success", 2, 50);
    drop(writer);

    let mut writer = DatasetWriter::create_or_open(dir.path(), &spec()).unwrap();
    assert_eq!((writer.episode_count(), writer.total_frames()), (2, 150));
    let (index, third) = record(&mut writer, "a", "failure", 3, 70);
    assert_eq!(index, 2);
    drop(writer);

    let ds = Dataset::open(dir.path()).unwrap();
    assert_eq!(ds.episodes().len(), 3);
    assert_eq!(ds.tasks(), ["a", "b"], "a known task keeps its index");
    assert_eq!(ds.total_frames(), 220);
    let e = ds.load(2).unwrap();
    assert_eq!(
        (e.meta.task.as_str(), e.meta.outcome.as_str()),
        ("a", "failure")
    );
    assert_eq!(bits(&e.follower), bits(&third.follower));
    let stats = ds.stats().expect("stats current after append");
    assert_eq!(stats["index"].count, 220);
    assert_eq!(stats["index"].max[0], 219.0);
    let info: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("meta/info.json")).unwrap()).unwrap();
    assert_eq!(
        (
            info["total_episodes"].as_u64(),
            info["total_frames"].as_u64()
        ),
        (Some(3), Some(220))
    );
    assert_eq!(info["splits"]["train"], "0:3");
}

#[test]
fn another_spec_is_refused_and_nothing_changes() {
    let dir = temp_dir();
    let mut writer = DatasetWriter::create_or_open(dir.path(), &spec()).unwrap();
    record(&mut writer, "a", "success", 1, 10);
    drop(writer);
    let before = snapshot(dir.path());
    let others = [
        (
            "robot_type",
            DatasetSpec {
                robot: "other-arm".into(),
                ..spec()
            },
        ),
        (
            "fps",
            DatasetSpec {
                fps: 500.0,
                ..spec()
            },
        ),
        (
            "joint names",
            DatasetSpec {
                joint_names: spec().joint_names[..6].to_vec(),
                ..spec()
            },
        ),
        ("joint names", {
            let mut s = spec();
            s.joint_names[2] = "elbow".into();
            s
        }),
    ];
    for (field, other) in others {
        let err = DatasetWriter::create_or_open(dir.path(), &other).unwrap_err();
        println!("{err}");
        match &err {
            DatasetError::SpecMismatch { field: f, .. } => assert_eq!(f, field),
            e => panic!("expected SpecMismatch on {field}, got {e}"),
        }
        assert!(err.to_string().contains("meta/info.json"), "{err}");
        assert_eq!(
            snapshot(dir.path()),
            before,
            "files changed after refusing {field}"
        );
    }
}

#[test]
fn a_second_writer_is_refused_while_the_first_is_open() {
    let dir = temp_dir();
    let mut first = DatasetWriter::create_or_open(dir.path(), &spec()).unwrap();
    let err = DatasetWriter::create_or_open(dir.path(), &spec()).unwrap_err();
    assert!(matches!(err, DatasetError::Locked { .. }), "{err}");
    // Readers are not blocked and see what is committed.
    record(&mut first, "a", "success", 1, 10);
    assert_eq!(Dataset::open(dir.path()).unwrap().episodes().len(), 1);
    drop(first);
    assert!(DatasetWriter::create_or_open(dir.path(), &spec()).is_ok());
}

#[test]
fn a_dataset_recorded_before_quantiles_and_episode_stats_gets_them_on_reopen() {
    use arrow_array::RecordBatch;
    use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
    use parquet::arrow::ArrowWriter;
    let dir = temp_dir();
    let mut writer = DatasetWriter::create_or_open(dir.path(), &spec()).unwrap();
    record(&mut writer, "a", "success", 1, 300);
    record(&mut writer, "b", "failure", 2, 200);
    drop(writer);
    let want_stats = std::fs::read(dir.path().join("meta/stats.json")).unwrap();
    let want = Dataset::open(dir.path()).unwrap();
    let want_episode: Vec<_> = (0..2).map(|e| want.episode_stats(e).unwrap()).collect();

    // Make it look like an older recording: episodes table without the `stats/` columns,
    // stats.json without quantiles.
    let table = dir.path().join("meta/episodes/chunk-000/file-000.parquet");
    let reader = ParquetRecordBatchReaderBuilder::try_new(std::fs::File::open(&table).unwrap())
        .unwrap()
        .build()
        .unwrap();
    let batch = reader.map(|b| b.unwrap()).next().unwrap();
    let keep: Vec<usize> = (0..batch.num_columns())
        .filter(|&i| !batch.schema().field(i).name().starts_with("stats/"))
        .collect();
    let old: RecordBatch = batch.project(&keep).unwrap();
    let mut out =
        ArrowWriter::try_new(std::fs::File::create(&table).unwrap(), old.schema(), None).unwrap();
    out.write(&old).unwrap();
    out.close().unwrap();
    let mut stats: serde_json::Value = serde_json::from_slice(&want_stats).unwrap();
    for feature in stats.as_object_mut().unwrap().values_mut() {
        for q in ["q01", "q10", "q50", "q90", "q99"] {
            feature.as_object_mut().unwrap().remove(q);
        }
    }
    std::fs::write(
        dir.path().join("meta/stats.json"),
        serde_json::to_vec(&stats).unwrap(),
    )
    .unwrap();
    let old_ds = Dataset::open(dir.path()).expect("an older dataset still reads");
    assert!(
        old_ds.stats().is_none(),
        "stats.json without quantiles is stale"
    );
    assert!(old_ds.episode_stats(0).is_none());

    drop(DatasetWriter::create_or_open(dir.path(), &spec()).unwrap());
    let ds = Dataset::open(dir.path()).unwrap();
    for (e, want) in want_episode.iter().enumerate() {
        assert_eq!(&ds.episode_stats(e).expect("rebuilt"), want, "episode {e}");
    }
    assert_eq!(
        std::fs::read(dir.path().join("meta/stats.json")).unwrap(),
        want_stats,
        "stats.json rebuilt exactly"
    );
}
