//! Bilateral teleoperation on the emulated rig: the scripted operator pushes the leader arm,
//! the relay stand-in (`hil_mock::relay`, speaking the protocol over the in-process streams)
//! couples leader and follower boards, and every shipped task succeeds; the same seed gives
//! the same trajectory twice.
//!
//! CI time: the task sweep and the determinism test use the IDEAL current loop
//! (`ideal_current_loop: true`, torque = iq·kt·gear, no FOC emulation); one task runs with
//! the FULL electrical emulation (20 kHz FOC on sim-board's PMSM + inverter) in
//! `full_electrical_episode_succeeds_and_repeats`.

mod support;

use hil_mock::relay::run_on_core;
use hil_mock::rig::{Rig, RigOptions};
use hil_mock::success::Outcome;
use std::time::Duration;
use support::{episode, episode_with, lockstep, robot, shipped_tasks, task};

#[test]
fn every_shipped_task_succeeds_under_bilateral_teleoperation_ideal_current_loop() {
    let mut runs = Vec::new();
    for t in shipped_tasks() {
        for v in &t.variants {
            runs.push((
                format!("{}+{}", t.name, v.name),
                t.with_variant(&v.name).unwrap(),
            ));
        }
        runs.push((t.name.clone(), t));
    }
    assert!(runs.len() >= 7, "{} task runs", runs.len());
    let mut failed = Vec::new();
    for (name, t) in runs {
        let e = episode(t, lockstep(11, true), None);
        let lost: u64 = e.host.iter().map(|(_, _, c)| c.telemetry_lost).sum();
        println!(
            "{name}: {:?} ({:.1} s wall, {} ticks, {} lockstep timeouts, {lost} telemetry lost)",
            e.outcome, e.wall, e.report.ticks, e.report.lockstep_timeouts
        );
        if e.outcome != Outcome::Success {
            failed.push(format!("{name}: {:?}", e.outcome));
        }
        assert_eq!(lost, 0, "{name}: a perfect link loses no telemetry");
        assert_eq!(
            e.report.overflowed_to_host, 0,
            "{name}: lockstep never outruns a host that reads"
        );
    }
    assert!(failed.is_empty(), "{failed:#?}");
}

/// Lockstep with no board armed has nothing to wait for: the idle boards tick at their real
/// rate instead of flooding a host that is still handshaking (a free-running idle rig made a
/// slow host read its first armed telemetry behind stale frames, or lose it to a full stream).
#[test]
fn lockstep_rig_idles_at_real_time_until_armed() {
    let handle = Rig::new(robot(), task("pick-place-right-to-left"), lockstep(3, true))
        .unwrap()
        .spawn_in_process()
        .unwrap();
    std::thread::sleep(Duration::from_millis(400));
    let report = handle.stop();
    println!(
        "{} idle ticks: {:.3} s simulated in {:.3} s wall",
        report.ticks, report.simulated, report.wall
    );
    assert!(report.ticks > 0, "the idle rig did not tick");
    assert!(
        report.simulated <= 1.25 * report.wall + 0.005,
        "{:.3} s simulated in {:.3} s wall: idle lockstep ran faster than real time",
        report.simulated,
        report.wall
    );
}

#[test]
fn same_seed_same_trajectory_twice_ideal_current_loop() {
    let t = task("validation-two-object");
    // Wall-clock limits far beyond any scheduling stall of a loaded CI machine (a 2 s barrier
    // timeout was seen once under load): on a perfect link neither the rig's barrier nor the
    // relay's round may give up, so the trajectory depends on the seed alone.
    let options = |seed| RigOptions {
        record_every: 10,
        lockstep_timeout: Duration::from_secs(30),
        ..lockstep(seed, true)
    };
    let patient = Duration::from_secs(20);
    let a = episode_with(t.clone(), options(5), Some(6.0), patient);
    let b = episode_with(t.clone(), options(5), Some(6.0), patient);
    let c = episode_with(t, options(6), Some(6.0), patient);
    println!(
        "{} samples each; runs took {:.1} s, {:.1} s, {:.1} s wall",
        a.trajectory.len(),
        a.wall,
        b.wall,
        c.wall
    );
    assert!(a.trajectory.len() >= 590, "{}", a.trajectory.len());
    // A barrier given up on (the host stalled longer than the rig's lockstep timeout) is the
    // one thing that may legitimately change a lockstep trajectory: say so if it happened.
    let timeouts = [a.report.lockstep_timeouts, b.report.lockstep_timeouts];
    assert_eq!(
        timeouts,
        [0, 0],
        "lockstep barriers timed out: host stalled"
    );
    let n = a.trajectory.len().min(b.trajectory.len());
    let first_difference = (0..n).find(|&k| a.trajectory[k] != b.trajectory[k]);
    if let Some(k) = first_difference {
        println!("sample {k}:\n{:?}\n{:?}", a.trajectory[k], b.trajectory[k]);
    }
    assert_eq!(first_difference, None, "same seed, different trajectory");
    let max_dev = a
        .trajectory
        .iter()
        .zip(&c.trajectory)
        .flat_map(|(x, y)| {
            x.follower
                .iter()
                .zip(&y.follower)
                .map(|(p, q)| (p - q).abs())
        })
        .fold(0.0f64, f64::max);
    println!("another seed: largest follower joint difference {max_dev:.4} rad (bound > 1e-3)");
    assert!(max_dev > 1e-3, "another seed must give another trajectory");
}

/// FULL electrical emulation: 20 kHz FOC current loops on sim-board's PMSM + inverter for
/// all 14 boards, one whole task over the in-process streams; then the first 1.5 s twice on
/// the core (no transport) with the same seed, bit for bit.
#[test]
fn full_electrical_episode_succeeds_and_repeats() {
    let t = task("pick-place-right-to-left");
    let e = episode(t.clone(), lockstep(3, false), None);
    println!(
        "full electrical {}: {:?}, {:.1} s simulated in {:.1} s wall ({:.2}× real time, test profile)",
        t.name,
        e.outcome,
        e.report.simulated,
        e.wall,
        e.report.simulated / e.wall
    );
    assert_eq!(e.outcome, Outcome::Success);

    let robot = robot();
    let run = || {
        let options = RigOptions {
            record_every: 5,
            ..lockstep(3, false)
        };
        let mut rig = Rig::new(robot.clone(), t.clone(), options).unwrap();
        let core = rig.core_mut();
        run_on_core(&robot, core, 1.5, 100_000, |_| {});
        core.trajectory().to_vec()
    };
    let (a, b) = (run(), run());
    println!("{} samples of 1.5 s compared", a.len());
    assert!(a.len() >= 290);
    assert_eq!(a, b, "full electrical: same seed, different trajectory");
}
