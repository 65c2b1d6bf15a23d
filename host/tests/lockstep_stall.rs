//! A lockstep rig and the host never wait on each other: recordings in a row lose no link, a
//! host stalled for 2 s of wall time records the very same episode, and a rig that dies
//! mid-episode is reported at once (its streams close), not after a silence.
#![cfg(feature = "rig")]

mod common;

use common::readback::Recorded;
use common::rig_pair::{rig_pair, TASK};
use host::bilateral::EngageOptions;
use host::error::HostError;
use host::record::{record_episode, spec_for, RecordError};
use host::task::TaskInfo;
use std::path::PathBuf;
use std::time::{Duration, Instant};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Records one episode of `ticks` on a fresh lockstep rig seeded `seed`; `on_tick` sees the
/// tick count. Returns what was pushed and the rig's report.
async fn record(
    seed: u64,
    ticks: usize,
    mut on_tick: impl FnMut(usize),
) -> (Result<Recorded, RecordError>, hil_mock::rig::RigReport) {
    let dir = tempfile::tempdir().expect("tempdir");
    let (rig, mut pair, robot) = rig_pair(seed).await;
    let layout = host::state::ArmLayout::of(&robot);
    let mut writer =
        dataset::DatasetWriter::create_or_open(dir.path(), &spec_for(&robot, &layout.names))
            .expect("dataset");
    let task = TaskInfo::load(root().join(TASK)).expect("task");
    let mut pushed = Recorded::default();
    let result = record_episode(
        &mut pair,
        &mut writer,
        &task.name,
        ticks,
        EngageOptions::default(),
        |n, t| {
            pushed.push(t);
            on_tick(n);
            None
        },
        || Some(rig.outcome_label()),
        host::record::unlabelled,
    )
    .await;
    pair.links.shutdown().await;
    let report = rig.handle.stop();
    (result.map(|_| pushed), report)
}

/// Short recordings in a row, each on a fresh rig: no link lost, no barrier given up, no
/// telemetry dropped. Before the transport polled outside tokio's task budget, about one
/// recording in twelve stalled and lost every link at once.
async fn recordings_in_a_row(count: u64) {
    let t0 = Instant::now();
    for k in 0..count {
        let (result, report) = record(1000 + k, 300, |_| {}).await;
        if let Err(e) = &result {
            panic!("recording {k} (seed {}): {e}", 1000 + k);
        }
        assert_eq!(
            report.overflowed_to_host, 0,
            "recording {k}: telemetry dropped"
        );
        assert_eq!(
            report.lockstep_timeouts, 0,
            "recording {k}: barrier given up"
        );
    }
    println!("{count} recordings in {:.1} s", t0.elapsed().as_secs_f64());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn twenty_short_recordings_in_a_row_lose_no_link() {
    recordings_in_a_row(20).await;
}

/// The full check: `cargo test --release -p hpm-host --test lockstep_stall -- --ignored`.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "about 200 recordings; run by hand"]
async fn two_hundred_short_recordings_in_a_row_lose_no_link() {
    recordings_in_a_row(200).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_host_stalled_for_two_seconds_records_the_same_episode() {
    let (plain, _) = record(21, 600, |_| {}).await;
    let plain = plain.expect("episode without a stall");
    let (stalled, report) = record(21, 600, |n| {
        if n == 300 {
            // Block this worker thread outright, as a loaded machine or a debugger would.
            std::thread::sleep(Duration::from_secs(2));
        }
    })
    .await;
    let stalled = stalled.expect("episode with a 2 s stall");
    assert_eq!(report.lockstep_timeouts, 0);
    assert_eq!(plain.follower, stalled.follower, "follower states");
    assert_eq!(plain.leader, stalled.leader, "leader states");
    assert_eq!(plain.command, stalled.command, "commands");
    assert_eq!(plain.timestamps, stalled.timestamps, "timestamps");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_rig_thread_that_ends_mid_episode_is_reported_at_once() {
    let (rig, mut pair, _robot) = rig_pair(31).await;
    pair.engage(EngageOptions::default())
        .await
        .expect("engaged");
    for _ in 0..200 {
        pair.cycle().await.expect("cycle");
    }
    // The rig thread ends (its loop returns and its streams are dropped), as it would after
    // a panic unwound it.
    let stopped = Instant::now();
    let _ = rig.handle.stop();
    let err = loop {
        if let Err(e) = pair.cycle().await {
            break e;
        }
    };
    let took = stopped.elapsed();
    println!(
        "after the rig ended: {err} ({:.0} ms)",
        took.as_secs_f64() * 1e3
    );
    assert!(
        // The transport's end (end of file, or a write into a dropped stream), not a
        // silence verdict.
        matches!(&err, HostError::LostWhileArmed { reason, .. } if !reason.contains("no frame")),
        "{err}"
    );
    // Stated bound: the loss is seen when the stream closes, far inside the wall-clock
    // backstop that only a hung rig runs into.
    assert!(took < host::pair::LOCKSTEP_BACKSTOP / 6, "{took:?}");
}
