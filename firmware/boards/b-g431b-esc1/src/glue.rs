//! The ESC1's control glue that touches no register: what the current-loop interrupt and the
//! servo task decide each period, written over the board's motor stage as traits, so the
//! code the chip runs is the code the host tests below run. `crate::control` (ARM only) is
//! the thin rest: loop timing, the watchdog feed, the ADC flags, the link, LED and button.
//!
//! - [`CurrentGlue::period`]: one PWM period. Takes a new motor configuration (the stage is
//!   reconfigured, the turn count kept, the hardware trip moved), starts a requested
//!   calibration only while the power is off and a configuration exists, forces the power
//!   off when the servo has stalled (and tells the caller to stop feeding the watchdog), steps
//!   `firmware::JointStage` or the calibration, and says when a servo tick is due.
//! - [`ServoGlue::plan`]: a servo tick's decisions: hand a new configuration down (once per
//!   accepted Configure, with the joint's stored settings), the current-loop divider, a
//!   calibration start on a button press while Stopped.
//! - The link-started calibration (`ToBoard::Calibrate`): the firmware core's
//!   `firmware::calibration::Calibration`, what the rig and the QEMU board run, here preceded
//!   by its index search (the ABZ encoder has no absolute angle before its index). The servo
//!   hands the start and abort requests down ([`ServoPlan::link_start`],
//!   [`ServoPlan::link_abort`]) and the step and end back ([`Handback::link_step`],
//!   [`Handback::link_end`]) to the controller. Its result's `encoder_direction` is
//!   relative to the raw counting direction ([`in_stored_direction`]); at the next Configure
//!   the stored calibration replaces the configured encoder offset, R and L and its
//!   current-sense offsets are subtracted, and a stored direction the encoder peripheral does
//!   not apply yet (it takes the stored one at boot) is applied in software
//!   (`firmware::board::Corrected`).
//! - [`Exchange`]: the only state the two share (an RTIC resource on the chip), with
//!   [`Exchange::take_feedback`] and [`Exchange::hand_over`] for the servo's two locks.

use crate::board::{PWM_HZ, SERVO_HZ_DEFAULT};
use crate::calibration::{Calibration, CalibrationSettings, Outcome};
use crate::heartbeat::ServoHeartbeat;
use crate::over_current::BreakEvent;
use firmware::board::{calibrated_motor, Corrected, Correction};
use firmware::calibration::{self as link, Progress};
use firmware::hardware::{Encoder, EncoderError, MotorHardware};
use firmware::{CurrentCommand, CurrentFeedback, JointStage, MotorPosition, PowerStage};
use protocol::{
    CalibrationFailure, CalibrationResult, CalibrationStep, FaultCode, JointSettings, Mode,
    MotorConfig,
};

/// A motor configuration handed to the current loop: the motor, `current_max` (A) and the
/// joint's stored settings (direction, calibration) at the time of the Configure.
pub type Reconfigure = (MotorConfig, f32, Option<JointSettings>);

/// How a link-started calibration ended, for the controller.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LinkEnd {
    /// Finished: measured (`encoder_direction` relative to the raw counting direction,
    /// see [`in_stored_direction`]), or why not.
    Finished(Result<CalibrationResult, CalibrationFailure>),
    /// Aborted on the controller's request (Stop or AbortCalibration): power stage off.
    Aborted,
}

/// How a calibration run ended, as the servo task reports it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CalibrationReport {
    /// The state machine finished (successfully or with a diagnosis).
    Finished(Outcome),
    /// A phase current exceeded the configured `current_max`, or the hardware trip fired:
    /// power stage off.
    AbortedOverCurrent,
    /// The board reported a power-stage fault (a failed start-up check): power stage off.
    AbortedGateFault,
    /// The board is over temperature: power stage off.
    AbortedOverTemperature,
    /// The host asked for power while calibrating: calibration dropped.
    AbortedByCommand,
    /// The servo task stopped ticking: calibration dropped, power stage off.
    AbortedServoStalled,
}

/// What the current loop and the servo exchange (an RTIC shared resource).
pub struct Exchange {
    /// The servo's latest command.
    pub command: CurrentCommand,
    /// The last complete servo period's feedback (folded by `JointStage`).
    pub ready: CurrentFeedback,
    /// Current-loop periods into the running servo period.
    pub ticks_in_period: u32,
    /// Current-loop periods per servo tick.
    pub divider: u32,
    /// Cycles of the last current-loop period.
    pub current_cycles: u32,
    /// Overruns seen since the servo last looked.
    pub overruns: u32,
    /// A new motor configuration for the current loop (after Configure was accepted).
    pub reconfigure: Option<Reconfigure>,
    /// A calibration the servo asks the current loop to start.
    pub calibration_request: Option<CalibrationSettings>,
    /// How the last calibration ended (taken by the servo).
    pub calibration_report: Option<CalibrationReport>,
    /// A link calibration the servo asks the current loop to start: the test current, A.
    pub link_request: Option<f32>,
    /// The controller asks for the running link calibration to be aborted.
    pub link_abort: bool,
    /// The step the running link calibration is in.
    pub link_step: Option<CalibrationStep>,
    /// How the last link calibration ended (taken by the servo).
    pub link_end: Option<LinkEnd>,
    /// Whether a calibration is running.
    pub calibrating: bool,
    /// Whether the encoder has seen its index (angle is absolute).
    pub encoder_indexed: bool,
    /// Whether the encoder counts reversed (after a calibration flipped it).
    pub encoder_reversed: bool,
    /// Latest raw NTC reading, counts.
    pub ntc_raw: u16,
    /// Current-loop periods since the servo last ticked.
    pub heartbeat: ServoHeartbeat,
    /// TIM1 break events since boot (the hardware over-current trip), as the current loop
    /// counted them.
    pub break_count: u32,
    /// The latest TIM1 break event.
    pub last_break: BreakEvent,
    /// The hardware trip level in force, A (infinite when the trip is not armed).
    pub hardware_trip_a: f32,
}

/// What the servo takes back from the current loop after handing its tick over.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Handback {
    /// How the last calibration ended, once.
    pub report: Option<CalibrationReport>,
    /// The step the running link calibration is in.
    pub link_step: Option<CalibrationStep>,
    /// How the last link calibration ended, once.
    pub link_end: Option<LinkEnd>,
    /// Whether a calibration is running.
    pub calibrating: bool,
    /// Whether the encoder has seen its index.
    pub indexed: bool,
    /// Whether the encoder counts reversed.
    pub reversed: bool,
    /// Latest raw NTC reading, counts.
    pub ntc_raw: u16,
    /// TIM1 break events since boot, the latest one, and the hardware trip level (A).
    pub breaks: (u32, BreakEvent, f32),
}

