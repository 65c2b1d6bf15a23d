//! Validation of a [`BoardConfig`] received over the link.
//!
//! Every field is checked before anything is applied; the first bad field (board-level
//! fields first, then joints in order, fields in declaration order) is reported as a
//! [`ConfigRejection`] and the previous configuration stays. The accepted ranges:
//!
//! | field | accepted | reason otherwise |
//! |---|---|---|
//! | joint count | = the board's joint count | OutOfRange |
//! | `servo_hz` | 100 ..= 10 000 Hz, ≤ and dividing the current-loop rate | OutOfRange / Inconsistent |
//! | `telemetry_decimation`, `diagnostics_decimation` | ≥ 1 | OutOfRange |
//! | `watchdog_timeout_ms` | 1 ..= 10 000 ms (the watchdog cannot be switched off) | OutOfRange |
//! | timeout `damping`, `torque_limit` | 0 ..= 1000 | OutOfRange |
//! | `bus_voltage_min`, `bus_voltage_max` | (0, 100] V, min < max | OutOfRange / Inconsistent |
//! | `kp` | 0 ..= servo_hz² 1/s² | OutOfRange |
//! | `kd` | 0 ..= servo_hz 1/s (Kd·Ts ≤ 1) | OutOfRange |
//! | `kf` | 0 ..= 100 | OutOfRange |
//! | `observer_cutoff`, `velocity_cutoff` | (0, servo_hz] rad/s (g·Ts ≤ 1: forward Euler without ringing) | OutOfRange |
//! | `inertia` | (0, 1000] kg·m² | OutOfRange |
//! | `viscous`, `coulomb` | 0 ..= 1000 | OutOfRange |
//! | `position_min`, `position_max` | \|θ\| ≤ 1000 rad, min < max | OutOfRange / Inconsistent |
//! | `velocity_max` | (0, 10 000] rad/s | OutOfRange |
//! | `torque_max` | (0, 10 000] N·m, its current [`CURRENT_TRIP_MARGIN`] below `current_max` | OutOfRange / Inconsistent |
//! | `current_max` | (0, 500] A | OutOfRange |
//! | `tracking_error_max` | (0, 1000] rad | OutOfRange |
//! | `pole_pairs` | 1 ..= 64 | OutOfRange |
//! | `resistance` | (0, 100] Ω | OutOfRange |
//! | `inductance` | (0, 1] H | OutOfRange |
//! | `torque_constant` | (0, 100] N·m/A | OutOfRange |
//! | `gear_ratio` | 1 ..= 10 000 | OutOfRange |
//! | `direction` | +1 or −1 | OutOfRange |
//! | `encoder_offset` | \|φ\| ≤ 2π rad | OutOfRange |
//! | `joint_offset` | \|θ\| ≤ 1000 rad | OutOfRange |
//! | `current_bandwidth` | (0, 2π·current_loop_hz/10] rad/s | OutOfRange |
//!
//! Every real field must also be finite (NotFinite). The torque check means
//! `torque_max ≤ gear_ratio · torque_constant · current_max / CURRENT_TRIP_MARGIN`: the
//! servo's torque saturation keeps its current reference (the saturation current) at least
//! 25 % below the over-current trip `current_max`.

use core::f32::consts::TAU;
use protocol::{
    BoardConfig, ConfigField, ConfigRejection, JointConfig, RejectReason, ServoGains,
    CURRENT_TRIP_MARGIN,
};

/// Lowest accepted servo rate, Hz.
pub const SERVO_HZ_MIN: u32 = 100;
/// Highest accepted servo rate, Hz.
pub const SERVO_HZ_MAX: u32 = 10_000;
/// Longest accepted watchdog timeout, ms.
pub const WATCHDOG_TIMEOUT_MS_MAX: u16 = 10_000;
/// Highest accepted bus-voltage threshold, V.
pub const BUS_VOLTAGE_LIMIT: f32 = 100.0;

/// The `joint` value of a rejection that concerns a board-level field.
pub const BOARD_LEVEL: u8 = 255;

/// What the validator needs to know about the board.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BoardLimits {
    /// Joints the board drives.
    pub joint_count: u8,
    /// The board's fixed current-loop rate, Hz.
    pub current_loop_hz: u32,
}

/// Checks every field of `config` for a board with `limits`; `Ok` means it may be applied.
pub fn validate(config: &BoardConfig, limits: &BoardLimits) -> Result<(), ConfigRejection> {
    validate_board(config, limits)?;
    let servo_hz = config.servo_hz as f32;
    for (i, joint) in config.joints.iter().enumerate() {
        validate_joint(joint, servo_hz, limits.current_loop_hz as f32).map_err(
            |(field, reason)| ConfigRejection {
                joint: i as u8,
                field,
                reason,
            },
        )?;
    }
    Ok(())
}

fn board_err(field: ConfigField, reason: RejectReason) -> ConfigRejection {
    ConfigRejection {
        joint: BOARD_LEVEL,
        field,
        reason,
    }
}

