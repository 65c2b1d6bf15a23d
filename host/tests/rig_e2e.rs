//! End to end over the in-process transport against the emulated rig (hil-mock, lockstep):
//! teleoperation, recording two episodes that read back to the same values, and a board
//! reset mid-stream that is detected, reconnected, and never followed by motion.
#![cfg(feature = "rig")]

mod common;

use hil_mock::rig::RigOptions;
use host::bilateral::{Bilateral, EngageOptions};
use host::coupling::{Coupling, CouplingOptions, Phase};
use host::error::HostError;
use host::link::ArmSide;
use host::pair::LinkNote;
use host::rig::{rig_links_with, Clock, InProcessRig, LinkFaults};
use protocol::Mode;
use robot::{Chain, Robot};
use std::path::PathBuf;
use std::time::Duration;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn robot_path() -> PathBuf {
    root().join("robots/crane-x7.toml")
}

fn task_path() -> PathBuf {
    root().join("tasks/pick-place-right-to-left.toml")
}

async fn pair(seed: u64, faults: &str) -> (Robot, InProcessRig, Bilateral) {
    pair_observing(seed, faults, false).await
}

/// As [`pair`]; `leave_as_found`: the links are those of an observe-only session
/// (`LinkOptions::leave_as_found`, as `hpm status` opens them).
async fn pair_observing(
    seed: u64,
    faults: &str,
    leave_as_found: bool,
) -> (Robot, InProcessRig, Bilateral) {
    pair_on(seed, faults, leave_as_found, Clock::Lockstep).await
}