impl Exchange {
    /// Power off, nothing measured, the default servo rate.
    pub const fn new() -> Self {
        Self {
            command: CurrentCommand {
                iq_ref: 0.0,
                power: PowerStage::Off,
            },
            ready: CurrentFeedback::EMPTY,
            ticks_in_period: 0,
            divider: PWM_HZ / SERVO_HZ_DEFAULT,
            current_cycles: 0,
            overruns: 0,
            reconfigure: None,
            calibration_request: None,
            calibration_report: None,
            link_request: None,
            link_abort: false,
            link_step: None,
            link_end: None,
            calibrating: false,
            encoder_indexed: false,
            encoder_reversed: false,
            ntc_raw: 0,
            heartbeat: ServoHeartbeat::new(),
            break_count: 0,
            last_break: BreakEvent {
                flags: 0,
                phases: 0,
            },
            hardware_trip_a: f32::INFINITY,
        }
    }

    /// The servo's first lock of a tick: marks the heartbeat, and takes the last servo
    /// period's feedback, the last current-loop cycles and the overruns seen since.
    pub fn take_feedback(&mut self) -> (CurrentFeedback, u32, u32) {
        self.heartbeat.servo_ran();
        let overruns = self.overruns;
        self.overruns = 0;
        (self.ready, self.current_cycles, overruns)
    }

    /// The servo's second lock of a tick: its `command` and `plan` down (a new configuration
    /// restarts the servo period's count; a calibration is only requested when none runs),
    /// what the current loop reported back.
    pub fn hand_over(&mut self, command: CurrentCommand, plan: &ServoPlan) -> Handback {
        self.command = command;
        if let Some(c) = plan.reconfigure {
            self.reconfigure = Some(c);
            self.ticks_in_period = 0;
        }
        self.divider = plan.divider;
        if let CalibrationStart::Start(settings) = plan.calibration {
            if !self.calibrating {
                self.calibration_request = Some(settings);
            }
        }
        if let Some(current) = plan.link_start {
            self.link_request = Some(current);
        }
        self.link_abort |= plan.link_abort;
        Handback {
            report: self.calibration_report.take(),
            link_step: self.link_step,
            link_end: self.link_end.take(),
            calibrating: self.calibrating,
            indexed: self.encoder_indexed,
            reversed: self.encoder_reversed,
            ntc_raw: self.ntc_raw,
            breaks: (self.break_count, self.last_break, self.hardware_trip_a),
        }
    }
}

impl Default for Exchange {
    fn default() -> Self {
        Self::new()
    }
}

/// What the current-loop glue needs from the board's motor stage beyond the core's traits.
pub trait BoardMotor: MotorHardware {
    /// Flips the encoder's counting direction (a calibration found it reversed).
    fn reverse_encoder(&mut self);
    /// Whether the encoder has seen its index (its angle is absolute).
    fn encoder_indexed(&self) -> bool;
    /// Whether the encoder counts reversed.
    fn encoder_reversed(&self) -> bool;
    /// The latest raw NTC reading, counts.
    fn ntc_raw(&self) -> u16;
    /// Moves the hardware over-current trip to follow a configured `current_max`, A.
    fn set_trip_current_max(&mut self, current_max: f32);
    /// TIM1 break events since boot, the latest one, and the hardware trip level (A).
    fn breaks(&self) -> (u32, BreakEvent, f32);
}

/// What one current-loop period asks of the caller.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PeriodOutcome {
    /// A servo tick is due (pend the servo task).
    pub servo_due: bool,
    /// The servo is alive: feed the independent watchdog.
    pub feed_watchdog: bool,
}

/// The current loop's state besides the motor: the joint stage, the accepted configuration
/// and a running calibration.
pub struct CurrentGlue {
    stage: JointStage,
    motor_config: Option<Reconfigure>,
    correction: Correction,
    calibration: Option<Calibration>,
    link: Option<link::Calibration>,
    reversed_once: bool,
}

impl CurrentGlue {
    /// Unconfigured: the power stays off until a configuration arrives.
    pub fn new() -> Self {
        Self {
            stage: JointStage::new(),
            motor_config: None,
            correction: Correction::default(),
            calibration: None,
            link: None,
            reversed_once: false,
        }
    }

    /// The joint stage (current loop and its feedback fold).
    pub fn stage(&self) -> &JointStage {
        &self.stage
    }

    /// The correction applied to the motor's readings (stored direction not yet applied
    /// by the encoder peripheral, stored current-sense offsets).
    pub fn correction(&self) -> Correction {
        self.correction
    }

    /// Applies the motor configuration (again) with the joint's stored settings: PI states
    /// cleared, turn count kept (restarted when the direction the readings are corrected to
    /// changes); the hardware trip follows `current_max`.
    fn apply_config<M: BoardMotor>(&mut self, motor: &mut M) {
        if let Some((config, current_max, joint)) = &self.motor_config {
            let correction = Correction::for_joint(joint.as_ref(), motor.encoder_reversed());
            if correction.reversed != self.correction.reversed {
                self.stage.current_loop_mut().restart_turns();
            }
            self.correction = correction;
            let config = calibrated_motor(config, joint.as_ref());
            self.stage.configure(&config, *current_max, PWM_HZ as f32);
            motor.set_trip_current_max(*current_max);
        }
    }

    /// One PWM period on `motor` with the shared `x`.
    #[inline(always)]
    pub fn period<M: BoardMotor>(&mut self, motor: &mut M, x: &mut Exchange) -> PeriodOutcome {
        if let Some(config) = x.reconfigure.take() {
            self.motor_config = Some(config);
            self.apply_config(motor);
            self.stage.end_period();
        }
        if let Some(settings) = x.calibration_request.take() {
            if x.command.power == PowerStage::Off && self.motor_config.is_some() {
                self.calibration = Some(Calibration::new(settings));
                self.reversed_once = false;
                x.calibrating = true;
            }
        }
        if let Some(current) = x.link_request.take() {
            self.start_link(current, x);
        }
        let servo_alive = x.heartbeat.period(x.divider);
        let command = if servo_alive {
            x.command
        } else {
            CurrentCommand::default()
        };
        if self.calibration.is_some() {
            self.calibration_step(motor, x, servo_alive);
        } else if self.link.is_some() {
            self.link_step(motor, x, servo_alive);
        } else {
            if x.link_abort {
                // Nothing runs (it just ended): the controller still waits for the answer.
                x.link_abort = false;
                x.link_end.get_or_insert(LinkEnd::Aborted);
            }
            self.stage
                .step(&mut Corrected::new(motor, self.correction), &command);
        }
        x.ticks_in_period += 1;
        let servo_due = x.ticks_in_period >= x.divider;
        if servo_due {
            x.ticks_in_period = 0;
            x.ready = self.stage.end_period();
        }
        (x.break_count, x.last_break, x.hardware_trip_a) = motor.breaks();
        x.encoder_indexed = motor.encoder_indexed();
        x.encoder_reversed = motor.encoder_reversed();
        x.ntc_raw = motor.ntc_raw();
        PeriodOutcome {
            servo_due,
            feed_watchdog: servo_alive,
        }
    }

