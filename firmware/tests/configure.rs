//! Configure validation, table-driven: every ConfigField is hit at least once, every bad
//! value is rejected with its field, joint and reason, and nothing of it is applied.

mod support;

use firmware::Controller;
use protocol::{
    ArmMode, BoardConfig, ConfigField as F, ConfigRejection, ConfigureResult, RejectReason as R,
    ToBoard, ToHost,
};
use support::{board_config, crane_joint, identity, Host};

type Mutation = fn(&mut BoardConfig);

/// (what, mutation, joint, field, reason). Joint 1 is used for per-joint fields so the
/// reported index is checked too.
fn table() -> Vec<(&'static str, Mutation, u8, F, R)> {
    const B: u8 = 255;
    vec![
        (
            "one joint short",
            |c| {
                let _ = c.joints.pop();
            },
            B,
            F::JointCount,
            R::OutOfRange,
        ),
        (
            "servo 50 Hz",
            |c| c.servo_hz = 50,
            B,
            F::ServoHz,
            R::OutOfRange,
        ),
        (
            "servo 3 kHz ∤ 20 kHz",
            |c| c.servo_hz = 3000,
            B,
            F::ServoHz,
            R::Inconsistent,
        ),
        (
            "telemetry every 0",
            |c| c.telemetry_decimation = 0,
            B,
            F::TelemetryDecimation,
            R::OutOfRange,
        ),
        (
            "diagnostics every 0",
            |c| c.diagnostics_decimation = 0,
            B,
            F::DiagnosticsDecimation,
            R::OutOfRange,
        ),
        (
            "watchdog off",
            |c| c.watchdog_timeout_ms = 0,
            B,
            F::WatchdogTimeoutMs,
            R::OutOfRange,
        ),
        (
            "watchdog 20 s",
            |c| c.watchdog_timeout_ms = 20_000,
            B,
            F::WatchdogTimeoutMs,
            R::OutOfRange,
        ),
        (
            "negative damping",
            |c| c.timeout_action.damping = -1.0,
            B,
            F::TimeoutDamping,
            R::OutOfRange,
        ),
        (
            "NaN damping",
            |c| c.timeout_action.damping = f32::NAN,
            B,
            F::TimeoutDamping,
            R::NotFinite,
        ),
        (
            "∞ timeout cap",
            |c| c.timeout_action.torque_limit = f32::INFINITY,
            B,
            F::TimeoutTorqueLimit,
            R::NotFinite,
        ),
        (
            "0 V minimum",
            |c| c.bus_voltage_min = 0.0,
            B,
            F::BusVoltageMin,
            R::OutOfRange,
        ),
        (
            "max below min",
            |c| c.bus_voltage_max = 11.0,
            B,
            F::BusVoltageMax,
            R::Inconsistent,
        ),
        (
            "200 V maximum",
            |c| c.bus_voltage_max = 200.0,
            B,
            F::BusVoltageMax,
            R::OutOfRange,
        ),
        (
            "negative Kp",
            |c| c.joints[1].gains.kp = -1.0,
            1,
            F::Kp,
            R::OutOfRange,
        ),
        (
            "Kp beyond servo_hz²",
            |c| c.joints[1].gains.kp = 2e6,
            1,
            F::Kp,
            R::OutOfRange,
        ),
        (
            "Kd·Ts > 1",
            |c| c.joints[1].gains.kd = 2000.0,
            1,
            F::Kd,
            R::OutOfRange,
        ),
        (
            "NaN Kf",
            |c| c.joints[1].gains.kf = f32::NAN,
            1,
            F::Kf,
            R::NotFinite,
        ),
        (
            "zero observer cut-off",
            |c| c.joints[1].gains.observer_cutoff = 0.0,
            1,
            F::ObserverCutoff,
            R::OutOfRange,
        ),
        (
            "observer g·Ts > 1",
            |c| c.joints[1].gains.observer_cutoff = 5000.0,
            1,
            F::ObserverCutoff,
            R::OutOfRange,
        ),
        (
            "velocity g·Ts > 1",
            |c| c.joints[1].gains.velocity_cutoff = 1500.0,
            1,
            F::VelocityCutoff,
            R::OutOfRange,
        ),
        (
            "zero inertia",
            |c| c.joints[1].dynamics.inertia = 0.0,
            1,
            F::Inertia,
            R::OutOfRange,
        ),
        (
            "negative viscous",
            |c| c.joints[1].dynamics.viscous = -0.1,
            1,
            F::Viscous,
            R::OutOfRange,
        ),
        (
            "∞ Coulomb",
            |c| c.joints[1].dynamics.coulomb = f32::INFINITY,
            1,
            F::Coulomb,
            R::NotFinite,
        ),
        (
            "min −2000 rad",
            |c| c.joints[1].limits.position_min = -2000.0,
            1,
            F::PositionMin,
            R::OutOfRange,
        ),
        (
            "max below min",
            |c| c.joints[1].limits.position_max = -3.0,
            1,
            F::PositionMax,
            R::Inconsistent,
        ),
        (
            "zero velocity_max",
            |c| c.joints[1].limits.velocity_max = 0.0,
            1,
            F::VelocityMax,
            R::OutOfRange,
        ),
        (
            "zero torque_max",
            |c| c.joints[1].limits.torque_max = 0.0,
            1,
            F::TorqueMax,
            R::OutOfRange,
        ),
        (
            "torque beyond current_max",
            |c| c.joints[1].limits.torque_max = 20.0,
            1,
            F::TorqueMax,
            R::Inconsistent,
        ),
        (
            // 14 N·m needs 7 A of the 8 A trip (gear 100 × 0.02 N·m/A): reachable, but
            // within the 25 % margin.
            "saturation current too close to the trip",
            |c| c.joints[1].limits.torque_max = 14.0,
            1,
            F::TorqueMax,
            R::Inconsistent,
        ),
        (
            "600 A",
            |c| c.joints[1].limits.current_max = 600.0,
            1,
            F::CurrentMax,
            R::OutOfRange,
        ),
        (
            "negative tracking",
            |c| c.joints[1].limits.tracking_error_max = -1.0,
            1,
            F::TrackingErrorMax,
            R::OutOfRange,
        ),
        (
            "0 pole pairs",
            |c| c.joints[1].motor.pole_pairs = 0,
            1,
            F::PolePairs,
            R::OutOfRange,
        ),
        (
            "0 Ω",
            |c| c.joints[1].motor.resistance = 0.0,
            1,
            F::Resistance,
            R::OutOfRange,
        ),
        (
            "2 H",
            |c| c.joints[1].motor.inductance = 2.0,
            1,
            F::Inductance,
            R::OutOfRange,
        ),
        (
            "NaN kt",
            |c| c.joints[1].motor.torque_constant = f32::NAN,
            1,
            F::TorqueConstant,
            R::NotFinite,
        ),
        (
            "gear 0.5",
            |c| c.joints[1].motor.gear_ratio = 0.5,
            1,
            F::GearRatio,
            R::OutOfRange,
        ),
        (
            "direction 0",
            |c| c.joints[1].motor.direction = 0,
            1,
            F::Direction,
            R::OutOfRange,
        ),
        (
            "encoder offset 7 rad",
            |c| c.joints[1].motor.encoder_offset = 7.0,
            1,
            F::EncoderOffset,
            R::OutOfRange,
        ),
        (
            "NaN joint offset",
            |c| c.joints[1].motor.joint_offset = f32::NAN,
            1,
            F::JointOffset,
            R::NotFinite,
        ),
        (
            "bandwidth 20 000 rad/s",
            |c| c.joints[1].motor.current_bandwidth = 20_000.0,
            1,
            F::CurrentBandwidth,
            R::OutOfRange,
        ),
    ]
}

