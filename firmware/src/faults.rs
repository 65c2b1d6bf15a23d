//! Fault detection for one joint, run every servo tick while energised.
//!
//! Each check returns the [`FaultCode`] it found; the controller latches the first one (in
//! joint order, then in the order below) and turns every power stage off.
//!
//! 1. measurements ([`measurement_fault`]): NonFinite (flagged by the current loop or a
//!    NaN/∞ reading), OverTemperature, GateDriver, OverCurrent (the current loop's latched
//!    fast trip, from a sampled phase current or the stage's hardware trip, or
//!    `√(id² + iq²) > current_max`), BusOverVoltage, BusUnderVoltage, EncoderLoss;
//! 2. motion ([`motion_fault`]): NonFinite angle / velocity, JointLimit, OverSpeed;
//! 3. control ([`tracking_fault`], [`output_fault`]): TrackingError, a non-finite torque
//!    reference.
//!
//! InterruptOverrun comes from [`crate::timing::LoopTimer`].

use crate::current_loop::CurrentFeedback;
use protocol::{FaultCode, JointLimits};

/// The board's DC bus thresholds, V.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BusLimits {
    /// Under-voltage threshold, V.
    pub min: f32,
    /// Over-voltage threshold, V.
    pub max: f32,
}

/// Faults visible in one joint's current-loop feedback.
pub fn measurement_fault(
    fb: &CurrentFeedback,
    limits: &JointLimits,
    bus: &BusLimits,
) -> Option<FaultCode> {
    let rotor_finite = fb.rotor.map_or(true, |r| r.angle.is_finite());
    if fb.non_finite || !crate::float::all_finite(&[fb.id, fb.iq, fb.bus_voltage]) || !rotor_finite
    {
        return Some(FaultCode::NonFinite);
    }
    if fb.over_temperature {
        return Some(FaultCode::OverTemperature);
    }
    if fb.gate_fault {
        return Some(FaultCode::GateDriver);
    }
    let i2 = fb.id * fb.id + fb.iq * fb.iq;
    if fb.over_current || i2 > limits.current_max * limits.current_max {
        return Some(FaultCode::OverCurrent);
    }
    if fb.bus_voltage > bus.max {
        return Some(FaultCode::BusOverVoltage);
    }
    if fb.bus_voltage < bus.min {
        return Some(FaultCode::BusUnderVoltage);
    }
    if fb.rotor.is_err() {
        return Some(FaultCode::EncoderLoss);
    }
    None
}

/// Faults in a joint's angle `position` (rad) and velocity estimate `velocity` (rad/s);
/// the joint limits only if `position_known` (not while homing finds the angle).
pub fn motion_fault(
    position: f32,
    velocity: f32,
    limits: &JointLimits,
    position_known: bool,
) -> Option<FaultCode> {
    if !position.is_finite() || !velocity.is_finite() {
        Some(FaultCode::NonFinite)
    } else if position_known && (position < limits.position_min || position > limits.position_max) {
        Some(FaultCode::JointLimit)
    } else if velocity.abs() > limits.velocity_max {
        Some(FaultCode::OverSpeed)
    } else {
        None
    }
}

/// Tracking-error fault for `error` = θref − θ, rad.
pub fn tracking_fault(error: f32, limits: &JointLimits) -> Option<FaultCode> {
    if !error.is_finite() {
        Some(FaultCode::NonFinite)
    } else if error.abs() > limits.tracking_error_max {
        Some(FaultCode::TrackingError)
    } else {
        None
    }
}

/// Fault in a computed torque reference `torque` (N·m) or current reference `iq_ref` (A).
pub fn output_fault(torque: f32, iq_ref: f32) -> Option<FaultCode> {
    if torque.is_finite() && iq_ref.is_finite() {
        None
    } else {
        Some(FaultCode::NonFinite)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::current_loop::MotorPosition;
    use crate::hardware::EncoderError;

    fn limits() -> JointLimits {
        JointLimits {
            position_min: -1.0,
            position_max: 1.0,
            velocity_max: 5.0,
            torque_max: 2.0,
            current_max: 10.0,
            tracking_error_max: 0.5,
        }
    }

    fn ok_feedback() -> CurrentFeedback {
        CurrentFeedback {
            rotor: Ok(MotorPosition {
                turns: 0,
                angle: 1.0,
            }),
            bus_voltage: 24.0,
            ..CurrentFeedback::default()
        }
    }

    #[test]
    fn each_measurement_fault_is_found() {
        let bus = BusLimits {
            min: 10.0,
            max: 30.0,
        };
        let l = limits();
        assert_eq!(measurement_fault(&ok_feedback(), &l, &bus), None);
        type Injection = fn(&mut CurrentFeedback);
        let cases: [(Injection, FaultCode); 9] = [
            (|f| f.non_finite = true, FaultCode::NonFinite),
            (|f| f.iq = f32::INFINITY, FaultCode::NonFinite),
            (|f| f.over_temperature = true, FaultCode::OverTemperature),
            (
                |f| {
                    f.over_temperature = true;
                    f.gate_fault = true;
                },
                FaultCode::OverTemperature,
            ),
            (|f| f.gate_fault = true, FaultCode::GateDriver),
            (|f| f.id = 10.5, FaultCode::OverCurrent),
            (|f| f.bus_voltage = 31.0, FaultCode::BusOverVoltage),
            (|f| f.bus_voltage = 9.0, FaultCode::BusUnderVoltage),
            (
                |f| f.rotor = Err(EncoderError::BadData),
                FaultCode::EncoderLoss,
            ),
        ];
        for (inject, code) in cases {
            let mut fb = ok_feedback();
            inject(&mut fb);
            assert_eq!(measurement_fault(&fb, &l, &bus), Some(code));
        }
    }

    #[test]
    fn motion_and_tracking_faults() {
        let l = limits();
        assert_eq!(motion_fault(0.0, 0.0, &l, true), None);
        assert_eq!(
            motion_fault(1.1, 0.0, &l, true),
            Some(FaultCode::JointLimit)
        );
        assert_eq!(motion_fault(1.1, 0.0, &l, false), None);
        assert_eq!(
            motion_fault(0.0, -6.0, &l, true),
            Some(FaultCode::OverSpeed)
        );
        assert_eq!(
            motion_fault(0.0, -6.0, &l, false),
            Some(FaultCode::OverSpeed)
        );
        assert_eq!(
            motion_fault(f32::NAN, 0.0, &l, true),
            Some(FaultCode::NonFinite)
        );
        assert_eq!(tracking_fault(0.6, &l), Some(FaultCode::TrackingError));
        assert_eq!(output_fault(f32::NAN, 0.0), Some(FaultCode::NonFinite));
    }
}
