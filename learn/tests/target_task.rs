//! Training for a target task with primitives from other tasks: the roles of the episodes in
//! the manifest, the primitive table, the stored playback reference, and the refusal of a task
//! the dataset does not have.
#![cfg(feature = "train")]

use dataset::{DatasetSpec, DatasetWriter, Tick};
use learn::model::{decimate, Expectation, Model, PlannerKind};
use learn::planner::SamplingConfig;
use learn::synthetic::demonstrations_of_tasks;
use learn::train::{train, Progress, TrainConfig};
use std::path::{Path, PathBuf};

const TARGET: &str = "validation-two-object";
/// Episode tasks in dataset order: primitives at 0, 1, 3, 4; target at 2 and 5.
const TASKS: [&str; 6] = [
    "pick-place-red",
    "pick-place-blue",
    TARGET,
    "pick-place-green",
    "pick-place-red",
    TARGET,
];

fn temp_dir(tag: &str) -> PathBuf {
    let p = std::env::temp_dir().join(format!("hpm-learn-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&p);
    p
}

/// Writes the synthetic episodes of `TASKS` (1500 ticks each) as a dataset folder.
fn write_dataset(dir: &Path) {
    let synth = demonstrations_of_tasks(&TASKS, 1500);
    let spec = DatasetSpec {
        robot: "test-arm".into(),
        joint_names: synth.joint_names.clone(),
        fps: 1000.0,
    };
    let d = synth.dim();
    let command = vec![0.0f32; 4 * synth.joint_names.len()];
    let mut w = DatasetWriter::create_or_open(dir, &spec).expect("dataset");
    for demo in &synth.demos {
        let mut ep = w.begin_episode(&demo.task);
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
        ep.commit("success").expect("commit");
    }
}

fn small() -> TrainConfig {
    TrainConfig {
        max_epochs: 1,
        batches_per_epoch: 2,
        primitives_per_demo: 2,
        horizon: 1,
        train_learning_based: false,
        target_task: TARGET.into(),
        ..TrainConfig::quick()
    }
}

#[test]
fn target_task_roles_primitive_table_and_playback_reference() {
    let root = temp_dir("target");
    let (ds_dir, model_dir) = (root.join("data"), root.join("model"));
    write_dataset(&ds_dir);

    // Quick preset sizes (fewer batches), with a target task and 3 of 5 primitives in the
    // learning head.
    let cfg = TrainConfig {
        target_task: TARGET.into(),
        learning_primitives: 3,
        // 1.5 s episodes hold 10 segments only with a one-step horizon.
        horizon: 1,
        max_epochs: 6,
        batches_per_epoch: 10,
        ..TrainConfig::quick()
    };
    let report = train(&cfg, &ds_dir, &model_dir, Progress::Hidden).expect("trains");
    println!(
        "quick preset, target `{TARGET}`: {} networks, {} primitives in {:.1} s (a figure: \
         training time is benchmarked, not asserted)",
        report.networks.len(),
        report.primitives,
        report.seconds
    );
    // Episode 4 (red's second) and 5 (the target's second) are held out for validation:
    // primitives come from the 3 primitive episodes that train.
    assert_eq!(
        report.primitives,
        3 * 10,
        "3 training primitive episodes × 10 segments"
    );

    let model = Model::load(&model_dir, &Expectation::default()).expect("loads");
    let m = model.manifest();
    assert_eq!(m.target_task, TARGET);
    assert_eq!(m.roles.target, vec![2, 5]);
    assert_eq!(m.roles.primitive, vec![0, 1, 3, 4]);
    assert_eq!(
        m.roles.primitive_tasks,
        vec!["pick-place-blue", "pick-place-green", "pick-place-red"]
    );
    assert_eq!(m.roles.playback, Some(2));
    assert_eq!(m.dataset.episodes, vec![0, 1, 2, 3, 4, 5]);
    let cited: Vec<usize> = m.primitives.iter().map(|s| s.episode).collect();
    assert!(
        cited.iter().all(|e| m.roles.primitive.contains(e)),
        "segments cite {cited:?}"
    );
    for (e, n) in [(0, 10), (1, 10), (3, 10), (4, 0)] {
        assert_eq!(cited.iter().filter(|&&c| c == e).count(), n, "episode {e}");
    }
    assert_eq!(m.dataset.validation_episodes, vec![4, 5]);
    assert_eq!(m.learning_primitives, vec![0, 10, 20]);
    // Held-out errors beside persistence for the networks with held-out episodes.
    let names: Vec<&str> = report.held_out.iter().map(|r| r.network.as_str()).collect();
    assert!(
        names.starts_with(&[
            "upper",
            "upper (free-run 1 s)",
            "upper (as run)",
            "baseline_lower",
            "l_to_f"
        ]),
        "{names:?}"
    );
    assert!(report
        .held_out
        .iter()
        .all(|r| r.samples > 0 && r.model.len() == m.state_dim()));
    assert_eq!(
        report.primitive_held_out.len(),
        10,
        "red's primitives validate on episode 4"
    );

    // The playback reference is episode 2's follower data, bit for bit.
    let ds = dataset::Dataset::open(&ds_dir).expect("opens");
    let episode = ds.load(2).expect("episode 2");
    let stored = model.playback_reference().expect("a playback reference");
    assert_eq!(stored.len(), episode.follower.len());
    assert!(stored == episode.follower.as_slice(), "reference differs");

    // Playback from the model directory alone equals playback on the explicit trajectory.
    let d = m.state_dim();
    let traj = decimate(&episode.follower, d, m.decimation, 0);
    let sampling = SamplingConfig::default();
    let mut from_model = model
        .planner(PlannerKind::Playback, &sampling, None)
        .expect("playback from the stored reference");
    let mut explicit = model
        .planner(PlannerKind::Playback, &sampling, Some(&traj))
        .expect("playback from a given trajectory");
    let (mut a, mut b) = (vec![0.0f32; d], vec![0.0f32; d]);
    for f in traj.chunks_exact(d).take(20) {
        from_model.update(f, &mut a).expect("valid input");
        explicit.update(f, &mut b).expect("valid input");
        assert_eq!(a, b, "stored and explicit references disagree");
        assert!(a.iter().all(|v| v.is_finite()), "{a:?}");
    }
    // An explicit trajectory overrides the stored one.
    let other = decimate(&ds.load(5).expect("episode 5").follower, d, m.decimation, 0);
    let mut overridden = model
        .planner(PlannerKind::Playback, &sampling, Some(&other))
        .expect("playback");
    let mut c = vec![0.0f32; d];
    let mut differs = false;
    for f in traj.chunks_exact(d).take(20) {
        from_model.update(f, &mut a).expect("valid input");
        overridden.update(f, &mut c).expect("valid input");
        differs |= a != c;
    }
    assert!(differs, "another trajectory must change the commands");

    // Replay sends episode 2's recorded leader, decimated, one step ahead.
    let leader = decimate(&episode.leader, d, m.decimation, 0);
    let mut replay = model
        .planner(PlannerKind::Replay, &sampling, None)
        .expect("replay");
    for (k, f) in traj.chunks_exact(d).take(5).enumerate() {
        replay.update(f, &mut a).expect("valid input");
        let want = &leader[(k + 1) * d..(k + 2) * d];
        for (x, y) in a.iter().zip(want) {
            assert!(
                (x - y).abs() <= 1e-4 * y.abs().max(1.0),
                "step {k}: {x} vs {y}"
            );
        }
    }

    // The learning-based head weighs the 3 selected primitives.
    let learning = model
        .planner(PlannerKind::Learning, &sampling, None)
        .expect("learning");
    assert_eq!(learning.primitive_count(), 3);
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn primitive_tasks_select_and_missing_tasks_are_named() {
    let root = temp_dir("target-err");
    let ds_dir = root.join("data");
    write_dataset(&ds_dir);

    let cfg = TrainConfig {
        primitive_tasks: vec!["pick-place-red".into()],
        ..small()
    };
    let report = train(&cfg, &ds_dir, &root.join("red"), Progress::Hidden).expect("trains");
    assert_eq!(report.roles.primitive, vec![0, 4]);
    // Episode 4 (red's second) is held out: red's primitives come from episode 0.
    assert_eq!(report.primitives, 2);
    let model = Model::load(&root.join("red"), &Expectation::default()).expect("loads");
    let cited: Vec<usize> = model
        .manifest()
        .primitives
        .iter()
        .map(|s| s.episode)
        .collect();
    assert_eq!(cited, vec![0, 0]);

    let unknown = TrainConfig {
        target_task: "stack-cups".into(),
        ..small()
    };
    let err = train(&unknown, &ds_dir, &root.join("m1"), Progress::Hidden)
        .expect_err("unknown target task")
        .to_string();
    println!("{err}");
    assert!(err.contains("`stack-cups`"), "{err}");
    for task in TASKS {
        assert!(
            err.contains(&format!("`{task}`")),
            "{task} not listed: {err}"
        );
    }
    let unknown_primitive = TrainConfig {
        primitive_tasks: vec!["pick-place-purple".into()],
        ..small()
    };
    let err = train(
        &unknown_primitive,
        &ds_dir,
        &root.join("m2"),
        Progress::Hidden,
    )
    .expect_err("unknown primitive task")
    .to_string();
    assert!(
        err.contains("`pick-place-purple`") && err.contains("`pick-place-red`"),
        "{err}"
    );
    assert!(!root.join("m1").exists() && !root.join("m2").exists());
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn without_a_target_task_every_episode_serves_every_role() {
    let root = temp_dir("target-none");
    let ds_dir = root.join("data");
    write_dataset(&ds_dir);
    let cfg = TrainConfig {
        target_task: String::new(),
        ..small()
    };
    let report = train(&cfg, &ds_dir, &root.join("model"), Progress::Hidden).expect("trains");
    // Episodes 4 and 5 (the second of their tasks) are held out.
    assert_eq!(report.primitives, 4 * 2);
    let model = Model::load(&root.join("model"), &Expectation::default()).expect("loads");
    let m = model.manifest();
    assert_eq!(m.target_task, "");
    assert_eq!(m.roles.target, vec![0, 1, 2, 3, 4, 5]);
    assert_eq!(m.roles.primitive, vec![0, 1, 2, 3, 4, 5]);
    assert_eq!(m.roles.playback, Some(0));
    let first = dataset::Dataset::open(&ds_dir)
        .expect("opens")
        .load(0)
        .expect("episode 0");
    assert!(model.playback_reference() == Some(first.follower.as_slice()));
    let _ = std::fs::remove_dir_all(&root);
}