fn base() -> BoardConfig {
    board_config(&[crane_joint(3, 0.0), crane_joint(5, 0.0)])
}

fn last_result(host: &mut Host, controller: &mut Controller) -> Option<ConfigureResult> {
    host.poll(controller);
    host.inbox.iter().rev().find_map(|m| match m {
        ToHost::ConfigureResult(r) => Some(*r),
        _ => None,
    })
}

#[test]
fn every_field_is_validated_and_a_bad_one_is_never_applied() {
    let mut controller = Controller::new(identity(1, 2));
    let mut host = Host::new(1);
    host.open(&mut controller, &base());
    let applied = controller.joint_config(1).copied();
    let generation = controller.config_generation();
    let mut fields = Vec::new();
    for (what, mutate, joint, field, reason) in table() {
        let mut config = base();
        // Change a harmless field too, to see that nothing of a rejected config is applied.
        config.joints[1].gains.kp = 100.0;
        mutate(&mut config);
        host.send(&mut controller, &ToBoard::Configure(config));
        let result = last_result(&mut host, &mut controller);
        let expected = ConfigureResult::Rejected(ConfigRejection {
            joint,
            field,
            reason,
        });
        println!("{what:<28} → {result:?}");
        assert_eq!(result, Some(expected), "{what}");
        assert_eq!(
            controller.joint_config(1).copied(),
            applied,
            "{what}: not applied"
        );
        assert_eq!(controller.config_generation(), generation);
        fields.push(field);
    }

    // Configure while energised: rejected with Mode / NotStopped.
    let (mut joints, mut controller_out) = ([Default::default(); 2], [Default::default(); 2]);
    for (j, c) in joints.iter_mut().zip(0..) {
        let units = firmware::JointUnits::new(&base().joints[c].motor);
        let (turns, angle) = units.rotor_position(0.0);
        *j = firmware::CurrentFeedback {
            rotor: Ok(firmware::MotorPosition { turns, angle }),
            bus_voltage: 24.0,
            ..Default::default()
        };
    }
    host.arm(&mut controller, ArmMode::PositionHold);
    controller.servo_tick(&joints, &mut controller_out);
    assert_eq!(controller.mode(), protocol::Mode::PositionHold);
    host.send(&mut controller, &ToBoard::Configure(base()));
    let result = last_result(&mut host, &mut controller);
    println!("{:<28} → {result:?}", "Configure while armed");
    assert_eq!(
        result,
        Some(ConfigureResult::Rejected(ConfigRejection {
            joint: 255,
            field: F::Mode,
            reason: R::NotStopped
        }))
    );
    fields.push(F::Mode);

    let all = [
        F::JointCount,
        F::ServoHz,
        F::TelemetryDecimation,
        F::DiagnosticsDecimation,
        F::WatchdogTimeoutMs,
        F::TimeoutDamping,
        F::TimeoutTorqueLimit,
        F::BusVoltageMin,
        F::BusVoltageMax,
        F::Kp,
        F::Kd,
        F::Kf,
        F::ObserverCutoff,
        F::VelocityCutoff,
        F::Inertia,
        F::Viscous,
        F::Coulomb,
        F::PositionMin,
        F::PositionMax,
        F::VelocityMax,
        F::TorqueMax,
        F::CurrentMax,
        F::TrackingErrorMax,
        F::PolePairs,
        F::Resistance,
        F::Inductance,
        F::TorqueConstant,
        F::GearRatio,
        F::Direction,
        F::EncoderOffset,
        F::JointOffset,
        F::CurrentBandwidth,
        F::Mode,
    ];
    for f in all {
        assert!(fields.contains(&f), "{f:?} is exercised");
    }
    assert_eq!(
        controller.refusals().configs_rejected as usize,
        fields.len()
    );
}

