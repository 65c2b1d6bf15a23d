//! Every fault class injected ⇒ Fault with its code, every power stage off, latched until
//! Stop (Arm refused meanwhile); non-finite commands rejected; limit flags non-latching.

mod support;

use firmware::current_loop::{CurrentFeedback, PowerStage};
use firmware::hardware::EncoderError;
use protocol::{ArmMode, Fault, FaultCode, JointCommand, LimitFlags, Mode, ToBoard};
use support::{crane_joint, IdealJoint, Rig, Tamper, CRANE_X7};

/// How a fault is provoked.
enum Cause {
    /// Joint 0's feedback is altered every tick.
    Feedback(Tamper),
    /// The streamed command (joint 0).
    Command(JointCommand),
    /// The board reports an interrupt overrun.
    Overrun,
    /// Cycle counts above the current-loop budget.
    OverBudget,
}

struct Case {
    name: &'static str,
    mode: ArmMode,
    start: f32,
    cause: Cause,
    expect: FaultCode,
    joint: u8,
}

/// A two-joint board (CRANE-X7 joints 3 and 5) so "every power stage off" means something.
fn rig(start: f32) -> Rig {
    let (j3, d3, ..) = CRANE_X7[3];
    let (j5, d5, ..) = CRANE_X7[5];
    Rig::new(
        &[crane_joint(3, 0.0), crane_joint(5, 0.0)],
        vec![
            IdealJoint::new(j3, d3, 0.0, 0.0, start),
            IdealJoint::new(j5, d5, 0.0, 0.0, 0.0),
        ],
    )
}

fn cmd(position: f32, torque: f32) -> [JointCommand; 2] {
    [
        JointCommand {
            position,
            torque,
            ..JointCommand::default()
        },
        JointCommand::default(),
    ]
}

fn cases() -> Vec<Case> {
    let fb = |f: fn(&mut CurrentFeedback)| Cause::Feedback(Box::new(f));
    let hold = ArmMode::PositionHold;
    vec![
        Case {
            name: "current-loop over-current trip",
            mode: hold,
            start: 0.0,
            cause: fb(|f| f.over_current = true),
            expect: FaultCode::OverCurrent,
            joint: 0,
        },
        Case {
            name: "measured current above current_max",
            mode: hold,
            start: 0.0,
            cause: fb(|f| f.iq = 8.5),
            expect: FaultCode::OverCurrent,
            joint: 0,
        },
        Case {
            name: "bus over-voltage",
            mode: hold,
            start: 0.0,
            cause: fb(|f| f.bus_voltage = 40.0),
            expect: FaultCode::BusOverVoltage,
            joint: 0,
        },
        Case {
            name: "bus under-voltage",
            mode: hold,
            start: 0.0,
            cause: fb(|f| f.bus_voltage = 10.0),
            expect: FaultCode::BusUnderVoltage,
            joint: 0,
        },
        Case {
            name: "encoder silent",
            mode: hold,
            start: 0.0,
            cause: fb(|f| f.rotor = Err(EncoderError::NoResponse)),
            expect: FaultCode::EncoderLoss,
            joint: 0,
        },
        Case {
            name: "encoder garbage",
            mode: hold,
            start: 0.0,
            cause: fb(|f| f.rotor = Err(EncoderError::BadData)),
            expect: FaultCode::EncoderLoss,
            joint: 0,
        },
        Case {
            name: "gate driver",
            mode: hold,
            start: 0.0,
            cause: fb(|f| f.gate_fault = true),
            expect: FaultCode::GateDriver,
            joint: 0,
        },
        Case {
            name: "power stage over temperature",
            mode: hold,
            start: 0.0,
            cause: fb(|f| f.over_temperature = true),
            expect: FaultCode::OverTemperature,
            joint: 0,
        },
        Case {
            name: "current loop saw a NaN",
            mode: hold,
            start: 0.0,
            cause: fb(|f| f.non_finite = true),
            expect: FaultCode::NonFinite,
            joint: 0,
        },
        Case {
            name: "NaN current",
            mode: hold,
            start: 0.0,
            cause: fb(|f| f.iq = f32::NAN),
            expect: FaultCode::NonFinite,
            joint: 0,
        },
        Case {
            name: "infinite rotor angle",
            mode: hold,
            start: 0.0,
            cause: fb(|f| {
                if let Ok(r) = f.rotor.as_mut() {
                    r.angle = f32::INFINITY;
                }
            }),
            expect: FaultCode::NonFinite,
            joint: 0,
        },
        Case {
            name: "NaN in a command",
            mode: ArmMode::BilateralFollower,
            start: 0.0,
            cause: Cause::Command(JointCommand {
                position: f32::NAN,
                ..JointCommand::default()
            }),
            expect: FaultCode::NonFinite,
            joint: 0,
        },
        Case {
            name: "infinite compensation torque",
            mode: ArmMode::Torque,
            start: 0.0,
            cause: Cause::Command(JointCommand {
                compensation_torque: f32::INFINITY,
                ..JointCommand::default()
            }),
            expect: FaultCode::NonFinite,
            joint: 0,
        },
        Case {
            name: "over-speed (3 N·m on a free joint)",
            mode: ArmMode::Torque,
            start: 0.0,
            cause: Cause::Command(cmd(0.0, 3.0)[0]),
            expect: FaultCode::OverSpeed,
            joint: 0,
        },
        Case {
            name: "joint limit (0.2 N·m from 2.0 rad)",
            mode: ArmMode::Torque,
            start: 2.0,
            cause: Cause::Command(cmd(0.0, 0.2)[0]),
            expect: FaultCode::JointLimit,
            joint: 0,
        },
        Case {
            name: "tracking error (leader 0.6 rad away)",
            mode: ArmMode::BilateralFollower,
            start: 0.0,
            cause: Cause::Command(cmd(0.6, 0.0)[0]),
            expect: FaultCode::TrackingError,
            joint: 0,
        },
        Case {
            name: "interrupt overrun reported",
            mode: hold,
            start: 0.0,
            cause: Cause::Overrun,
            expect: FaultCode::InterruptOverrun,
            joint: 255,
        },
        Case {
            name: "current loop over its cycle budget",
            mode: hold,
            start: 0.0,
            cause: Cause::OverBudget,
            expect: FaultCode::InterruptOverrun,
            joint: 255,
        },
    ]
}

