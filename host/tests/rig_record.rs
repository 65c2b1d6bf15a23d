//! Recording two episodes of a shipped task on the emulated rig (lockstep, in process); the
//! dataset reads back to exactly the values pushed, and recording again appends. With
//! decimated and lossy telemetry, `fps` is the telemetry rate and every row sits at
//! `frame_index / fps`, lost frames held; an outside reader (pyarrow) checks the folder.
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
            true
        },
        || rig.outcome_label(),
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
                "episode {}: {} ticks, outcome {}, safe start {:.2} s",
                report.index, report.ticks, report.outcome, report.engage_s
            );
            assert_eq!(report.index, e as usize);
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
    }
    let mut writer = dataset::DatasetWriter::create_or_open(dir.path(), &spec).expect("reopen");
    let (report, _) = record_one(&mut writer, 99, 300).await;
    assert_eq!(report.index, 2);
    drop(writer);
    assert_eq!(Dataset::open(dir.path()).expect("open").episodes().len(), 3);
    let files = host::plot::plot_episode(dir.path(), 0, &dir.path().join("plots")).expect("plots");
    for f in &files {
        let len = std::fs::metadata(f).expect("png").len();
        println!("{}: {len} bytes", f.display());
        assert!(len > 10_000);
    }
}

/// Runs `scripts/check_dataset.py` (pyarrow, numpy) on `dir`; false when they are not
/// installed outside CI (in CI, `scripts/setup.sh` installs them and their absence fails).
fn outside_reader(dir: &std::path::Path, args: &[&str]) -> bool {
    let probe = std::process::Command::new("python3")
        .args(["-c", "import pyarrow, numpy"])
        .output();
    if !probe.is_ok_and(|o| o.status.success()) {
        assert!(
            std::env::var_os("CI").is_none(),
            "python3 with pyarrow and numpy missing: scripts/setup.sh installs them"
        );
        println!("outside reader skipped: no python3 with pyarrow and numpy (scripts/setup.sh)");
        return false;
    }
    let out = std::process::Command::new("python3")
        .arg(root().join("scripts/check_dataset.py"))
        .arg(dir)
        .args(args)
        .output()
        .expect("run python3");
    print!("{}", String::from_utf8_lossy(&out.stdout));
    assert!(
        out.status.success(),
        "outside reader refused the dataset: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    true
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn decimated_lossy_telemetry_keeps_frames_time_and_ticks_in_step() {
    use host::rig::{rig_links, Clock, InProcessRig, LinkFaults, RigOptions};
    let mut robot = Robot::load(root().join("robots/crane-x7.toml")).expect("robot");
    robot.boards.telemetry_decimation = 2;
    let layout = host::state::ArmLayout::of(&robot);
    let spec = spec_for(&robot, &layout.names);
    assert_eq!(spec.fps, 500.0, "fps is the telemetry rate, 1000 Hz / 2");
    let task = hil_mock::task::Task::load(root().join(TASK)).expect("task");
    let options = RigOptions {
        seed: 21,
        clock: Clock::Lockstep,
        ideal_current_loop: true,
        // The episode clock's board (follower 1) goes silent for 5 ms (2-3 frames at 500
        // fps) every 0.5 s of episode time; the recording lies somewhere in 1-6 s.
        link_faults: LinkFaults::parse_spec(
            &(2..12)
                .map(|i| format!("loss=follower:1@{}ms+5ms", 500 * i))
                .collect::<Vec<_>>()
                .join(","),
        )
        .expect("fault spec"),
        // A command lost in an outage makes the lockstep rig wait this long, then run on.
        lockstep_timeout: std::time::Duration::from_millis(100),
        ..RigOptions::default()
    };
    let mut rig = InProcessRig::spawn_task(robot.clone(), task, options).expect("rig");
    let mut links = rig_links(
        &robot,
        &mut rig,
        Some(std::time::Duration::from_millis(200)),
    )
    .expect("links");
    links
        .wait_ready(std::time::Duration::from_secs(10))
        .await
        .expect("boards ready");
    let coupling = host::coupling::Coupling::for_robot(&robot);
    let mut pair = host::bilateral::Bilateral::new(links, coupling);
    let dir = tempfile::tempdir().expect("tempdir");
    let mut writer = dataset::DatasetWriter::create_or_open(dir.path(), &spec).expect("create");
    let frames = 1500;
    let report = record_episode(
        &mut pair,
        &mut writer,
        "decimated",
        frames,
        EngageOptions::default(),
        |_, _| true,
        || "success".into(),
    )
    .await
    .expect("episode");
    pair.links.shutdown().await;
    drop(writer);
    println!(
        "{} frames at 500 fps, {} held (telemetry lost)",
        report.ticks, report.held_frames
    );
    assert_eq!(report.ticks, frames);
    assert!(
        report.held_frames > 0,
        "the 1 % drop rate lost some telemetry"
    );
    assert!(report.held_frames < frames / 10);
    let ds = Dataset::open(dir.path()).expect("open");
    assert_eq!(ds.spec().fps, 500.0);
    let ep = ds.load(0).expect("load");
    for (k, t) in ep.timestamps.iter().enumerate() {
        assert_eq!(
            *t,
            f64::from((k as f64 / 500.0) as f32),
            "row {k} at k / fps"
        );
    }
    // A held row repeats the row before it exactly; a fresh one never does (sensor noise).
    let w = 3 * layout.joints();
    let repeated = (1..frames)
        .filter(|&k| {
            ep.follower[k * w..(k + 1) * w] == ep.follower[(k - 1) * w..k * w]
                && ep.leader[k * w..(k + 1) * w] == ep.leader[(k - 1) * w..k * w]
        })
        .count();
    assert_eq!(
        repeated, report.held_frames,
        "held rows are the lost frames"
    );
    let bytes = std::fs::metadata(ds.data_path(0)).expect("data file").len();
    println!(
        "data file (Snappy): {bytes} bytes, {:.1} B/frame, {:.2} MB per minute at 500 fps",
        bytes as f64 / frames as f64,
        bytes as f64 / frames as f64 * 500.0 * 60.0 / 1e6
    );
    outside_reader(dir.path(), &["--fps", "500", "--episodes", "1"]);
}
