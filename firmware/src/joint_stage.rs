//! One joint's current-loop side, as every board runs it: the [`CurrentLoop`] and the
//! feedback it folds over the running servo period for the servo to read.
//!
//! [`crate::Board`] (sim-board, hil-mock, the QEMU board) and the B-G431B-ESC1's current-loop
//! interrupt both drive their joints through this type, so what the chip does between two
//! servo ticks — configure without losing the turn count, step, fold the flags the servo must
//! not miss — is what the host tests exercise.
//!
//! Folding: flags (voltage limit, over-current trip, gate fault, over-temperature, non-finite
//! inputs) are OR-ed
//! over the period, an encoder error anywhere in the period is kept, the values (currents,
//! bus voltage, the rotor position when valid) are the latest.

use protocol::MotorConfig;

use crate::current_loop::{CurrentCommand, CurrentFeedback, CurrentLoop};
use crate::hardware::MotorHardware;

/// A joint's current loop plus its servo-period feedback.
#[derive(Debug, Clone)]
pub struct JointStage {
    current_loop: CurrentLoop,
    period: CurrentFeedback,
    period_started: bool,
    last: CurrentFeedback,
}

impl Default for JointStage {
    fn default() -> Self {
        Self::new()
    }
}

impl JointStage {
    /// An unconfigured stage (power held off) with an empty servo period.
    pub const fn new() -> Self {
        Self {
            current_loop: CurrentLoop::new(),
            period: CurrentFeedback::EMPTY,
            period_started: false,
            last: CurrentFeedback::EMPTY,
        }
    }

    /// Applies a motor configuration accepted by the controller: `current_max` is the
    /// over-current trip (A), `loop_hz` the current-loop rate (Hz). The multi-turn rotor
    /// position is kept: a Configure does not move the rotor.
    pub fn configure(&mut self, motor: &MotorConfig, current_max: f32, loop_hz: f32) {
        self.current_loop.configure(motor, current_max, loop_hz);
    }

    /// One current-loop period on `hw` with the servo's latest `cmd`; returns this period's
    /// feedback and folds it into the servo period's.
    #[inline(always)]
    pub fn step<H: MotorHardware>(&mut self, hw: &mut H, cmd: &CurrentCommand) -> CurrentFeedback {
        let fb = self.current_loop.step(hw, cmd);
        self.fold(fb);
        fb
    }

    /// Folds `fb` (a period the caller ran itself, e.g. during a calibration) into the servo
    /// period's feedback.
    #[inline(always)]
    pub fn fold(&mut self, fb: CurrentFeedback) {
        let acc = &self.period;
        let first = !self.period_started;
        self.period = CurrentFeedback {
            rotor: if first || acc.rotor.is_ok() {
                fb.rotor
            } else {
                acc.rotor
            },
            voltage_limited: fb.voltage_limited || (!first && acc.voltage_limited),
            over_current: fb.over_current || (!first && acc.over_current),
            gate_fault: fb.gate_fault || (!first && acc.gate_fault),
            over_temperature: fb.over_temperature || (!first && acc.over_temperature),
            non_finite: fb.non_finite || (!first && acc.non_finite),
            ..fb
        };
        self.period_started = true;
        self.last = fb;
    }

    /// Ends the servo period: returns its folded feedback (the default feedback if no
    /// current-loop period ran) and starts a new one.
    #[inline(always)]
    pub fn end_period(&mut self) -> CurrentFeedback {
        let fb = if self.period_started {
            self.period
        } else {
            CurrentFeedback::EMPTY
        };
        self.period_started = false;
        fb
    }

    /// The servo period's feedback so far, without ending it.
    pub fn period(&self) -> &CurrentFeedback {
        &self.period
    }

    /// The latest current-loop period's feedback.
    pub fn last_feedback(&self) -> &CurrentFeedback {
        &self.last
    }

    /// The current loop.
    pub fn current_loop(&self) -> &CurrentLoop {
        &self.current_loop
    }

    /// The current loop, mutable (to track the rotor while something else drives it, or to
    /// restart the turn count after the encoder's direction changed).
    pub fn current_loop_mut(&mut self) -> &mut CurrentLoop {
        &mut self.current_loop
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::current_loop::PowerStage;
    use crate::hardware::EncoderError;
    use crate::scripted::{motor, Scripted};

    const DRIVE: CurrentCommand = CurrentCommand {
        iq_ref: 1.0,
        power: PowerStage::Drive,
    };

    #[test]
    fn flags_and_encoder_errors_are_kept_over_the_period_values_are_latest() {
        let mut hw = Scripted::new();
        let mut stage = JointStage::new();
        stage.configure(&motor(), 10.0, 20_000.0);
        stage.step(&mut hw, &DRIVE);
        hw.angle = Err(EncoderError::NoResponse);
        stage.step(&mut hw, &DRIVE);
        hw.angle = Ok(1.0);
        hw.fault = true;
        stage.step(&mut hw, &DRIVE);
        hw.fault = false;
        hw.bus = 20.0;
        stage.step(&mut hw, &DRIVE);
        let period = stage.end_period();
        assert_eq!(period.rotor, Err(EncoderError::NoResponse));
        assert!(period.gate_fault, "a one-period fault is not lost");
        assert_eq!(period.bus_voltage, 20.0);
        // The next period starts clean.
        stage.step(&mut hw, &DRIVE);
        let next = stage.end_period();
        assert!(next.rotor.is_ok() && !next.gate_fault);
        assert_eq!(stage.end_period(), CurrentFeedback::EMPTY, "nothing ran");
    }

    #[test]
    fn configure_keeps_the_turn_count() {
        let mut hw = Scripted::new();
        let mut stage = JointStage::new();
        let off = CurrentCommand::default();
        let mut total = 0.0_f32;
        for _ in 0..30 {
            total += 0.6;
            hw.angle = Ok(total % core::f32::consts::TAU);
            stage.step(&mut hw, &off);
        }
        stage.configure(&motor(), 10.0, 20_000.0);
        stage.configure(&motor(), 5.0, 20_000.0);
        let p = stage.step(&mut hw, &off).rotor.expect("valid angle");
        assert!(
            p.turns >= 2 && (p.radians() - total).abs() < 1e-3,
            "{p:?} vs {total}"
        );
    }
}
