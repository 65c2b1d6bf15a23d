//! The position-step and reaction-force-observer tests again, through `Board` on sim-board's
//! `SimMotor` (PMSM, inverter, noisy quantised current sense, 14-bit encoder, stiction) with
//! the real FOC current loop at 20 kHz and the servo at 1 kHz.

mod support;

use protocol::{ArmMode, JointCommand, Mode};
use support::sim::{at, SimRig};
use support::{step_figures, CRANE_X7, DT};

#[test]
fn position_step_on_sim_board() {
    let index = 3;
    let kp = CRANE_X7[index].2;
    let mut rig = SimRig::new(index, 1.1, 0.02, 1.18337, 0.01, 11);
    rig.settle_as_follower(0.01);
    let (start, target) = (rig.theta(), 0.31);
    let mut samples = Vec::new();
    for _ in 0..2000 {
        rig.servo_period(at(target));
        samples.push(rig.theta());
    }
    assert_eq!(rig.board.controller().mode(), Mode::BilateralFollower);
    let f = step_figures(&samples, start, target, 0.02, DT);
    let theory = 4.0 / ((1.0 / 2f32.sqrt()) * kp.sqrt() / 2f32.sqrt());
    let final_error = samples.last().copied().unwrap_or(0.0) - target;
    println!(
        "SimMotor joint {index}: 0.3 rad step: overshoot {:.2} % (bound 10 %), 2 % settling \
         {:.3} s (bound 1.0 s; ideal 2nd order {theory:.3} s), final error {final_error:.2e} rad",
        100.0 * f.overshoot,
        f.settling_s
    );
    assert!(f.overshoot < 0.10);
    assert!(f.settling_s < 1.0);
    assert!(final_error.abs() < 2e-3);
}

#[test]
fn rfob_on_sim_board() {
    let index = 3;
    // The CurrentLoop counts motor turns from power-up, so the joint angle is absolute only
    // when the joint boots within one motor turn (2π/100 rad) above `joint_offset`: boot
    // at 0.01 rad, then follow a leader ramp to −0.4 rad (where gravity loads the joint)
    // and switch to position hold there.
    let mut rig = SimRig::new(index, 1.1, 0.02, 1.18337, 0.01, 12);
    for _ in 0..10 {
        rig.servo_period(at(0.01));
    }
    rig.host
        .arm(rig.board.controller_mut(), ArmMode::BilateralFollower);
    for k in 0..1000 {
        rig.servo_period(at(0.01 - 0.41 * k as f32 / 1000.0));
    }
    for _ in 0..300 {
        rig.servo_period(at(-0.4));
    }
    rig.host
        .arm(rig.board.controller_mut(), ArmMode::PositionHold);
    for _ in 0..300 {
        rig.servo_period(JointCommand::default());
    }
    assert_eq!(rig.board.controller().mode(), Mode::PositionHold);
    let before = rig
        .host
        .telemetry
        .as_ref()
        .map_or(0.0, |t| t.joints[0].torque);
    println!(
        "SimMotor RFOB: held at {:.4} rad, estimate before the load {before:.4} N·m",
        rig.theta()
    );
    let external = 1.5f32;
    if let Some(hw) = rig.board.hardware_mut(0) {
        hw.sim_mut().set_external_torque(f64::from(external));
    }
    for _ in 0..1500 {
        rig.servo_period(JointCommand::default());
    }
    // Average the last 100 ms of telemetry (current-sense noise reaches the estimate).
    let mut sum = 0.0;
    for _ in 0..100 {
        rig.servo_period(JointCommand::default());
        sum += rig
            .host
            .telemetry
            .as_ref()
            .map_or(0.0, |t| t.joints[0].torque);
    }
    let estimate = sum / 100.0;
    let error = (estimate + external).abs() / external;
    println!(
        "SimMotor RFOB: external {external} N·m → estimate {estimate:.4} N·m (expected {:.1}), \
         error {:.2} % (bound 5 %)",
        -external,
        100.0 * error
    );
    assert_eq!(rig.board.controller().mode(), Mode::PositionHold);
    assert!(error < 0.05);
}

#[test]
fn same_seed_same_run() {
    let run = |seed| {
        let mut rig = SimRig::new(3, 1.0, 0.02, 1.18337, 0.01, seed);
        rig.servo_period(at(0.01));
        rig.host
            .arm(rig.board.controller_mut(), ArmMode::BilateralFollower);
        for k in 0..300 {
            rig.servo_period(at(0.01 + 0.001 * k as f32));
        }
        let t = rig.host.telemetry.clone().expect("telemetry");
        (
            rig.theta().to_bits(),
            t.joints[0].torque.to_bits(),
            t.joints[0].current_q.to_bits(),
        )
    };
    let (a, b, c) = (run(21), run(21), run(22));
    println!("seed 21 twice: {a:?} / {b:?}; seed 22: {c:?}");
    assert_eq!(a, b);
    assert_ne!(a, c, "the seed reaches the sensor noise");
}
