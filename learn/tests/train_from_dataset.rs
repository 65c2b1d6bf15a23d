//! `train` reads a real dataset folder (written with the dataset crate), filters by outcome
//! and records the robot, joints and dataset hash in the manifest.
#![cfg(feature = "train")]

use dataset::{DatasetSpec, DatasetWriter, Tick};
use learn::model::{Expectation, Model};
use learn::synthetic::demonstrations;
use learn::train::{train, Progress, TrainConfig};

#[test]
fn trains_from_a_dataset_folder() {
    let root = std::env::temp_dir().join(format!("hpm-learn-ds-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let (ds_dir, model_dir) = (root.join("data"), root.join("model"));
    let synth = demonstrations(3, 1500);
    let spec = DatasetSpec {
        robot: "test-arm".into(),
        joint_names: synth.joint_names.clone(),
        fps: 1000.0,
    };
    let d = synth.dim();
    let command = vec![0.0f32; 4 * synth.joint_names.len()];
    {
        let mut w = DatasetWriter::create_or_open(&ds_dir, &spec).expect("dataset");
        for (k, demo) in synth.demos.iter().enumerate() {
            let mut ep = w.begin_episode("reach");
            for (t, (f, l)) in demo
                .follower
                .chunks_exact(d)
                .zip(demo.leader.chunks_exact(d))
                .enumerate()
            {
                ep.push(&Tick {
                    timestamp: t as f64 / 1000.0,
                    follower: f,
                    leader: l,
                    command: &command,
                })
                .expect("tick");
            }
            ep.commit(if k == 1 { "failure" } else { "success" })
                .expect("commit");
        }
    }
    let cfg = TrainConfig {
        max_epochs: 1,
        batches_per_epoch: 2,
        primitives_per_demo: 2,
        train_learning_based: false,
        outcomes: vec!["success".into()],
        ..TrainConfig::quick()
    };
    let report = train(&cfg, &ds_dir, &model_dir, Progress::Hidden).expect("trains");
    // Two successful episodes of one task: the second is held out for validation, the
    // first is cut into the primitives.
    assert_eq!(report.primitives, 2, "1 training episode × 2 primitives");
    assert_eq!(m_validation(&model_dir), vec![2]);
    let model = Model::load(
        &model_dir,
        &Expectation {
            robot: Some("test-arm".into()),
            joints: Some(2),
            library: None,
        },
    )
    .expect("loads");
    let m = model.manifest();
    assert_eq!(m.dataset.episodes, vec![0, 2], "the failure is left out");
    assert_eq!(
        m.dataset.hash,
        dataset::dataset_hash(&ds_dir).expect("hash")
    );
    assert_eq!(m.joint_names, synth.joint_names);
    let none = TrainConfig {
        outcomes: vec!["timeout".into()],
        ..cfg
    };
    let err = train(&none, &ds_dir, &root.join("m2"), Progress::Hidden).expect_err("no episode");
    assert!(err.to_string().contains("no episode"), "{err}");
    let _ = std::fs::remove_dir_all(&root);
}

/// The held-out episodes a model directory's manifest lists.
fn m_validation(dir: &std::path::Path) -> Vec<usize> {
    Model::load(dir, &Expectation::default())
        .expect("loads")
        .manifest()
        .dataset
        .validation_episodes
        .clone()
}