fn validate_board(c: &BoardConfig, limits: &BoardLimits) -> Result<(), ConfigRejection> {
    use ConfigField as F;
    use RejectReason::{Inconsistent, OutOfRange};
    if c.joints.len() != usize::from(limits.joint_count) {
        return Err(board_err(F::JointCount, OutOfRange));
    }
    if !(SERVO_HZ_MIN..=SERVO_HZ_MAX).contains(&c.servo_hz) {
        return Err(board_err(F::ServoHz, OutOfRange));
    }
    if c.servo_hz > limits.current_loop_hz || !limits.current_loop_hz.is_multiple_of(c.servo_hz) {
        return Err(board_err(F::ServoHz, Inconsistent));
    }
    if c.telemetry_decimation == 0 {
        return Err(board_err(F::TelemetryDecimation, OutOfRange));
    }
    if c.diagnostics_decimation == 0 {
        return Err(board_err(F::DiagnosticsDecimation, OutOfRange));
    }
    if c.watchdog_timeout_ms == 0 || c.watchdog_timeout_ms > WATCHDOG_TIMEOUT_MS_MAX {
        return Err(board_err(F::WatchdogTimeoutMs, OutOfRange));
    }
    let wrap = |field| move |reason| board_err(field, reason);
    in_range(c.timeout_action.damping, 0.0, 1000.0).map_err(wrap(F::TimeoutDamping))?;
    in_range(c.timeout_action.torque_limit, 0.0, 1000.0).map_err(wrap(F::TimeoutTorqueLimit))?;
    positive_up_to(c.bus_voltage_min, BUS_VOLTAGE_LIMIT).map_err(wrap(F::BusVoltageMin))?;
    positive_up_to(c.bus_voltage_max, BUS_VOLTAGE_LIMIT).map_err(wrap(F::BusVoltageMax))?;
    if c.bus_voltage_max <= c.bus_voltage_min {
        return Err(board_err(F::BusVoltageMax, Inconsistent));
    }
    Ok(())
}

fn validate_joint(
    j: &JointConfig,
    servo_hz: f32,
    current_loop_hz: f32,
) -> Result<(), (ConfigField, RejectReason)> {
    use ConfigField as F;
    use RejectReason::{Inconsistent, OutOfRange};
    let at = |field| move |reason| (field, reason);
    let ServoGains {
        kp,
        kd,
        kf,
        observer_cutoff,
        velocity_cutoff,
    } = j.gains;
    in_range(kp, 0.0, servo_hz * servo_hz).map_err(at(F::Kp))?;
    in_range(kd, 0.0, servo_hz).map_err(at(F::Kd))?;
    in_range(kf, 0.0, 100.0).map_err(at(F::Kf))?;
    positive_up_to(observer_cutoff, servo_hz).map_err(at(F::ObserverCutoff))?;
    positive_up_to(velocity_cutoff, servo_hz).map_err(at(F::VelocityCutoff))?;

    let d = &j.dynamics;
    positive_up_to(d.inertia, 1000.0).map_err(at(F::Inertia))?;
    in_range(d.viscous, 0.0, 1000.0).map_err(at(F::Viscous))?;
    in_range(d.coulomb, 0.0, 1000.0).map_err(at(F::Coulomb))?;

    let l = &j.limits;
    in_range(l.position_min, -1000.0, 1000.0).map_err(at(F::PositionMin))?;
    in_range(l.position_max, -1000.0, 1000.0).map_err(at(F::PositionMax))?;
    if l.position_max <= l.position_min {
        return Err((F::PositionMax, Inconsistent));
    }
    positive_up_to(l.velocity_max, 10_000.0).map_err(at(F::VelocityMax))?;
    positive_up_to(l.torque_max, 10_000.0).map_err(at(F::TorqueMax))?;
    positive_up_to(l.current_max, 500.0).map_err(at(F::CurrentMax))?;
    positive_up_to(l.tracking_error_max, 1000.0).map_err(at(F::TrackingErrorMax))?;

    let m = &j.motor;
    if !(1..=64).contains(&m.pole_pairs) {
        return Err((F::PolePairs, OutOfRange));
    }
    positive_up_to(m.resistance, 100.0).map_err(at(F::Resistance))?;
    positive_up_to(m.inductance, 1.0).map_err(at(F::Inductance))?;
    positive_up_to(m.torque_constant, 100.0).map_err(at(F::TorqueConstant))?;
    in_range(m.gear_ratio, 1.0, 10_000.0).map_err(at(F::GearRatio))?;
    if m.direction != 1 && m.direction != -1 {
        return Err((F::Direction, OutOfRange));
    }
    in_range(m.encoder_offset, -TAU, TAU).map_err(at(F::EncoderOffset))?;
    in_range(m.joint_offset, -1000.0, 1000.0).map_err(at(F::JointOffset))?;
    positive_up_to(m.current_bandwidth, TAU * current_loop_hz / 10.0)
        .map_err(at(F::CurrentBandwidth))?;

    // Cross-field: the torque saturation's current must stay a margin below the trip.
    let saturation_current = l.torque_max / (m.gear_ratio * m.torque_constant);
    if saturation_current * CURRENT_TRIP_MARGIN > l.current_max {
        return Err((F::TorqueMax, Inconsistent));
    }
    Ok(())
}

/// `lo ≤ x ≤ hi` and finite.
fn in_range(x: f32, lo: f32, hi: f32) -> Result<(), RejectReason> {
    if !x.is_finite() {
        Err(RejectReason::NotFinite)
    } else if x < lo || x > hi {
        Err(RejectReason::OutOfRange)
    } else {
        Ok(())
    }
}

/// `0 < x ≤ hi` and finite.
fn positive_up_to(x: f32, hi: f32) -> Result<(), RejectReason> {
    in_range(x, 0.0, hi)?;
    if x > 0.0 {
        Ok(())
    } else {
        Err(RejectReason::OutOfRange)
    }
}