#[test]
fn every_fault_latches_with_its_code_and_the_power_off() {
    let mut seen = Vec::new();
    for case in cases() {
        let mut rig = rig(case.start);
        rig.controller.set_current_cycle_budget(8500);
        rig.host.command(&mut rig.controller, &cmd(case.start, 0.0));
        rig.step();
        rig.host.arm(&mut rig.controller, case.mode);
        for _ in 0..20 {
            rig.host.command(&mut rig.controller, &cmd(case.start, 0.0));
            rig.step();
        }
        assert_eq!(rig.controller.mode(), firmware::modes::mode_of(case.mode));
        let mut command = cmd(case.start, 0.0);
        match case.cause {
            Cause::Feedback(f) => rig.tamper = Some(f),
            Cause::Command(c) => command[0] = c,
            Cause::Overrun => rig.controller.record_overrun(),
            Cause::OverBudget => rig.controller.record_timing(9000, 2000),
        }
        let mut ticks = 0;
        while rig.controller.mode() != Mode::Fault && ticks < 2000 {
            rig.host.command(&mut rig.controller, &command);
            rig.step();
            ticks += 1;
        }
        let fault = rig.controller.fault();
        println!(
            "{:<40} → {:?} on joint {} after {ticks} ticks",
            case.name, fault.code, fault.joint
        );
        assert_eq!(rig.controller.mode(), Mode::Fault, "{}", case.name);
        assert_eq!(
            fault,
            Fault {
                code: case.expect,
                joint: case.joint
            },
            "{}",
            case.name
        );
        let tele = rig.host.telemetry.clone().expect("telemetry");
        assert_eq!((tele.mode, tele.fault), (Mode::Fault, fault));
        assert!(rig
            .out
            .iter()
            .all(|c| c.power == PowerStage::Off && c.iq_ref == 0.0));

        // The cause goes away; the fault stays, Arm is refused.
        rig.tamper = None;
        for _ in 0..50 {
            rig.host
                .command(&mut rig.controller, &cmd(rig.plants[0].theta, 0.0));
            rig.step();
        }
        rig.host.arm(&mut rig.controller, ArmMode::PositionHold);
        rig.step();
        assert_eq!(rig.controller.mode(), Mode::Fault, "{} latched", case.name);
        assert_eq!(rig.controller.fault(), fault);
        assert!(rig.out.iter().all(|c| c.power == PowerStage::Off));

        // Stop clears it.
        rig.host.send(&mut rig.controller, &ToBoard::Stop);
        rig.step();
        assert_eq!(rig.controller.mode(), Mode::Stopped);
        assert_eq!(rig.controller.fault(), Fault::NONE);
        seen.push(case.expect);
    }
    for code in [
        FaultCode::OverCurrent,
        FaultCode::BusOverVoltage,
        FaultCode::BusUnderVoltage,
        FaultCode::EncoderLoss,
        FaultCode::OverSpeed,
        FaultCode::JointLimit,
        FaultCode::TrackingError,
        FaultCode::InterruptOverrun,
        FaultCode::NonFinite,
        FaultCode::GateDriver,
        FaultCode::OverTemperature,
    ] {
        assert!(seen.contains(&code), "{code:?} covered");
    }
}

