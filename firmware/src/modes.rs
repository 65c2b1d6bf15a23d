//! The board's mode state machine.
//!
//! ```text
//!            Arm(mode)                      watchdog expired
//! Stopped ─────────────▶ PositionHold ─┐  ─────────────────▶ Timeout ─┐
//!    ▲                   Torque        ├─ Arm(other) switches          │
//!    │                   BilateralFollower                             │ fault
//!    │                   BilateralLeader ┘ ───────── fault ──────▶ Fault ◀┘
//!    └──────────────────────── Stop (from every mode) ───────────────────┘
//! ```
//!
//! Timeout and Fault are latched: Arm is refused there and only Stop leaves them. Arm is also
//! refused until a configuration has been accepted and a Hello with our protocol version and
//! schema hash has been received.

use protocol::{ArmMode, Mode};

/// Why an Arm request was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ArmRefusal {
    /// No configuration accepted yet (joint parameters unknown).
    NotConfigured,
    /// No Hello received yet, or the last Hello's version / schema hash differed from ours.
    NoMatchingHello,
    /// The board is in Timeout or Fault: Stop first.
    Latched,
    /// A calibration is running (Stop aborts it).
    Calibrating,
    /// The stored settings were refused at boot; set valid settings first.
    SettingsRefused,
    /// A homing search is running (Stop aborts it).
    Homing,
}

/// The operating mode an [`ArmMode`] selects.
pub fn mode_of(arm: ArmMode) -> Mode {
    Mode::from(arm)
}

/// Whether the power stage may drive in `mode` (every mode but Stopped and Fault).
pub fn is_energised(mode: Mode) -> bool {
    !matches!(mode, Mode::Stopped | Mode::Fault)
}

/// Whether `mode` is latched (only Stop leaves it).
pub fn is_latched(mode: Mode) -> bool {
    matches!(mode, Mode::Timeout | Mode::Fault)
}

/// The mode after an Arm request in `current`, or why it is refused.
pub fn arm(
    current: Mode,
    request: ArmMode,
    configured: bool,
    hello_matched: bool,
) -> Result<Mode, ArmRefusal> {
    if is_latched(current) {
        Err(ArmRefusal::Latched)
    } else if !configured {
        Err(ArmRefusal::NotConfigured)
    } else if !hello_matched {
        Err(ArmRefusal::NoMatchingHello)
    } else {
        Ok(mode_of(request))
    }
}

/// The mode after the watchdog expired in `current`: operating modes go to Timeout, others
/// stay.
pub fn on_watchdog_expired(current: Mode) -> Mode {
    if is_energised(current) {
        Mode::Timeout
    } else {
        current
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn latched_modes_refuse_arm_and_stopped_needs_config_and_hello() {
        let m = ArmMode::PositionHold;
        assert_eq!(arm(Mode::Fault, m, true, true), Err(ArmRefusal::Latched));
        assert_eq!(arm(Mode::Timeout, m, true, true), Err(ArmRefusal::Latched));
        assert_eq!(
            arm(Mode::Stopped, m, false, true),
            Err(ArmRefusal::NotConfigured)
        );
        assert_eq!(
            arm(Mode::Stopped, m, true, false),
            Err(ArmRefusal::NoMatchingHello)
        );
        assert_eq!(arm(Mode::Stopped, m, true, true), Ok(Mode::PositionHold));
        assert_eq!(
            arm(Mode::PositionHold, ArmMode::Torque, true, true),
            Ok(Mode::Torque)
        );
        assert_eq!(on_watchdog_expired(Mode::Torque), Mode::Timeout);
        assert_eq!(on_watchdog_expired(Mode::Stopped), Mode::Stopped);
        assert_eq!(on_watchdog_expired(Mode::Fault), Mode::Fault);
    }
}
