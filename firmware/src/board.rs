//! Glue for simulations: `J` motor stages, their current loops and one [`Controller`],
//! stepped together one current-loop period at a time.
//!
//! [`Board::tick`] runs every joint's [`JointStage::step`] (the current loop, folding the
//! feedback over the servo period) once and, every `current_loop_hz / servo_hz`-th call,
//! [`Controller::servo_tick`] on the feedback of the period just ended. A real board does the
//! same split across two interrupt priorities, with the same [`JointStage`].

use crate::controller::{BoardIdentity, Controller};
use crate::current_loop::{CurrentCommand, CurrentFeedback, CurrentLoop};
use crate::hardware::{CycleCounter, MotorHardware};
use crate::joint_stage::JointStage;

/// `J` joints' hardware, current loops and their controller.
pub struct Board<H: MotorHardware, const J: usize> {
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
    /// A board driving `hardware` (one entry per joint). `identity.joint_count` is set to `J`.
    pub fn new(identity: BoardIdentity, hardware: [H; J]) -> Self {
        let identity = BoardIdentity {
            joint_count: J as u8,
            ..identity
        };
        Self {
            hardware,
            stages: core::array::from_fn(|_| JointStage::new()),
            controller: Controller::new(identity),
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
        let start = clock.map_or(0, |c| c.cycles());
        for (stage, (hw, cmd)) in self
            .stages
            .iter_mut()
            .zip(self.hardware.iter_mut().zip(&self.commands))
        {
            stage.step(hw, cmd);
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

    /// Reconfigures the current loops after the controller accepted a configuration (only
    /// possible while Stopped, so the power stages are off).
    fn apply_configuration(&mut self) {
        let generation = self.controller.config_generation();
        if generation == self.applied_generation {
            return;
        }
        let loop_hz = self.controller.identity().current_loop_hz as f32;
        for (j, stage) in self.stages.iter_mut().enumerate() {
            if let Some((motor, current_max)) = self.controller.motor_config(j) {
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
}

/// Placeholder clock type for [`Board::tick`] (never called).
struct NoClock;

impl CycleCounter for NoClock {
    fn cycles(&self) -> u32 {
        0
    }
}
