//! Recording two episodes of a shipped task on the emulated rig (lockstep, in process); the
//! dataset reads back to exactly the values pushed, and recording again appends. (Lost
//! telemetry is tested over ptys, `pty_subprocess.rs`: there a link loss is silence, here it
//! closes the in-process stream.)
#![cfg(feature = "rig")]

mod common;

use common::readback::{assert_episode_is, leader_range, Recorded};
use common::rig_pair::{rig_pair, TASK};
use dataset::Dataset;
use host::bilateral::EngageOptions;
use host::record::{record_episode, spec_for};
use host::task::TaskInfo;
use robot::Robot;
use std::path::PathBuf;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

async fn record_one(
    writer: &mut dataset::DatasetWriter,
    seed: u64,
    ticks: usize,
) -> (host::record::EpisodeReport, Recorded) {
    let (rig, mut pair, _robot) = rig_pair(seed).await;
    let task = TaskInfo::load(root().join(TASK)).expect("task");
    let mut pushed = Recorded::default();
    let report = record_episode(
        &mut pair,
        writer,
        &task.name,
        ticks,
        EngageOptions::default(),
        |_, t| {
            pushed.push(t);
            None
        },
        || Some(rig.outcome_label()),
        host::record::unlabelled,
    )
    .await
    .expect("episode");
    pair.links.shutdown().await;
    (report, pushed)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_episodes_read_back_and_a_third_appends() {
    let dir = tempfile::tempdir().expect("tempdir");
    let robot = Robot::load(root().join("robots/crane-x7.toml")).expect("robot");
    let layout = host::state::ArmLayout::of(&robot);
    let spec = spec_for(&robot, &layout.names);
    let ticks = 1200;
    let mut pushed = Vec::new();
    {
        let mut writer = dataset::DatasetWriter::create_or_open(dir.path(), &spec).expect("create");
        for e in 0..2u64 {
            let (report, p) = record_one(&mut writer, 11 + e, ticks).await;
            println!(
                "episode {:?}: {} ticks, outcome {:?}, safe start {:.2} s",
                report.index, report.ticks, report.outcome, report.engage_s
            );
            assert_eq!(report.index, Some(e as usize));
            assert_eq!(report.ticks, ticks);
            pushed.push(p);
        }
    }
    let ds = Dataset::open(dir.path()).expect("open");
    assert_eq!(ds.episodes().len(), 2);
    assert_eq!(ds.spec().joint_names, layout.names);
    for (e, p) in pushed.iter().enumerate() {
        let ep = ds.load(e).expect("load");
        assert_eq!(ep.meta.length, ticks);
        assert_episode_is(&ep, p, &format!("episode {e}"));
        let moved = leader_range(&ep, layout.joints());
        println!("episode {e}: leader joint range up to {moved:.3} rad");
        assert!(moved > 0.01, "the operator moved the leader");
        // It starts at rest: the operator waits for the safe start (and the recording) to end
        // before moving, as every execution of a learned model starts from rest.
        let j = layout.joints();
        let start_speed = ep.follower[j..2 * j]
            .iter()
            .chain(&ep.leader[j..2 * j])
            .fold(0.0f32, |m, w| m.max(w.abs()));
        println!("episode {e}: fastest joint at the first tick {start_speed:.4} rad/s");
        assert!(start_speed < 0.05, "{start_speed} rad/s at the first tick");
    }
    let mut writer = dataset::DatasetWriter::create_or_open(dir.path(), &spec).expect("reopen");
    let (report, _) = record_one(&mut writer, 99, 300).await;
    assert_eq!(report.index, Some(2));
    drop(writer);
    assert_eq!(Dataset::open(dir.path()).expect("open").episodes().len(), 3);
    let files = host::plot::plot_episode(dir.path(), 0, &dir.path().join("plots")).expect("plots");
    for f in &files {
        let len = std::fs::metadata(f).expect("png").len();
        println!("{}: {len} bytes", f.display());
        assert!(len > 10_000);
    }
}