    /// One calibration period (the current loop does not drive); folds its feedback. Kept
    /// out of line (in flash on the chip): it is not time-critical.
    #[inline(never)]
    fn calibration_step<M: BoardMotor>(
        &mut self,
        motor: &mut M,
        x: &mut Exchange,
        servo_alive: bool,
    ) {
        let currents = motor.phase_currents();
        let bus_voltage = motor.bus_voltage();
        let gate_fault = motor.fault();
        let over_temperature = motor.over_temperature();
        let limit = self.motor_config.map_or(0.0, |c| c.1);
        let hardware_trip = motor.take_hardware_trip();
        let over = hardware_trip || currents.iter().any(|i| i.is_nan() || i.abs() > limit);
        let angle = motor.angle();
        // The sweep turns the rotor: keep the multi-turn count following it.
        let rotor = self.stage.current_loop_mut().track_rotor(angle);
        let mut report = calibration_abort(
            servo_alive,
            x.command.power,
            over,
            over_temperature,
            gate_fault,
        );
        if report.is_none() {
            if let Some(cal) = self.calibration.as_mut() {
                match cal.step(angle.map_err(|_| ())) {
                    Some(v) => {
                        motor.set_duties(v.duties());
                        motor.enable();
                    }
                    None => {
                        motor.disable();
                        match cal.outcome() {
                            Some(Outcome::Reversed) if !self.reversed_once => {
                                // Flip the encoder and run once more.
                                self.reversed_once = true;
                                motor.reverse_encoder();
                                // Counted the other way, the old turn count means nothing.
                                self.stage.current_loop_mut().restart_turns();
                                *cal = Calibration::new(cal.settings());
                            }
                            Some(o) => report = Some(CalibrationReport::Finished(o)),
                            None => {}
                        }
                    }
                }
            }
        }
        if let Some(r) = report {
            motor.disable();
            self.calibration = None;
            x.calibration_report = Some(r);
            self.calibration_ended(motor, x);
        }
        self.fold_calibration_period(rotor, bus_voltage, gate_fault, over_temperature);
    }

    /// A calibration ended (power off): the current loop's configuration applied again.
    fn calibration_ended<M: BoardMotor>(&mut self, motor: &mut M, x: &mut Exchange) {
        x.calibrating = false;
        self.apply_config(motor);
    }

    /// Folds a period in which a calibration, not the current loop, drove the motor: the
    /// tracked `rotor`, the `bus_voltage` (V) and the fault flags, no current-loop output.
    fn fold_calibration_period(
        &mut self,
        rotor: Result<MotorPosition, EncoderError>,
        bus_voltage: f32,
        gate_fault: bool,
        over_temperature: bool,
    ) {
        self.stage.fold(CurrentFeedback {
            rotor,
            bus_voltage,
            gate_fault,
            over_temperature,
            ..CurrentFeedback::EMPTY
        });
    }
}

impl CurrentGlue {
    /// Starts the link calibration with test current `current` (A), or answers why not:
    /// another calibration runs or the power is on (`NotStopped`), no configuration
    /// (`NotConfigured`).
    fn start_link(&mut self, current: f32, x: &mut Exchange) {
        let refused = if x.calibrating || x.command.power != PowerStage::Off {
            Some(CalibrationFailure::NotStopped)
        } else if self.motor_config.is_none() {
            Some(CalibrationFailure::NotConfigured)
        } else {
            None
        };
        match (refused, &self.motor_config) {
            (None, Some((motor, current_max, _))) => {
                let cal = link::Calibration::new(motor, current, *current_max, PWM_HZ as f32);
                self.link = Some(cal.searching_index());
                x.calibrating = true;
                x.link_step = None;
            }
            (refused, _) => {
                let f = refused.unwrap_or(CalibrationFailure::NotConfigured);
                x.link_end = Some(LinkEnd::Finished(Err(f)));
            }
        }
    }

    /// One period of the link calibration on the raw motor (the stored corrections are not
    /// applied: it measures them); folds its feedback. Out of line (in flash on the chip).
    #[inline(never)]
    fn link_step<M: BoardMotor>(&mut self, motor: &mut M, x: &mut Exchange, servo_alive: bool) {
        let Some(cal) = self.link.as_mut() else {
            return;
        };
        let hardware_trip = motor.take_hardware_trip();
        let end = if x.link_abort {
            x.link_abort = false;
            cal.abort(motor);
            Some(LinkEnd::Aborted)
        } else if let Some(r) =
            calibration_abort(servo_alive, x.command.power, hardware_trip, false, false)
        {
            // Over-temperature, gate faults and the software over-current limit are the
            // calibration's own checks.
            cal.abort(motor);
            Some(LinkEnd::Finished(Err(link_failure(r))))
        } else {
            match cal.step(motor) {
                Progress::Running(step) => {
                    x.link_step = Some(step);
                    None
                }
                Progress::Finished(r) => {
                    let reversed = motor.encoder_reversed();
                    Some(LinkEnd::Finished(
                        r.map(|c| in_stored_direction(c, reversed)),
                    ))
                }
            }
        };
        let reading = Corrected::new(motor, self.correction).angle();
        let rotor = self.stage.current_loop_mut().track_rotor(reading);
        if let Some(end) = end {
            self.link = None;
            x.link_step = None;
            x.link_end = Some(end);
            self.calibration_ended(motor, x);
        }
        let (bus_voltage, gate_fault) = (motor.bus_voltage(), motor.fault());
        let over_temperature = motor.over_temperature();
        self.fold_calibration_period(rotor, bus_voltage, gate_fault, over_temperature);
    }
}

/// A link calibration's result with its `encoder_direction` made relative to the raw
/// counting direction: the calibration measured it on the encoder as it counts now, which
/// is reversed when `reading_reversed` (the stored direction −1 applied at boot, or the
/// button routine's flip). What is stored is what the encoder peripheral applies at boot.
pub fn in_stored_direction(
    mut result: CalibrationResult,
    reading_reversed: bool,
) -> CalibrationResult {
    if reading_reversed {
        result.encoder_direction = -result.encoder_direction;
    }
    result
}

