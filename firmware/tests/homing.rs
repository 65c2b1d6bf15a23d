//! Homing on the emulated board: a `Board` on sim-board's motor (full electrical, 20 kHz
//! current loop) that powers up several motor turns away from where its count starts, so its
//! joint angle reads wrong by whole turns / gear ratio, finds its hard stop and reads right.

mod support;

use protocol::{
    HomingFailure, HomingJoint, HomingRequest, HomingResult, HomingStatus, JointConfig, Mode,
    ToBoard, ToHost,
};
use sim_board::{Gravity, SimMotorParams};
use support::sim::{sim_joint_config, SimRig};
use support::CRANE_X7;

/// CRANE-X7 joint 3 (100:1 gear, so one motor turn is 0.063 rad at the joint).
const INDEX: usize = 3;
/// Where the joint is at power-up, rad (true angle): −14.3 motor turns from the count's zero.
const POWER_UP: f64 = -0.9;
/// The hard stop, rad (true angle).
const STOP: f64 = -1.2;
/// The stop's stiffness, N·m/rad.
const STOP_STIFFNESS: f64 = 300.0;

/// A stiff wall below [`STOP`].
fn hard_stop(angle: f64) -> f64 {
    if angle < STOP {
        STOP_STIFFNESS * (STOP - angle)
    } else {
        0.0
    }
}

fn params() -> SimMotorParams {
    let (jn, d, ..) = CRANE_X7[INDEX];
    SimMotorParams {
        load_inertia: jn * 1.1,
        viscous: d,
        coulomb: 0.02,
        static_friction: 0.03,
        ..SimMotorParams::default()
    }
}

fn config() -> JointConfig {
    sim_joint_config(INDEX, &params())
}

/// The joint at [`POWER_UP`] against a hard stop at [`STOP`], no gravity, booted for 20
/// servo periods.
fn rig(seed: u64) -> SimRig {
    let mut rig = SimRig::with_motor(params(), config(), 0.0, POWER_UP, seed);
    if let Some(hw) = rig.board.hardware_mut(0) {
        hw.sim_mut().set_gravity(Gravity::Function(hard_stop));
    }
    for _ in 0..20 {
        idle(&mut rig);
    }
    rig
}

/// One servo period with no command sent (homing needs none).
fn idle(rig: &mut SimRig) {
    for _ in 0..rig.board.divider() {
        rig.period();
    }
    rig.host.poll(rig.board.controller_mut());
}

fn reading(rig: &SimRig) -> f32 {
    rig.host
        .telemetry
        .as_ref()
        .map_or(f32::NAN, |t| t.joints[0].position)
}

fn search(stop_position: f32, travel_max: f32) -> ToBoard {
    ToBoard::Home(HomingRequest {
        joint: 0,
        search: HomingJoint {
            direction: -1,
            velocity: 0.2,
            torque: 1.0,
            stop_position,
            travel_max,
        },
    })
}

/// Every homing report received so far, in order, and clears the inbox.
fn homing_reports(rig: &mut SimRig) -> Vec<(u8, HomingStatus)> {
    rig.host
        .inbox
        .drain(..)
        .filter_map(|m| match m {
            ToHost::Homing(r) => Some((r.joint, r.status)),
            _ => None,
        })
        .collect()
}

/// Runs servo periods until the board leaves Homing (at most `max_s` seconds).
fn run_until_stopped(rig: &mut SimRig, max_s: f32) -> usize {
    let max = (max_s * 1000.0) as usize;
    for tick in 0..max {
        idle(rig);
        if rig.board.controller().mode() != Mode::Homing {
            return tick;
        }
    }
    panic!("still homing after {max_s} s");
}

