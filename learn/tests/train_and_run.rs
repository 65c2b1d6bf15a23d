//! End to end on synthetic demonstrations: train the quick preset, save, load with checks,
//! run every planner, and refuse mismatching models naming the file, field and value.
#![cfg(feature = "train")]

use learn::model::{names, Expectation, Model, PlannerKind, MANIFEST_FILE};
use learn::planner::SamplingConfig;
use learn::synthetic::demonstrations as synthetic;
use learn::train::{train_demonstrations, Progress, TrainConfig};
use std::path::PathBuf;

fn temp_dir(tag: &str) -> PathBuf {
    let p = std::env::temp_dir().join(format!("hpm-learn-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&p);
    p
}

fn quick() -> TrainConfig {
    TrainConfig {
        max_epochs: 3,
        batches_per_epoch: 6,
        primitives_per_demo: 4,
        ..TrainConfig::quick()
    }
}

#[test]
fn train_save_load_and_run_every_planner() {
    let data = synthetic(2, 2000);
    let dir = temp_dir("e2e");
    let report = train_demonstrations(&quick(), &data, &dir, Progress::Hidden).expect("trains");
    println!(
        "trained {} networks in {:.1} s, decimation {}",
        report.networks.len(),
        report.seconds,
        report.decimation
    );
    assert_eq!(report.decimation, 40, "1 kHz servo, 40 ms model period");
    // Two episodes of one task: the second is held out, primitives come from the first.
    assert_eq!(report.primitives, 4);
    // Upper LSTM (every run of the quick preset's), baseline, primitives, L-to-F,
    // learning-based.
    let runs = quick().upper_restarts;
    assert!(runs > 1, "the quick preset compares upper-LSTM runs");
    assert_eq!(report.networks.len(), runs + 1 + 4 + 1 + 1);
    assert_eq!(report.upper_scores.len(), runs);
    let best = report
        .upper_scores
        .iter()
        .copied()
        .fold(f64::INFINITY, f64::min);
    assert!(best.is_finite(), "scores {:?}", report.upper_scores);
    assert_eq!(
        report.upper_scores[report.upper_kept_run], best,
        "the best-scored run is kept: {:?}",
        report.upper_scores
    );
    assert!(report
        .networks
        .iter()
        .any(|n| n.name == format!("upper (restart {runs})")));
    for n in &report.networks {
        assert!(n.final_train.is_finite(), "{}: {}", n.name, n.final_train);
    }
    assert!(dir.join("weights.safetensors").exists());
    assert!(dir.join("training.json").exists());
    assert!(
        report.loss_plot.is_some(),
        "warnings: {:?}",
        report.warnings
    );

    let expect = Expectation {
        robot: Some("test-arm".into()),
        joints: Some(2),
        library: None,
    };
    let model = Model::load(&dir, &expect).expect("loads");
    assert_eq!(model.manifest().primitives.len(), 4);
    assert!(model.manifest().residual);
    assert_eq!(model.manifest().demonstrated_speed.len(), 2);
    let traj: Vec<f32> = learn::model::decimate(&data.demos[0].follower, 6, 10, 0);
    let cfg = SamplingConfig::default();
    for kind in [
        PlannerKind::Baseline,
        PlannerKind::Learning,
        PlannerKind::Sampling,
        PlannerKind::Playback,
        PlannerKind::Replay,
    ] {
        let mut p = model.planner(kind, &cfg, Some(&traj)).expect("builds");
        let mut out = vec![0.0f32; 6];
        for k in 0..30 {
            let f = &traj[(k % (traj.len() / 6)) * 6..][..6];
            p.update(f, &mut out).expect("valid input");
            assert!(out.iter().all(|v| v.is_finite()), "{}: {out:?}", p.name());
        }
    }

    // Trained on its own predictions anchored every K steps, the upper LSTM runs anchored at
    // its first step only (`run_anchor_steps` 0); a model from before the field ran as trained.
    let k = model.manifest().upper_rollout;
    assert!(k > 1, "quick preset trains on rollouts, K = {k}");
    assert_eq!(model.manifest().upper_run_anchor, Some(0));
    let reads = |m: &Model| {
        let mut lstm = m.lstm(names::UPPER).expect("upper");
        let n = lstm.inputs();
        (0..2 * k + 1)
            .filter(|&t| {
                let x = vec![t as f32 + 1.0; n];
                lstm.step(&x);
                lstm.input() == x.as_slice()
            })
            .collect::<Vec<_>>()
    };
    assert_eq!(reads(&model), vec![0]);
    let mut before = model.manifest().clone();
    before.upper_run_anchor = None;
    let before = Model::new(before, model.store().clone()).expect("same shapes");
    assert_eq!(reads(&before), vec![0, k, 2 * k]);

    // Refusals name the file, the field and the values.
    let wrong_robot = Expectation {
        robot: Some("crane-x7".into()),
        joints: None,
        library: None,
    };
    let err = Model::load(&dir, &wrong_robot)
        .expect_err("wrong robot")
        .to_string();
    assert!(
        err.contains(MANIFEST_FILE) && err.contains("robot") && err.contains("test-arm"),
        "{err}"
    );
    let wrong_joints = Expectation {
        robot: None,
        joints: Some(7),
        library: None,
    };
    let err = Model::load(&dir, &wrong_joints)
        .expect_err("wrong joints")
        .to_string();
    assert!(
        err.contains("joints") && err.contains('7') && err.contains('2'),
        "{err}"
    );

    // A manifest whose shapes do not match the weights is refused, naming the tensor.
    let mpath = dir.join(MANIFEST_FILE);
    let text = std::fs::read_to_string(&mpath).expect("manifest");
    let mut json: serde_json::Value = serde_json::from_str(&text).expect("json");
    let nets = json["networks"].as_array_mut().expect("networks");
    let base = nets
        .iter_mut()
        .find(|n| n["name"] == "baseline_lower")
        .expect("baseline_lower entry");
    base["shape"]["sizes"][1] = serde_json::json!(33);
    std::fs::write(&mpath, serde_json::to_string(&json).expect("json")).expect("write");
    let err = Model::load(&dir, &Expectation::default())
        .expect_err("bad shape")
        .to_string();
    assert!(
        err.contains("baseline_lower.0.weight") && err.contains("33"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn same_seed_same_weights() {
    let data = synthetic(1, 1500);
    let cfg = TrainConfig {
        max_epochs: 1,
        batches_per_epoch: 3,
        primitives_per_demo: 2,
        train_learning_based: false,
        ..TrainConfig::quick()
    };
    let (a, b) = (temp_dir("seed-a"), temp_dir("seed-b"));
    train_demonstrations(&cfg, &data, &a, Progress::Hidden).expect("trains");
    train_demonstrations(&cfg, &data, &b, Progress::Hidden).expect("trains");
    let wa = std::fs::read(a.join("weights.safetensors")).expect("weights");
    let wb = std::fs::read(b.join("weights.safetensors")).expect("weights");
    assert!(wa == wb, "same seed must give identical weights");
    let _ = std::fs::remove_dir_all(&a);
    let _ = std::fs::remove_dir_all(&b);
}