/// The controller's name for why the glue stopped a link calibration: the host asked for
/// power → `NotStopped`; the servo stalled → `Fault(InterruptOverrun)` (the watchdog resets
/// the chip next); the hardware trip → `Fault(OverCurrent)`; the rest as their faults.
pub fn link_failure(report: CalibrationReport) -> CalibrationFailure {
    match report {
        CalibrationReport::AbortedByCommand => CalibrationFailure::NotStopped,
        CalibrationReport::AbortedServoStalled => {
            CalibrationFailure::Fault(FaultCode::InterruptOverrun)
        }
        CalibrationReport::AbortedOverTemperature => {
            CalibrationFailure::Fault(FaultCode::OverTemperature)
        }
        CalibrationReport::AbortedGateFault => CalibrationFailure::Fault(FaultCode::GateDriver),
        CalibrationReport::AbortedOverCurrent | CalibrationReport::Finished(_) => {
            CalibrationFailure::Fault(FaultCode::OverCurrent)
        }
    }
}

impl Default for CurrentGlue {
    fn default() -> Self {
        Self::new()
    }
}

/// Why a running calibration must stop this period, in priority order: the servo stalled,
/// the host asked for power (`power` not Off), an over-current (`over`), over-temperature,
/// a power-stage fault; `None` to go on.
pub fn calibration_abort(
    servo_alive: bool,
    power: PowerStage,
    over: bool,
    over_temperature: bool,
    gate_fault: bool,
) -> Option<CalibrationReport> {
    if !servo_alive {
        Some(CalibrationReport::AbortedServoStalled)
    } else if power != PowerStage::Off {
        Some(CalibrationReport::AbortedByCommand)
    } else if over {
        Some(CalibrationReport::AbortedOverCurrent)
    } else if over_temperature {
        Some(CalibrationReport::AbortedOverTemperature)
    } else if gate_fault {
        Some(CalibrationReport::AbortedGateFault)
    } else {
        None
    }
}

/// Whether a button press starts a calibration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CalibrationStart {
    /// No new press while Stopped.
    Idle,
    /// Start with these settings.
    Start(CalibrationSettings),
    /// A press while Stopped, but no Configure was accepted yet (pole pairs and resistance
    /// unknown).
    NeedsConfigure,
}

/// A servo tick's decisions for the current loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServoPlan {
    /// A newly accepted motor configuration (with `current_max`, A, and the stored
    /// settings), once per Configure.
    pub reconfigure: Option<Reconfigure>,
    /// Current-loop periods per servo tick.
    pub divider: u32,
    /// Whether to start a calibration.
    pub calibration: CalibrationStart,
    /// A link calibration to start (`Controller::take_calibration_start`): test current, A.
    pub link_start: Option<f32>,
    /// Whether the controller asks for the link calibration to be aborted.
    pub link_abort: bool,
}

/// The calibration's target current for a configured `current_max`: 20 % of it, at most
/// 2 A, A.
pub fn calibration_current(current_max: f32) -> f32 {
    let c = 0.2 * current_max;
    if c < 2.0 {
        c
    } else {
        2.0
    }
}

/// Current-loop periods per servo tick at `servo_hz` (at least 1).
pub fn servo_divider(servo_hz: u32) -> u32 {
    let d = PWM_HZ / servo_hz.max(1);
    d.max(1)
}

/// The servo side's memory between ticks: the configuration generation handed down and the
/// button's last level.
#[derive(Debug, Default)]
pub struct ServoGlue {
    generation: u32,
    button_was_pressed: bool,
}

impl ServoGlue {
    /// Nothing handed down yet, button released.
    pub fn new() -> Self {
        Self::default()
    }

    /// Plans one tick from the controller's state after its `servo_tick`: its configuration
    /// `generation` and `motor_config` (joint 0's motor, `current_max` in A, and stored
    /// settings), `servo_hz` (Hz) and `mode`; the button level `pressed`, and the last
    /// measured `bus_voltage` (V). The link calibration fields are left empty (the servo
    /// sets them from the controller).
    pub fn plan(
        &mut self,
        generation: u32,
        motor_config: Option<Reconfigure>,
        servo_hz: u32,
        mode: Mode,
        pressed: bool,
        bus_voltage: f32,
    ) -> ServoPlan {
        let reconfigure = if generation != self.generation {
            self.generation = generation;
            motor_config
        } else {
            None
        };
        let press = pressed && !self.button_was_pressed;
        self.button_was_pressed = pressed;
        let calibration = if press && mode == Mode::Stopped {
            match motor_config {
                Some((motor, current_max, _)) => {
                    CalibrationStart::Start(CalibrationSettings::for_motor(
                        motor.pole_pairs,
                        motor.resistance,
                        calibration_current(current_max),
                        bus_voltage,
                        PWM_HZ as f32,
                    ))
                }
                None => CalibrationStart::NeedsConfigure,
            }
        } else {
            CalibrationStart::Idle
        };
        ServoPlan {
            reconfigure,
            divider: servo_divider(servo_hz),
            calibration,
            link_start: None,
            link_abort: false,
        }
    }
}

/// What the servo should log about TIM1's break (the hardware over-current trip).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum BreakNews {
    /// Break flags were seen again after a quiet tick: an episode starts.
    Started,
    /// The flags stayed clear for a tick after an episode of `periods` current-loop periods
    /// with a flag set.
    Cleared {
        /// Current-loop periods of the episode with a break flag set.
        periods: u32,
    },
}

/// Turns the current loop's running break count into one log line per episode (a lasting
/// break sets the flag every period: 20 000 a second), and reports changes of the hardware
/// trip level.
#[derive(Debug)]
pub struct BreakWatch {
    seen: u32,
    periods: u32,
    trip_a: f32,
}

impl BreakWatch {
    /// Nothing seen; the first trip level counts as a change.
    pub fn new() -> Self {
        Self {
            seen: 0,
            periods: 0,
            trip_a: f32::NAN,
        }
    }

    /// One servo tick's `count` of break periods since boot and hardware trip level `trip_a`
    /// (A): the episode news, and the trip level when it changed.
    pub fn update(&mut self, count: u32, trip_a: f32) -> (Option<BreakNews>, Option<f32>) {
        let new_periods = count.wrapping_sub(self.seen);
        self.seen = count;
        let news = if new_periods != 0 && self.periods == 0 {
            Some(BreakNews::Started)
        } else if new_periods == 0 && self.periods != 0 {
            Some(BreakNews::Cleared {
                periods: self.periods,
            })
        } else {
            None
        };
        self.periods = if new_periods == 0 {
            0
        } else {
            self.periods.saturating_add(new_periods)
        };
        // NaN at first, so the first level is a change.
        let level = if trip_a != self.trip_a {
            self.trip_a = trip_a;
            Some(trip_a)
        } else {
            None
        };
        (news, level)
    }
}