#[test]
fn homing_finds_the_whole_motor_turns_and_the_angle_stays_right_after_configure() {
    let mut rig = rig(31);
    let turn = std::f32::consts::TAU / config().motor.gear_ratio;
    let before = (rig.theta(), reading(&rig));
    println!(
        "power-up: true {:.4} rad, read {:.4} rad",
        before.0, before.1
    );
    let off_by = (before.0 - before.1) / turn;
    assert!(
        (off_by - off_by.round()).abs() < 0.01 && off_by.round() <= -14.0,
        "the reading must be off by whole motor turns: {off_by:.3}"
    );

    // Once per robot the stop's angle is measured; the joint pushes 1 N·m into it there.
    let stop_position = STOP as f32 - 1.0 / STOP_STIFFNESS as f32;
    rig.host
        .send(rig.board.controller_mut(), &search(stop_position, 1.0));
    idle(&mut rig);
    assert_eq!(rig.board.controller().mode(), Mode::Homing);
    let ticks = run_until_stopped(&mut rig, 10.0);
    let reports = homing_reports(&mut rig);
    println!("homing took {} ms: {reports:?}", ticks + 1);
    assert_eq!(reports.first(), Some(&(0, HomingStatus::Searching)));
    let Some(&(
        0,
        HomingStatus::Done(HomingResult {
            turn_correction,
            stop_error,
        }),
    )) = reports.last()
    else {
        panic!("no Done report: {reports:?}");
    };
    assert_eq!(turn_correction, off_by.round() as i32);
    assert!(stop_error.abs() < 0.1 * turn, "stop error {stop_error} rad");
    assert_eq!(rig.board.controller().mode(), Mode::Stopped);
    // ~0.3 rad of travel at 0.2 rad/s, then the stall time.
    assert!((1000..3500).contains(&ticks), "{ticks} ticks");

    for _ in 0..50 {
        idle(&mut rig);
    }
    let homed = (rig.theta(), reading(&rig));
    println!("homed: true {:.4} rad, read {:.4} rad", homed.0, homed.1);
    assert!((homed.0 - homed.1).abs() < 0.003, "{homed:?}");

    // A Configure (a gain edited) keeps the correction.
    rig.host.open(
        rig.board.controller_mut(),
        &support::board_config(&[config()]),
    );
    for _ in 0..50 {
        idle(&mut rig);
    }
    let after = (rig.theta(), reading(&rig));
    println!(
        "after Configure: true {:.4} rad, read {:.4} rad",
        after.0, after.1
    );
    assert!((after.0 - after.1).abs() < 0.003, "{after:?}");
}

#[test]
fn stop_aborts_homing_and_leaves_the_count_as_it_was() {
    let mut rig = rig(32);
    let before = rig.theta() - reading(&rig);
    rig.host
        .send(rig.board.controller_mut(), &search(-1.2, 1.0));
    for _ in 0..300 {
        idle(&mut rig);
    }
    assert_eq!(rig.board.controller().mode(), Mode::Homing);
    assert!(
        rig.theta() < POWER_UP as f32 - 0.03,
        "it moves towards the stop"
    );
    rig.host.send(rig.board.controller_mut(), &ToBoard::Stop);
    idle(&mut rig);
    assert_eq!(rig.board.controller().mode(), Mode::Stopped);
    let reports = homing_reports(&mut rig);
    assert_eq!(
        reports,
        vec![(0, HomingStatus::Searching), (0, HomingStatus::Aborted)]
    );
    for _ in 0..50 {
        idle(&mut rig);
    }
    let still = rig.theta() - reading(&rig);
    assert!((still - before).abs() < 0.003, "{before} vs {still}");
}

#[test]
fn no_stop_within_the_travel_fails_and_bad_requests_are_refused() {
    let mut rig = rig(33);
    // 0.2 rad of travel ends 0.1 rad short of the stop.
    rig.host
        .send(rig.board.controller_mut(), &search(-1.2, 0.2));
    let ticks = run_until_stopped(&mut rig, 5.0);
    let reports = homing_reports(&mut rig);
    assert_eq!(
        reports.last(),
        Some(&(0, HomingStatus::Failed(HomingFailure::NoStop)))
    );
    assert!((1000..1100).contains(&ticks), "{ticks} ticks");

    let Some(ToBoard::Home(good)) = Some(search(-1.2, 1.0)) else {
        unreachable!()
    };
    let with = |change: fn(&mut HomingRequest)| {
        let mut r = good;
        change(&mut r);
        ToBoard::Home(r)
    };
    let bad = [
        with(|r| r.joint = 1),           // a one-joint board
        with(|r| r.search.torque = 5.0), // above torque_max (4 N·m)
        with(|r| r.search.direction = 0),
        with(|r| r.search.velocity = f32::NAN),
        with(|r| r.search.travel_max = -1.0),
    ];
    for msg in bad {
        rig.host.send(rig.board.controller_mut(), &msg);
        idle(&mut rig);
        assert_eq!(rig.board.controller().mode(), Mode::Stopped);
        assert_eq!(
            homing_reports(&mut rig),
            vec![(255, HomingStatus::Failed(HomingFailure::BadRequest))],
            "{msg:?}"
        );
    }
    // Not while armed.
    rig.host
        .arm(rig.board.controller_mut(), protocol::ArmMode::PositionHold);
    rig.servo_period(support::sim::at(0.0));
    assert_eq!(rig.board.controller().mode(), Mode::PositionHold);
    rig.host
        .send(rig.board.controller_mut(), &search(-1.2, 1.0));
    rig.servo_period(support::sim::at(0.0));
    assert_eq!(
        homing_reports(&mut rig),
        vec![(255, HomingStatus::Failed(HomingFailure::NotStopped))]
    );
}