#[test]
fn non_finite_commands_are_rejected_not_applied() {
    let mut rig = rig(0.0);
    rig.host.command(&mut rig.controller, &cmd(0.1, 0.0));
    // Stopped: a NaN command is refused and counted, no fault (nothing is energised).
    rig.host.command(&mut rig.controller, &cmd(f32::NAN, 0.0));
    rig.step();
    assert_eq!(rig.controller.mode(), Mode::Stopped);
    assert_eq!(rig.controller.refusals().commands_non_finite, 1);
    // A command for the wrong number of joints is refused too.
    rig.host
        .command(&mut rig.controller, &[JointCommand::default()]);
    assert_eq!(rig.controller.refusals().commands_wrong_joint_count, 1);
    // The reference is still the last valid command: the follower goes to 0.1, not NaN.
    rig.host
        .arm(&mut rig.controller, ArmMode::BilateralFollower);
    for _ in 0..1000 {
        rig.step();
        if rig.controller.tick().is_multiple_of(50) {
            rig.host.command(&mut rig.controller, &cmd(0.1, 0.0));
        }
    }
    let theta = rig.plants[0].theta;
    println!("follower after a refused NaN command: θ = {theta:.4} rad (reference 0.1)");
    assert_eq!(rig.controller.mode(), Mode::BilateralFollower);
    assert!((theta - 0.1).abs() < 0.01);
}

#[test]
fn limit_flags_do_not_latch() {
    let mut rig = rig(0.0);
    rig.host.command(&mut rig.controller, &cmd(0.0, 0.0));
    rig.host.arm(&mut rig.controller, ArmMode::Torque);
    // Ask for more than torque_max (4 N·m) for two ticks.
    for _ in 0..2 {
        rig.host.command(&mut rig.controller, &cmd(0.0, -9.0));
        rig.step();
        assert!(rig.controller.limit_flags().contains(LimitFlags::TORQUE));
        let t = rig.host.telemetry.as_ref().map_or(0, |t| t.limits.0);
        assert!(t & LimitFlags::TORQUE != 0);
    }
    rig.host.command(&mut rig.controller, &cmd(0.0, 0.0));
    rig.step();
    assert!(!rig.controller.limit_flags().contains(LimitFlags::TORQUE));
    assert_eq!(rig.controller.mode(), Mode::Torque);
    rig.host.send(&mut rig.controller, &ToBoard::Stop);
    rig.step();

    // A position reference outside the joint limits is clamped and flagged.
    rig.host.command(&mut rig.controller, &cmd(0.0, 0.0));
    rig.host
        .arm(&mut rig.controller, ArmMode::BilateralFollower);
    rig.step();
    rig.host.command(&mut rig.controller, &cmd(2.7, 0.0));
    rig.step();
    // (2.7 is clamped to 2.5, which is still a tracking error: the flag shows either way.)
    assert!(rig
        .controller
        .limit_flags()
        .contains(LimitFlags::POSITION_COMMAND));
}
