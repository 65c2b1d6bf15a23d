//! Glue for simulations: `J` motor stages, their current loops and one [`Controller`],
//! stepped together one current-loop period at a time.
//!
//! [`Board::tick`] runs every joint's [`JointStage::step`] (the current loop, folding the
//! feedback over the servo period) once and, every `current_loop_hz / servo_hz`-th call,
//! [`Controller::servo_tick`] on the feedback of the period just ended. A real board does the
//! same split across two interrupt priorities, with the same [`JointStage`].
//!
//! Settings: the board reads its [`SettingsStore`] once at construction
//! ([`crate::settings::load`]) and writes it whenever the controller asks (SetSettings, a
//! finished calibration), between two periods. When a configuration is applied, each joint's
//! stored settings are applied with it: the encoder is read reversed when its
//! `encoder_direction` is −1, and with a stored calibration the current-sense offsets are
//! subtracted and the calibrated encoder offset, resistance and inductance replace the
//! configuration's (see [`Corrected`]).
//!
//! Calibration: while the controller runs one, every joint's [`Calibration`] drives that
//! joint's raw hardware instead of the current loop (which keeps tracking the rotor, so the
//! turn count survives); Stop aborts it.

use protocol::{JointSettings, MotorConfig};

use crate::calibration::{Calibration, Progress};
use crate::controller::{BoardIdentity, Controller};
use crate::current_loop::{CurrentCommand, CurrentFeedback, CurrentLoop};
use crate::hardware::{
    BusVoltage, CurrentSense, CycleCounter, Encoder, EncoderError, GateDriver, MotorHardware,
    PhasePwm,
};
use crate::joint_stage::JointStage;
use crate::settings::{self, MemoryStore, SettingsStore, SETTINGS_BLOCK_LEN};

/// A joint's stored corrections, applied to its raw hardware: encoder direction and
/// current-sense offsets.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Correction {
    /// Read the encoder reversed (`TAU − angle`).
    pub reversed: bool,
    /// Subtracted from each phase current, A.
    pub offsets: [f32; 3],
}

impl Correction {
    /// The correction of a joint with stored settings `joint` (none: no correction) on
    /// hardware whose encoder already reads reversed when `reading_reversed` (a board that
    /// applies the stored direction in the encoder peripheral at boot): reversed when the
    /// stored `encoder_direction` and the hardware's disagree; the stored calibration's
    /// current-sense offsets, A.
    pub fn for_joint(joint: Option<&JointSettings>, reading_reversed: bool) -> Self {
        let stored_reversed = joint.is_some_and(|s| s.encoder_direction < 0);
        Self {
            reversed: stored_reversed != reading_reversed,
            offsets: joint
                .and_then(|s| s.calibration)
                .map_or([0.0; 3], |c| c.current_offsets),
        }
    }
}

/// `motor` with a joint's stored calibration applied: its encoder offset (rad), resistance
/// (Ω) and inductance (H) replace the configured ones; unchanged without one.
pub fn calibrated_motor(motor: &MotorConfig, joint: Option<&JointSettings>) -> MotorConfig {
    match joint.and_then(|s| s.calibration) {
        Some(c) => MotorConfig {
            encoder_offset: c.encoder_offset,
            resistance: c.resistance,
            inductance: c.inductance,
            ..*motor
        },
        None => *motor,
    }
}

/// A joint's hardware seen through its [`Correction`].
pub struct Corrected<'a, H> {
    hw: &'a mut H,
    correction: Correction,
}

impl<'a, H> Corrected<'a, H> {
    /// `hw` corrected by `correction`.
    pub fn new(hw: &'a mut H, correction: Correction) -> Self {
        Self { hw, correction }
    }
}

impl<H: PhasePwm> PhasePwm for Corrected<'_, H> {
    const DUTY_MAX: f32 = H::DUTY_MAX;
    #[inline(always)]
    fn set_duties(&mut self, duties: [f32; 3]) {
        self.hw.set_duties(duties)
    }
    #[inline(always)]
    fn enable(&mut self) {
        self.hw.enable()
    }
    #[inline(always)]
    fn disable(&mut self) {
        self.hw.disable()
    }
    #[inline(always)]
    fn brake(&mut self) {
        self.hw.brake()
    }
    #[inline(always)]
    fn is_enabled(&self) -> bool {
        self.hw.is_enabled()
    }
    #[inline(always)]
    fn take_hardware_trip(&mut self) -> bool {
        self.hw.take_hardware_trip()
    }
}

impl<H: CurrentSense> CurrentSense for Corrected<'_, H> {
    #[inline(always)]
    fn phase_currents(&mut self) -> [f32; 3] {
        let i = self.hw.phase_currents();
        let o = self.correction.offsets;
        [i[0] - o[0], i[1] - o[1], i[2] - o[2]]
    }
}

impl<H: BusVoltage> BusVoltage for Corrected<'_, H> {
    #[inline(always)]
    fn bus_voltage(&mut self) -> f32 {
        self.hw.bus_voltage()
    }
}

