//! The joint angle survives a Configure: `Board` (and through it `JointStage`, which the
//! B-G431B-ESC1's current-loop interrupt runs too) keeps the multi-turn motor count when a
//! new configuration is applied. Before, the ESC1 replaced its current loop on every
//! Configure, and the joint read wrong by whole motor turns / gear ratio (0.063 rad here).

mod support;

use protocol::{ArmMode, JointCommand, Mode, ToBoard};
use support::sim::{at, sim_joint_config, SimRig};
use support::CRANE_X7;

#[test]
fn joint_angle_survives_a_configure_after_several_motor_turns() {
    let index = 3;
    let mut rig = SimRig::new(index, 1.1, 0.02, 1.18337, 0.01, 21);
    rig.settle_as_follower(0.01);
    // Follow the leader 0.4 rad down: 0.4 · 100 / 2π ≈ 6.4 motor turns.
    for k in 0..1000 {
        rig.servo_period(at(0.01 - 0.41 * k as f32 / 1000.0));
    }
    for _ in 0..300 {
        rig.servo_period(at(-0.4));
    }
    let telemetry_angle = |rig: &SimRig| {
        rig.host
            .telemetry
            .as_ref()
            .map_or(f32::NAN, |t| t.joints[0].position)
    };
    let before = (rig.theta(), telemetry_angle(&rig));
    println!(
        "before Configure: true {:.4} rad, telemetry {:.4} rad",
        before.0, before.1
    );
    assert!((before.0 - before.1).abs() < 0.01);
    assert!(
        before.0 < -0.35,
        "the joint must have moved several motor turns"
    );

    // Stop, Configure again (what a host does after editing a gain), and look.
    rig.host.send(rig.board.controller_mut(), &ToBoard::Stop);
    rig.servo_period(JointCommand::default());
    assert_eq!(rig.board.controller().mode(), Mode::Stopped);
    let (jn, ..) = CRANE_X7[index];
    let params = sim_board::SimMotorParams {
        load_inertia: jn * 1.1,
        viscous: CRANE_X7[index].1,
        coulomb: 0.02,
        static_friction: 0.03,
        ..sim_board::SimMotorParams::default()
    };
    let generation = rig.board.controller().config_generation();
    let config = support::board_config(&[sim_joint_config(index, &params)]);
    rig.host.open(rig.board.controller_mut(), &config);
    assert_ne!(rig.board.controller().config_generation(), generation);
    for _ in 0..50 {
        rig.servo_period(JointCommand::default());
    }
    let after = (rig.theta(), telemetry_angle(&rig));
    println!(
        "after Configure: true {:.4} rad, telemetry {:.4} rad (bound 0.01)",
        after.0, after.1
    );
    assert!((after.0 - after.1).abs() < 0.01);

    // And the joint still holds where it is when armed again.
    rig.host
        .arm(rig.board.controller_mut(), ArmMode::PositionHold);
    for _ in 0..200 {
        rig.servo_period(JointCommand::default());
    }
    assert_eq!(rig.board.controller().mode(), Mode::PositionHold);
    assert!((rig.theta() - after.0).abs() < 0.02);
}