impl Default for BreakWatch {
    fn default() -> Self {
        Self::new()
    }
}

/// The LED pattern: energised → on; Fault / Timeout → 4 Hz; calibrating → 10 Hz; waiting
/// for the encoder index → 1 Hz; Stopped and ready → a 50 ms blip each second. `ticks`
/// counts servo ticks at `servo_hz` (Hz).
pub fn led_pattern(
    mode: Mode,
    calibrating: bool,
    indexed: bool,
    ticks: u32,
    servo_hz: u32,
) -> bool {
    let hz = servo_hz.max(1);
    let phase = |period_ms: u32| (ticks % (hz * period_ms / 1000).max(2)) * 1000 / hz;
    if calibrating {
        phase(100) < 50
    } else {
        match mode {
            Mode::Fault | Mode::Timeout => phase(250) < 125,
            Mode::Stopped if !indexed => phase(1000) < 500,
            Mode::Stopped => phase(1000) < 50,
            _ => true,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::f32::consts::TAU;
    use firmware::hardware::{
        BusVoltage, CurrentSense, Encoder, EncoderError, GateDriver, PhasePwm,
    };
    use sim_board::{DelayedPwm, IndexedEncoder, SimMotor, SimMotorParams};

    /// A motor stage whose readings the test sets and whose outputs it reads.
    struct Mock {
        currents: [f32; 3],
        bus: f32,
        angle: Result<f32, EncoderError>,
        enabled: bool,
        duties: [f32; 3],
        hardware_trip: bool,
        trips_taken: u32,
        reversed: bool,
        trip_current_max: Option<f32>,
    }

    impl Mock {
        fn new() -> Self {
            Self {
                currents: [0.0; 3],
                bus: 24.0,
                angle: Ok(1.0),
                enabled: false,
                duties: [0.5; 3],
                hardware_trip: false,
                trips_taken: 0,
                reversed: false,
                trip_current_max: None,
            }
        }
    }

    impl PhasePwm for Mock {
        const DUTY_MAX: f32 = crate::board::DUTY_MAX;
        fn set_duties(&mut self, duties: [f32; 3]) {
            self.duties = duties;
        }
        fn enable(&mut self) {
            self.enabled = true;
        }
        fn disable(&mut self) {
            self.enabled = false;
        }
        fn brake(&mut self) {
            self.enabled = false;
        }
        fn is_enabled(&self) -> bool {
            self.enabled
        }
        fn take_hardware_trip(&mut self) -> bool {
            self.trips_taken += 1;
            self.hardware_trip
        }
    }
    impl CurrentSense for Mock {
        fn phase_currents(&mut self) -> [f32; 3] {
            self.currents
        }
    }
    impl BusVoltage for Mock {
        fn bus_voltage(&mut self) -> f32 {
            self.bus
        }
    }
    impl Encoder for Mock {
        fn angle(&mut self) -> Result<f32, EncoderError> {
            self.angle
        }
    }
    impl GateDriver for Mock {
        fn fault(&mut self) -> bool {
            false
        }
    }
    impl BoardMotor for Mock {
        fn reverse_encoder(&mut self) {
            self.reversed = !self.reversed;
        }
        fn encoder_indexed(&self) -> bool {
            self.angle.is_ok()
        }
        fn encoder_reversed(&self) -> bool {
            self.reversed
        }
        fn ntc_raw(&self) -> u16 {
            1300
        }
        fn set_trip_current_max(&mut self, current_max: f32) {
            self.trip_current_max = Some(current_max);
        }
        fn breaks(&self) -> (u32, BreakEvent, f32) {
            (self.trips_taken, BreakEvent::default(), 12.5)
        }
    }

    fn motor() -> MotorConfig {
        MotorConfig {
            pole_pairs: 7,
            resistance: 0.5,
            inductance: 3e-4,
            torque_constant: 0.08,
            gear_ratio: 1.0,
            direction: 1,
            encoder_offset: 0.3,
            joint_offset: 0.0,
            current_bandwidth: 6000.0,
        }
    }

    const DRIVE: CurrentCommand = CurrentCommand {
        iq_ref: 1.0,
        power: PowerStage::Drive,
    };

    /// Runs periods until a servo tick is due, as the servo would see it: the heartbeat
    /// marked, the feedback taken.
    fn servo_period(glue: &mut CurrentGlue, m: &mut Mock, x: &mut Exchange) -> CurrentFeedback {
        for _ in 0..x.divider {
            if glue.period(m, x).servo_due {
                break;
            }
        }
        x.take_feedback().0
    }

    fn configured(current_max: f32) -> (CurrentGlue, Mock, Exchange) {
        let (mut glue, mut m, mut x) = (CurrentGlue::new(), Mock::new(), Exchange::new());
        x.reconfigure = Some((motor(), current_max, None));
        servo_period(&mut glue, &mut m, &mut x);
        (glue, m, x)
    }

    #[test]
    fn turn_count_survives_configure() {
        let (mut glue, mut m, mut x) = configured(10.0);
        // Turn the rotor forward (from 1.0 rad, less than half a turn a step) through zero
        // twice: two whole turns.
        for angle in [2.5, 5.0, 6.0, 0.5, 3.0, 6.0, 0.5] {
            m.angle = Ok(angle);
            servo_period(&mut glue, &mut m, &mut x);
        }
        let before = x.ready.rotor;
        println!("before Configure: {before:?}");
        assert_eq!(before.map(|r| r.turns), Ok(2));
        // A new Configure arrives; the rotor moves on a little.
        x.reconfigure = Some((motor(), 8.0, None));
        servo_period(&mut glue, &mut m, &mut x);
        m.angle = Ok(1.0);
        servo_period(&mut glue, &mut m, &mut x);
        let after = x.ready.rotor.map(|r| r.turns as f32 * TAU + r.angle);
        println!("after Configure: {:?}", x.ready.rotor);
        assert_eq!(x.ready.rotor.map(|r| r.turns), Ok(2));
        assert!((after.unwrap_or(0.0) - (2.0 * TAU + 1.0)).abs() < 1e-5);
        assert_eq!(
            m.trip_current_max,
            Some(8.0),
            "the hardware trip followed Configure"
        );
    }

    #[test]
    fn hardware_trip_cuts_drive_and_reports_over_current() {
        let (mut glue, mut m, mut x) = configured(10.0);
        x.command = DRIVE;
        let fb = servo_period(&mut glue, &mut m, &mut x);
        assert!(m.enabled && !fb.over_current);
        m.hardware_trip = true;
        let fb = servo_period(&mut glue, &mut m, &mut x);
        assert!(fb.over_current && !m.enabled);
        assert_eq!(
            x.break_count, m.trips_taken,
            "break status handed to the servo"
        );
        assert_eq!(x.hardware_trip_a, 12.5);
        m.hardware_trip = false;
        let fb = servo_period(&mut glue, &mut m, &mut x);
        assert!(
            fb.over_current && !m.enabled,
            "latched until the power is off"
        );
    }

    #[test]
    fn stalled_servo_forces_power_off_and_stops_the_watchdog_feed() {
        let (mut glue, mut m, mut x) = configured(10.0);
        x.command = DRIVE;
        x.divider = 20;
        let mut fed = 0;
        let mut periods = 0;
        // No servo tick runs from here on.
        while periods < 200 {
            periods += 1;
            if !glue.period(&mut m, &mut x).feed_watchdog {
                break;
            }
            fed += 1;
            assert!(m.enabled, "drives while the servo is alive");
        }
        println!("fed for {fed} periods without a servo tick");
        assert_eq!(fed, crate::heartbeat::SERVO_PERIODS_ALLOWED * 20);
        assert!(!m.enabled, "stale command: power off");
        x.take_feedback();
        assert!(glue.period(&mut m, &mut x).feed_watchdog);
    }

    #[test]
    fn servo_is_due_every_divider_periods() {
        let (mut glue, mut m, mut x) = configured(10.0);
        x.divider = 20;
        x.ticks_in_period = 0;
        let due: Vec<bool> = (0..60)
            .map(|_| glue.period(&mut m, &mut x).servo_due)
            .collect();
        let at: Vec<usize> = due
            .iter()
            .enumerate()
            .filter(|(_, d)| **d)
            .map(|(k, _)| k)
            .collect();
        assert_eq!(at, [19, 39, 59]);
    }

    fn settings() -> CalibrationSettings {
        CalibrationSettings::for_motor(7, 0.5, 1.0, 24.0, PWM_HZ as f32)
    }

    #[test]
    fn calibration_starts_only_stopped_and_configured() {
        let (mut glue, mut m, mut x) = (CurrentGlue::new(), Mock::new(), Exchange::new());
        x.calibration_request = Some(settings());
        glue.period(&mut m, &mut x);
        assert!(!x.calibrating, "no Configure yet");
        let (mut glue, mut m, mut x) = configured(10.0);
        x.command = DRIVE;
        x.calibration_request = Some(settings());
        glue.period(&mut m, &mut x);
        assert!(!x.calibrating, "power asked for");
        x.command = CurrentCommand::default();
        x.calibration_request = Some(settings());
        glue.period(&mut m, &mut x);
        assert!(x.calibrating && m.enabled, "drives its voltage vector");
    }

    #[test]
    fn calibration_is_aborted_by_a_command_and_by_the_hardware_trip() {
        for (setup, want) in [
            (
                (|_m: &mut Mock, x: &mut Exchange| x.command = DRIVE)
                    as fn(&mut Mock, &mut Exchange),
                CalibrationReport::AbortedByCommand,
            ),
            (
                |m, _x| m.hardware_trip = true,
                CalibrationReport::AbortedOverCurrent,
            ),
            (
                |m, _x| m.currents = [0.0, 11.0, -11.0],
                CalibrationReport::AbortedOverCurrent,
            ),
        ] {
            let (mut glue, mut m, mut x) = configured(10.0);
            x.calibration_request = Some(settings());
            for _ in 0..100 {
                glue.period(&mut m, &mut x);
                x.take_feedback();
            }
            assert!(x.calibrating);
            m.trip_current_max = None;
            setup(&mut m, &mut x);
            glue.period(&mut m, &mut x);
            assert!(!x.calibrating && !m.enabled);
            assert_eq!(x.calibration_report, Some(want));
            assert_eq!(
                m.trip_current_max,
                Some(10.0),
                "configuration applied again"
            );
        }
    }

    /// The link calibration's test current, A.
    const LINK_CURRENT: f32 = 3.0;

    #[test]
    fn a_link_calibration_is_refused_unconfigured_or_powered_and_answers_each_abort() {
        let (mut glue, mut m, mut x) = (CurrentGlue::new(), Mock::new(), Exchange::new());
        x.link_request = Some(LINK_CURRENT);
        glue.period(&mut m, &mut x);
        let refused = |f| Some(LinkEnd::Finished(Err(f)));
        assert_eq!(
            x.link_end.take(),
            refused(CalibrationFailure::NotConfigured)
        );
        let (mut glue, mut m, mut x) = configured(10.0);
        x.command = DRIVE;
        x.link_request = Some(LINK_CURRENT);
        glue.period(&mut m, &mut x);
        assert_eq!(x.link_end.take(), refused(CalibrationFailure::NotStopped));
        assert!(!x.calibrating);
        // Each way a running one ends: power off, the current loop's configuration back.
        type Setup = fn(&mut Mock, &mut Exchange);
        let cases: [(Setup, LinkEnd); 4] = [
            (|_, x| x.link_abort = true, LinkEnd::Aborted),
            (
                |_, x| x.command = DRIVE,
                LinkEnd::Finished(Err(CalibrationFailure::NotStopped)),
            ),
            (
                |m, _| m.hardware_trip = true,
                LinkEnd::Finished(Err(CalibrationFailure::Fault(FaultCode::OverCurrent))),
            ),
            (
                |m, _| m.currents = [0.0, 11.0, -11.0],
                LinkEnd::Finished(Err(CalibrationFailure::Fault(FaultCode::OverCurrent))),
            ),
        ];
        for (setup, want) in cases {
            let (mut glue, mut m, mut x) = configured(10.0);
            // No index yet: the search drives the vector.
            m.angle = Err(EncoderError::NoResponse);
            x.link_request = Some(LINK_CURRENT);
            for _ in 0..100 {
                glue.period(&mut m, &mut x);
                x.take_feedback();
            }
            assert!(x.calibrating && m.enabled, "{want:?}: searching");
            assert_eq!(x.link_step, Some(CalibrationStep::IndexSearch));
            m.trip_current_max = None;
            setup(&mut m, &mut x);
            glue.period(&mut m, &mut x);
            assert_eq!(x.link_end.take(), Some(want));
            assert!(!x.calibrating && !m.enabled && !x.link_abort, "{want:?}");
            assert_eq!(x.link_step, None);
            assert_eq!(m.trip_current_max, Some(10.0), "{want:?}: configured again");
        }
        // An abort that finds nothing running (it had just ended) is still answered.
        let (mut glue, mut m, mut x) = configured(10.0);
        x.link_abort = true;
        glue.period(&mut m, &mut x);
        assert_eq!(x.link_end, Some(LinkEnd::Aborted));
        assert!(!x.link_abort);
    }

    #[test]
    fn the_stored_direction_is_relative_to_the_raw_counting_and_corrected_at_configure() {
        let r = CalibrationResult {
            current_offsets: [0.01, -0.02, 0.005],
            encoder_offset: 1.2,
            encoder_direction: 1,
            resistance: 0.45,
            inductance: 2.5e-4,
        };
        assert_eq!(in_stored_direction(r, false).encoder_direction, 1);
        assert_eq!(in_stored_direction(r, true).encoder_direction, -1);
        let reversed = CalibrationResult {
            encoder_direction: -1,
            ..r
        };
        assert_eq!(in_stored_direction(reversed, true).encoder_direction, 1);
        // Configure with stored settings: offsets subtracted; the direction corrected in
        // software only where the encoder peripheral does not already count that way.
        for (stored, peripheral_reversed, want_reversed) in [
            (1, false, false),
            (-1, false, true),
            (-1, true, false),
            (1, true, true),
        ] {
            let (mut glue, mut m, mut x) = (CurrentGlue::new(), Mock::new(), Exchange::new());
            m.reversed = peripheral_reversed;
            let joint = JointSettings {
                encoder_counts: 4000,
                encoder_direction: stored,
                calibration: Some(r),
            };
            x.reconfigure = Some((motor(), 10.0, Some(joint)));
            servo_period(&mut glue, &mut m, &mut x);
            let c = glue.correction();
            assert_eq!(c.reversed, want_reversed, "{stored} {peripheral_reversed}");
            assert_eq!(c.offsets, r.current_offsets);
        }
        // Without stored settings nothing is corrected.
        let (glue, _, _) = configured(10.0);
        assert_eq!(glue.correction(), Correction::default());
    }

    /// sim-board's motor behind an ABZ encoder as the board's stage: the encoder peripheral
    /// counts forward, there is no hardware trip.
    impl BoardMotor for IndexedEncoder<DelayedPwm> {
        fn reverse_encoder(&mut self) {
            panic!("only the button calibration flips the encoder peripheral");
        }
        fn encoder_indexed(&self) -> bool {
            self.indexed()
        }
        fn encoder_reversed(&self) -> bool {
            false
        }
        fn ntc_raw(&self) -> u16 {
            1300
        }
        fn set_trip_current_max(&mut self, _current_max: f32) {}
        fn breaks(&self) -> (u32, BreakEvent, f32) {
            (0, BreakEvent::default(), f32::INFINITY)
        }
    }

    /// Circular distance of two angles, rad.
    fn circular_error(a: f32, b: f32) -> f32 {
        let d = (a - b).rem_euclid(TAU);
        d.min(TAU - d)
    }

    #[test]
    fn a_link_calibration_searches_the_index_measures_the_motor_and_is_applied_at_configure() {
        let truth = SimMotorParams {
            encoder_offset: 1.0,
            ..SimMotorParams::default()
        };
        let index = 0.8;
        // Electrical = 7·θ + 1 with θ measured from the index 0.8 rad on.
        let want = 1.0 + 7.0 * index;
        // Configured with datasheet values: R 0.6 Ω (true 0.5) and an encoder offset half an
        // electrical turn off, which would drive a positive q current backwards.
        let nominal = MotorConfig {
            resistance: 0.6,
            encoder_offset: want + core::f32::consts::PI,
            ..truth.motor_config(6000.0)
        };
        let sim = SimMotor::new(truth, 7).expect("valid sim parameters");
        let mut hw = IndexedEncoder::new(DelayedPwm::new(sim), index);
        let (mut glue, mut x) = (CurrentGlue::new(), Exchange::new());
        x.reconfigure = Some((nominal, 15.0, None));
        x.link_request = Some(LINK_CURRENT);
        let dt = 1.0 / PWM_HZ as f32;
        let mut steps = Vec::new();
        let mut end = None;
        for _ in 0..8 * PWM_HZ {
            glue.period(&mut hw, &mut x);
            hw.inner_mut().step(dt);
            x.take_feedback();
            if let Some(step) = x.link_step {
                if steps.last() != Some(&step) {
                    steps.push(step);
                }
            }
            if let Some(e) = x.link_end.take() {
                end = Some(e);
                break;
            }
        }
        println!("steps {steps:?}, end {end:?}");
        assert_eq!(
            steps,
            [
                CalibrationStep::IndexSearch,
                CalibrationStep::CurrentOffsets,
                CalibrationStep::Resistance,
                CalibrationStep::Encoder,
                CalibrationStep::Inductance
            ]
        );
        let Some(LinkEnd::Finished(Ok(r))) = end else {
            panic!("no result: {end:?}");
        };
        assert!(!x.calibrating && !hw.is_enabled());
        assert!(circular_error(r.encoder_offset, want) < 0.05, "{r:?}");
        assert_eq!(r.encoder_direction, 1);
        assert!((r.resistance - 0.5).abs() < 0.05, "{r:?}");
        assert!((r.inductance - 0.3e-3).abs() < 0.06e-3, "{r:?}");
        assert!(r.current_offsets.iter().all(|o| o.abs() < 0.02), "{r:?}");
        // The next Configure carries it: with the calibrated offset (not the configured one) a
        // positive q current turns the rotor forward.
        let joint = JointSettings {
            encoder_counts: 4000,
            encoder_direction: r.encoder_direction,
            calibration: Some(r),
        };
        x.reconfigure = Some((nominal, 15.0, Some(joint)));
        glue.period(&mut hw, &mut x);
        x.command = CurrentCommand {
            iq_ref: 2.0,
            power: PowerStage::Drive,
        };
        let start = hw.inner().sim().joint_angle();
        for _ in 0..PWM_HZ / 2 {
            glue.period(&mut hw, &mut x);
            hw.inner_mut().step(dt);
            x.take_feedback();
        }
        let moved = hw.inner().sim().joint_angle() - start;
        println!("joint moved {moved} rad in 0.5 s at iq 2 A");
        assert!(moved > 0.01, "{moved}");
    }

    #[test]
    fn abort_reasons_in_priority_order() {
        use CalibrationReport::*;
        let off = PowerStage::Off;
        assert_eq!(calibration_abort(true, off, false, false, false), None);
        assert_eq!(
            calibration_abort(true, PowerStage::Drive, false, false, false),
            Some(AbortedByCommand)
        );
        assert_eq!(
            calibration_abort(false, PowerStage::Drive, true, true, true),
            Some(AbortedServoStalled)
        );
        assert_eq!(
            calibration_abort(true, PowerStage::Brake, true, true, true),
            Some(AbortedByCommand)
        );
        assert_eq!(
            calibration_abort(true, off, true, true, true),
            Some(AbortedOverCurrent)
        );
        assert_eq!(
            calibration_abort(true, off, false, true, true),
            Some(AbortedOverTemperature)
        );
        assert_eq!(
            calibration_abort(true, off, false, false, true),
            Some(AbortedGateFault)
        );
    }

    #[test]
    fn servo_plan_hands_each_configuration_down_once() {
        let mut s = ServoGlue::new();
        let cfg = Some((motor(), 10.0, None));
        let p = s.plan(0, None, 1000, Mode::Stopped, false, 24.0);
        assert_eq!(p.reconfigure, None);
        assert_eq!(p.divider, 20);
        let p = s.plan(1, cfg, 1000, Mode::Stopped, false, 24.0);
        assert_eq!(p.reconfigure, cfg);
        let p = s.plan(1, cfg, 500, Mode::Stopped, false, 24.0);
        assert_eq!(p.reconfigure, None, "same generation");
        assert_eq!(p.divider, 40);
        assert_eq!(
            s.plan(2, cfg, 500, Mode::Torque, false, 24.0).reconfigure,
            cfg
        );
        assert_eq!(servo_divider(0), PWM_HZ);
        assert_eq!(servo_divider(50_000), 1);
    }

    #[test]
    fn button_press_starts_a_calibration_once_while_stopped() {
        let mut s = ServoGlue::new();
        let p = s.plan(0, None, 1000, Mode::Stopped, true, 24.0);
        assert_eq!(p.calibration, CalibrationStart::NeedsConfigure);
        let cfg = Some((motor(), 10.0, None));
        s.plan(1, cfg, 1000, Mode::Stopped, false, 24.0);
        let p = s.plan(1, cfg, 1000, Mode::Stopped, true, 24.0);
        let want = CalibrationSettings::for_motor(7, 0.5, 2.0, 24.0, PWM_HZ as f32);
        assert_eq!(p.calibration, CalibrationStart::Start(want));
        let held = s.plan(1, cfg, 1000, Mode::Stopped, true, 24.0);
        assert_eq!(
            held.calibration,
            CalibrationStart::Idle,
            "held, not pressed again"
        );
        s.plan(1, cfg, 1000, Mode::Torque, false, 24.0);
        let p = s.plan(1, cfg, 1000, Mode::Torque, true, 24.0);
        assert_eq!(p.calibration, CalibrationStart::Idle, "not while energised");
        assert!((calibration_current(5.0) - 1.0).abs() < 1e-6);
        assert_eq!(calibration_current(30.0), 2.0);
    }

    #[test]
    fn hand_over_passes_the_plan_down_and_the_status_back() {
        let mut x = Exchange::new();
        x.ticks_in_period = 7;
        x.calibration_report = Some(CalibrationReport::AbortedGateFault);
        let plan = ServoPlan {
            reconfigure: Some((motor(), 10.0, None)),
            divider: 40,
            calibration: CalibrationStart::Start(settings()),
            link_start: Some(1.5),
            link_abort: true,
        };
        x.link_step = Some(CalibrationStep::Encoder);
        x.link_end = Some(LinkEnd::Aborted);
        let back = x.hand_over(DRIVE, &plan);
        assert_eq!((x.link_request, x.link_abort), (Some(1.5), true));
        assert_eq!(back.link_step, Some(CalibrationStep::Encoder));
        assert_eq!(back.link_end, Some(LinkEnd::Aborted));
        assert_eq!(x.command, DRIVE);
        assert_eq!(x.reconfigure, Some((motor(), 10.0, None)));
        assert_eq!(
            x.ticks_in_period, 0,
            "a new configuration restarts the servo period"
        );
        assert_eq!(x.divider, 40);
        assert_eq!(x.calibration_request, Some(settings()));
        assert_eq!(back.report, Some(CalibrationReport::AbortedGateFault));
        assert_eq!(x.hand_over(DRIVE, &plan).report, None, "taken once");
        // A calibration already running is not requested again.
        x.calibration_request = None;
        x.calibrating = true;
        x.hand_over(DRIVE, &plan);
        assert_eq!(x.calibration_request, None);
    }

    #[test]
    fn break_episodes_are_logged_once_each() {
        let mut w = BreakWatch::new();
        assert_eq!(w.update(0, 40.0), (None, Some(40.0)));
        assert_eq!(w.update(0, 40.0), (None, None));
        // A break lasting three ticks of 20 periods.
        assert_eq!(w.update(20, 40.0).0, Some(BreakNews::Started));
        assert_eq!(w.update(40, 40.0).0, None);
        assert_eq!(w.update(60, 40.0).0, None);
        assert_eq!(
            w.update(60, 40.0).0,
            Some(BreakNews::Cleared { periods: 60 })
        );
        assert_eq!(w.update(60, 40.0).0, None);
        // A new episode, and the count wrapping round.
        let mut w = BreakWatch::new();
        w.update(u32::MAX - 1, 40.0);
        assert_eq!(
            w.update(u32::MAX - 1, 15.8),
            (
                Some(BreakNews::Cleared {
                    periods: u32::MAX - 1
                }),
                Some(15.8)
            )
        );
        assert_eq!(w.update(3, 15.8).0, Some(BreakNews::Started));
    }

    #[test]
    fn led_patterns() {
        let on = |mode, cal, idx| {
            (0..1000)
                .filter(|&t| led_pattern(mode, cal, idx, t, 1000))
                .count()
        };
        assert_eq!(on(Mode::Torque, false, true), 1000);
        assert_eq!(on(Mode::Stopped, false, true), 50);
        assert_eq!(on(Mode::Stopped, false, false), 500);
        assert_eq!(on(Mode::Fault, false, true), 500);
        assert_eq!(on(Mode::Stopped, true, true), 500);
        // 4 Hz: four blinks a second.
        let edges = (1..1000)
            .filter(|&t| {
                led_pattern(Mode::Fault, false, true, t, 1000)
                    && !led_pattern(Mode::Fault, false, true, t - 1, 1000)
            })
            .count();
        assert_eq!(
            edges, 3,
            "rising edges after the first (at 250, 500, 750 ms)"
        );
    }
}