impl<H: Encoder> Encoder for Corrected<'_, H> {
    #[inline(always)]
    fn angle(&mut self) -> Result<f32, EncoderError> {
        let a = self.hw.angle()?;
        if self.correction.reversed && a > 0.0 {
            Ok(core::f32::consts::TAU - a)
        } else {
            Ok(a)
        }
    }
}

impl<H: GateDriver> GateDriver for Corrected<'_, H> {
    #[inline(always)]
    fn fault(&mut self) -> bool {
        self.hw.fault()
    }
    #[inline(always)]
    fn over_temperature(&mut self) -> bool {
        self.hw.over_temperature()
    }
}

/// `J` joints' hardware, current loops and their controller, with the settings store `S`.
pub struct Board<H: MotorHardware, const J: usize, S: SettingsStore = MemoryStore> {
    store: S,
    corrections: [Correction; J],
    calibrations: [Option<Calibration>; J],
    hardware: [H; J],
    stages: [JointStage; J],
    controller: Controller,
    commands: [CurrentCommand; J],
    period: [CurrentFeedback; J],
    ticks_in_period: u32,
    ticks: u64,
    applied_generation: u32,
}

impl<H: MotorHardware, const J: usize> Board<H, J> {
    /// A board driving `hardware` (one entry per joint) with an erased [`MemoryStore`]: never
    /// configured, id `identity.board_id`. `identity.joint_count` is set to `J`.
    pub fn new(identity: BoardIdentity, hardware: [H; J]) -> Self {
        Self::with_store(identity, hardware, MemoryStore::erased())
    }
}

impl<H: MotorHardware, const J: usize, S: SettingsStore> Board<H, J, S> {
    /// A board driving `hardware` whose settings are read from `store` now (boot).
    /// `identity.board_id` is the id used when the store holds no valid settings.
    pub fn with_store(identity: BoardIdentity, hardware: [H; J], mut store: S) -> Self {
        let identity = BoardIdentity {
            joint_count: J as u8,
            ..identity
        };
        let (loaded_settings, loaded) = settings::load(&mut store, identity.board_id, J);
        Self {
            store,
            corrections: [Correction::default(); J],
            calibrations: core::array::from_fn(|_| None),
            hardware,
            stages: core::array::from_fn(|_| JointStage::new()),
            controller: Controller::with_settings(identity, loaded_settings, loaded),
            commands: [CurrentCommand::default(); J],
            period: [CurrentFeedback::default(); J],
            ticks_in_period: 0,
            ticks: 0,
            applied_generation: 0,
        }
    }

    /// One current-loop period for every joint (and a servo step when one is due).
    pub fn tick(&mut self) {
        self.step(None::<&NoClock>);
    }

    /// As [`Board::tick`], also measuring both loops with `clock` and reporting the counts to
    /// the controller's loop timing.
    pub fn tick_timed<C: CycleCounter>(&mut self, clock: &C) {
        self.step(Some(clock));
    }

    fn step<C: CycleCounter>(&mut self, clock: Option<&C>) {
        self.apply_configuration();
        self.write_settings();
        let start = clock.map_or(0, |c| c.cycles());
        if self.controller.is_calibrating() {
            self.calibrate();
        } else {
            for (j, (stage, (hw, cmd))) in self
                .stages
                .iter_mut()
                .zip(self.hardware.iter_mut().zip(&self.commands))
                .enumerate()
            {
                stage.step(&mut Corrected::new(hw, self.corrections[j]), cmd);
            }
        }
        let current_cycles = clock.map_or(0, |c| c.cycles().wrapping_sub(start));
        self.ticks = self.ticks.wrapping_add(1);
        self.ticks_in_period += 1;
        let servo_cycles = if self.ticks_in_period >= self.divider() {
            self.ticks_in_period = 0;
            for (fb, stage) in self.period.iter_mut().zip(&mut self.stages) {
                *fb = stage.end_period();
            }
            let start = clock.map_or(0, |c| c.cycles());
            self.controller.servo_tick(&self.period, &mut self.commands);
            clock.map_or(0, |c| c.cycles().wrapping_sub(start))
        } else {
            0
        };
        if clock.is_some() {
            self.controller.record_timing(current_cycles, servo_cycles);
        }
    }

    /// Current-loop periods per servo tick.
    pub fn divider(&self) -> u32 {
        let servo_hz = self.controller.servo_hz().max(1);
        (self.controller.identity().current_loop_hz / servo_hz).max(1)
    }

    /// Writes the settings the controller asks to be stored, and tells it how that went.
    fn write_settings(&mut self) {
        let Some(pending) = self.controller.pending_store() else {
            return;
        };
        let mut block = [0u8; SETTINGS_BLOCK_LEN];
        let ok =
            settings::encode(pending, J, &mut block).is_ok() && self.store.write(&block).is_ok();
        self.controller.store_finished(ok);
    }