#[test]
fn unconfigured_board_refuses_arm_and_a_valid_configure_applies_everything() {
    let mut controller = Controller::new(identity(1, 2));
    let mut host = Host::new(1);
    host.send(
        &mut controller,
        &ToBoard::Hello(protocol::Hello {
            protocol_version: protocol::PROTOCOL_VERSION,
            schema_hash: protocol::SCHEMA_HASH,
        }),
    );
    host.arm(&mut controller, ArmMode::Torque);
    let mut out = [firmware::CurrentCommand::default(); 2];
    controller.servo_tick(&[], &mut out);
    assert_eq!(controller.mode(), protocol::Mode::Stopped);
    assert_eq!(
        controller.last_arm_refusal(),
        Some(firmware::modes::ArmRefusal::NotConfigured)
    );
    assert!(controller.motor_config(0).is_none());

    let mut config = base();
    config.servo_hz = 2000;
    host.send(&mut controller, &ToBoard::Configure(config.clone()));
    assert_eq!(
        last_result(&mut host, &mut controller),
        Some(ConfigureResult::Accepted)
    );
    assert_eq!(controller.servo_hz(), 2000);
    assert_eq!(controller.joint_config(1).copied(), Some(config.joints[1]));
    assert_eq!(
        controller.motor_config(1),
        Some((config.joints[1].motor, config.joints[1].limits.current_max))
    );
}