/// As [`pair_observing`], on a rig running on `clock`.
async fn pair_on(
    seed: u64,
    faults: &str,
    leave_as_found: bool,
    clock: Clock,
) -> (Robot, InProcessRig, Bilateral) {
    let robot = Robot::load(robot_path()).expect("robot file");
    let options = RigOptions {
        seed,
        clock,
        ideal_current_loop: true,
        link_faults: LinkFaults::from_arg(faults).expect("fault spec"),
        ..RigOptions::default()
    };
    let mut rig = InProcessRig::spawn(&robot_path(), &task_path(), options).expect("rig");
    let mut links =
        rig_links_with(&robot, &mut rig, |o| o.leave_as_found = leave_as_found).expect("links");
    links
        .wait_ready(Duration::from_secs(10))
        .await
        .expect("boards ready");
    let layout = links.layout().clone();
    let coupling = Coupling::new(
        layout,
        Chain::from_robot(&robot),
        CouplingOptions::default(),
    );
    (robot, rig, Bilateral::new(links, coupling))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn teleoperation_couples_the_arms() {
    let (_robot, _rig, mut pair) = pair(7, "").await;
    pair.engage(EngageOptions::default())
        .await
        .expect("safe start");
    assert_eq!(pair.coupling.phase(), Phase::Coupled);
    pair.links.reset_timing();
    let start = pair.links.leader.theta.clone();
    let (mut worst_gap, mut moved) = (0.0f32, 0.0f32);
    for k in 0..2000 {
        pair.cycle().await.expect("coupled cycle");
        if k >= 500 {
            let (gap, _) = pair
                .coupling
                .largest_gap(&pair.links.leader, &pair.links.follower);
            worst_gap = worst_gap.max(gap);
        }
        for (a, b) in pair.links.leader.theta.iter().zip(&start) {
            moved = moved.max((a - b).abs());
        }
    }
    let c = pair.links.cycle_summary();
    println!("leader moved up to {moved:.3} rad; largest |θl − θf| after 0.5 s: {worst_gap:.4} rad (bound 0.1); cycles {}, lateness {}", c.cycles, c.lateness);
    assert!(
        moved > 0.02,
        "the scripted operator should move the leader: {moved}"
    );
    assert!(
        worst_gap < 0.1,
        "follower should track the leader: {worst_gap}"
    );
    assert!(pair
        .links
        .all_in(ArmSide::Follower, Mode::BilateralFollower));
    assert!(
        pair.disengage(Duration::from_secs(1)).await,
        "both arms stop"
    );
    for s in pair.links.link_summaries() {
        assert!(s.2.round_trip.count > 1000, "{s:?}");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn board_reset_is_detected_and_motion_never_resumes() {
    // Follower board 3 resets 0.5 s into the episode (episode time starts when all are armed).
    let (_robot, _rig, mut pair) = pair(3, "reset=follower:3@0.5s").await;
    common::reset::expect_reset_recovered(&mut pair, ArmSide::Follower, 3).await;
}

/// A board that falls silent with its stream open (it reboots for 0.2 s, so its task sees no
/// end of file and no tick going back until it is up again) stops both arms once it missed
/// `[link] missed_cycles_limit` servo cycles (20 at 1 kHz): on the lockstep rig a cycle is
/// a tick, so the time from its last frame to the stop is exactly counted.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_silent_board_stops_both_arms_within_the_missed_cycles_limit() {
    let (robot, _rig, mut pair) = pair(3, "reset=follower:3@1s+0.2s").await;
    let k = robot.missed_cycles_limit();
    assert_eq!(pair.links.options().missed_cycles_limit, k);
    let t = common::silence::expect_stop_after_missed_cycles(&mut pair, ArmSide::Follower, 3).await;
    let ms = |c: u32| f64::from(c) * 1e3 / f64::from(robot.boards.servo_hz);
    println!(
        "lockstep rig: limit {k} cycles; stopped {} cycles after the last one the board was in, {} ticks after \
         its last frame ({:.0} ms of rig time); every other board Stopped {} ticks after it \
         ({:.0} ms)",
        t.missed,
        t.detected,
        ms(t.detected),
        t.stopped,
        ms(t.stopped)
    );
    t.assert_within(k);
    // The board comes back (a reset): reconnected and Stopped like every other board.
    let back = pair
        .links
        .wait_until(Duration::from_secs(20), |l| {
            l.boards()
                .iter()
                .all(|s| s.ready && s.mode() == Some(Mode::Stopped))
        })
        .await
        .expect("links");
    assert!(back, "every board ready and Stopped after the reboot");
}

/// As [`a_silent_board_stops_both_arms_within_the_missed_cycles_limit`] on a rig paced by
/// the wall clock (the host's cycle closes 2 ms after its first frame): the stop comes
/// within a few cycles of the limit, far inside the link's 500 ms silence timeout. Ignored by
/// default: in real time a loaded machine (the host late by more than the boards' 100 ms
/// watchdog) trips a Timeout before the fault is reached.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "real time: needs a machine with a core to spare"]
async fn a_silent_board_stops_both_arms_in_real_time_too() {
    let (robot, _rig, mut pair) =
        pair_on(5, "reset=follower:3@1s+0.2s", false, Clock::RealTime).await;
    let k = robot.missed_cycles_limit();
    let t = common::silence::expect_stop_after_missed_cycles(&mut pair, ArmSide::Follower, 3).await;
    println!(
        "real-time rig: limit {k} cycles; stopped {} cycles after the board's last frame, \
         every other board Stopped {} cycles after it ({:.1} ms of wall time after the stop)",
        t.detected, t.stopped, t.stop_wall_ms
    );
    assert!(t.detected >= k, "not before the limit: {t:?}");
    // Slack for a loaded machine (the host's cycle and the rig's ticks drift apart); the
    // link's own silence verdict would take 500.
    assert!(t.stopped <= k + 40, "{t:?}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn pulled_cable_is_reported_and_reconnected_stopped() {
    pulled_cable_case(false).await;
}

/// An observe-only session leaves boards as found only at first contact: a board that
/// reconnects after a loss is Stopped (and configured) all the same.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_observing_session_still_stops_a_reconnected_board() {
    pulled_cable_case(true).await;
}

async fn pulled_cable_case(leave_as_found: bool) {
    // Follower board 2's link is lost 0.3 s into the episode for 0.2 s (stream closed, a
    // fresh one handed out afterwards, as a USB cable pulled and plugged in again).
    let (_robot, _rig, mut pair) =
        pair_observing(4, "loss=follower:2@0.3s+0.2s", leave_as_found).await;
    // The fault may hit during the safe start or after it: either way it must stop the pair.
    let err = common::engaged::until_stopped(&mut pair, 3000)
        .await
        .expect("the loss must stop teleoperation");
    println!("stopped by: {err}");
    assert!(
        matches!(
            err,
            HostError::LostWhileArmed {
                arm: ArmSide::Follower,
                board: 2,
                ..
            }
        ),
        "{err}"
    );
    let mut reconnected = false;
    for _ in 0..3000 {
        let notes = pair.links.next_cycle().await.expect("cycle after loss");
        pair.links.finish_cycle();
        if notes.iter().any(|n| {
            matches!(
                n,
                LinkNote::Reconnected {
                    arm: ArmSide::Follower,
                    board: 2
                }
            )
        }) {
            reconnected = true;
            break;
        }
    }
    assert!(reconnected, "board 2 must come back");
    for _ in 0..200 {
        pair.links.next_cycle().await.expect("cycle");
        pair.links.finish_cycle();
    }
    let modes: Vec<_> = pair.links.boards().iter().map(|s| s.mode()).collect();
    println!("modes after reconnect: {modes:?}");
    assert!(modes.iter().all(|m| *m == Some(Mode::Stopped)));
    let board2 = pair
        .links
        .boards()
        .iter()
        .find(|s| s.arm == ArmSide::Follower && s.board == 2)
        .expect("follower board 2");
    println!("follower board 2 found on reconnect in {:?}", board2.found);
    assert!(
        board2.found.is_some(),
        "what the reconnect found is reported"
    );
    assert!(!board2.left_as_found, "a reconnect Stops the board");
    let stats = pair
        .links
        .handles()
        .iter()
        .find(|h| h.arm == ArmSide::Follower && h.board_id == 2)
        .map(|h| h.stats().summary());
    assert_eq!(stats.map(|s| s.reconnects), Some(1));
}