    /// One period of the calibration: starts it, steps every joint's, aborts it on request.
    fn calibrate(&mut self) {
        let loop_hz = self.controller.identity().current_loop_hz as f32;
        if let Some(request) = self.controller.take_calibration_start() {
            for (j, slot) in self.calibrations.iter_mut().enumerate() {
                *slot = self.controller.motor_config(j).map(|(motor, current_max)| {
                    Calibration::new(&motor, request.current, current_max, loop_hz)
                });
            }
        }
        let abort = self.controller.calibration_abort_requested();
        for j in 0..J {
            let hw = &mut self.hardware[j];
            let Some(cal) = self.calibrations[j].as_mut() else {
                hw.disable();
                continue;
            };
            if abort {
                cal.abort(hw);
                self.calibrations[j] = None;
                continue;
            }
            let progress = cal.step(hw);
            // Keep the turn count while the calibration turns the rotor.
            let reading = Corrected::new(hw, self.corrections[j]).angle();
            let rotor = self.stages[j].current_loop_mut().track_rotor(reading);
            self.stages[j].fold(CurrentFeedback {
                rotor,
                ..CurrentFeedback::EMPTY
            });
            match progress {
                Progress::Running(step) => self.controller.calibration_progress(j, step),
                Progress::Finished(result) => {
                    self.calibrations[j] = None;
                    self.controller.calibration_finished(j, result);
                }
            }
        }
        if abort {
            self.controller.calibration_aborted();
        }
    }

    /// Reconfigures the current loops after the controller accepted a configuration (only
    /// possible while Stopped, so the power stages are off), with each joint's stored
    /// settings applied.
    fn apply_configuration(&mut self) {
        let generation = self.controller.config_generation();
        if generation == self.applied_generation {
            return;
        }
        let loop_hz = self.controller.identity().current_loop_hz as f32;
        for (j, stage) in self.stages.iter_mut().enumerate() {
            let joint = self.controller.board_settings().joints.get(j).copied();
            let correction = Correction::for_joint(joint.as_ref(), false);
            if correction.reversed != self.corrections[j].reversed {
                stage.current_loop_mut().restart_turns();
            }
            self.corrections[j] = correction;
            if let Some((motor, current_max)) = self.controller.motor_config(j) {
                let motor = calibrated_motor(&motor, joint.as_ref());
                stage.configure(&motor, current_max, loop_hz);
            }
            stage.end_period();
        }
        self.applied_generation = generation;
        self.ticks_in_period = 0;
    }

    /// Link in: bytes received from the host.
    pub fn receive(&mut self, bytes: &[u8]) {
        self.controller.receive(bytes);
    }

    /// Link out: copies pending outgoing bytes into `out`; returns how many.
    pub fn transmit(&mut self, out: &mut [u8]) -> usize {
        self.controller.transmit(out)
    }

    /// Joint `i`'s hardware (to advance a simulated motor or inject faults).
    pub fn hardware_mut(&mut self, i: usize) -> Option<&mut H> {
        self.hardware.get_mut(i)
    }

    /// Joint `i`'s hardware.
    pub fn hardware(&self, i: usize) -> Option<&H> {
        self.hardware.get(i)
    }

    /// The controller.
    pub fn controller(&self) -> &Controller {
        &self.controller
    }

    /// The controller, mutable (timing reports, overrun injection).
    pub fn controller_mut(&mut self) -> &mut Controller {
        &mut self.controller
    }

    /// Joint `i`'s current loop.
    pub fn current_loop(&self, i: usize) -> Option<&CurrentLoop> {
        self.stages.get(i).map(JointStage::current_loop)
    }

    /// Joint `i`'s feedback from the latest current-loop period.
    pub fn last_feedback(&self, i: usize) -> Option<&CurrentFeedback> {
        self.stages.get(i).map(JointStage::last_feedback)
    }

    /// Joint `i`'s command from the latest servo tick.
    pub fn command(&self, i: usize) -> Option<&CurrentCommand> {
        self.commands.get(i)
    }

    /// Current-loop periods since construction.
    pub fn ticks(&self) -> u64 {
        self.ticks
    }

    /// The settings store.
    pub fn store(&self) -> &S {
        &self.store
    }

    /// The settings store, mutable (to corrupt it or make it fail in tests).
    pub fn store_mut(&mut self) -> &mut S {
        &mut self.store
    }

    /// Takes the board apart into its hardware and store (a reset keeps both: build a new
    /// board from them with [`Board::with_store`]).
    pub fn into_parts(self) -> ([H; J], S) {
        (self.hardware, self.store)
    }

    /// Joint `j`'s stored corrections in use (applied at the last configuration).
    pub fn correction(&self, j: usize) -> Option<Correction> {
        self.corrections.get(j).copied()
    }
}

/// Placeholder clock type for [`Board::tick`] (never called).
struct NoClock;

impl CycleCounter for NoClock {
    fn cycles(&self) -> u32 {
        0
    }
}
