//! The two loops' bodies and what they hand each other.
//!
//! - [`CurrentLoopTask::period`] runs in the ADC interrupt (highest priority) every PWM
//!   period: `firmware::JointStage::step` on the motor stage (the current loop, folding the
//!   feedback over the servo period: the same glue `firmware::Board` runs in the host tests),
//!   or one step of the encoder calibration, then says when a servo tick is due. It is placed
//!   in CCM SRAM (zero-wait-state code fetch). A Configure reconfigures the stage without
//!   losing the turn count; during a calibration the stage keeps tracking the rotor.
//! - [`ServoTask::tick`] runs at the servo rate at a lower priority: the link in,
//!   `firmware::Controller::servo_tick`, the link out, loop timing, LED and button.
//! - [`Exchange`] is the only state they share, behind RTIC's priority-ceiling lock.
//! - The current loop feeds the independent watchdog every period while the servo's
//!   heartbeat is alive; when the servo has stalled it holds the power stage off (its command
//!   is stale) and stops feeding, so the chip resets ([`crate::watchdog`]).

use crate::board::{PWM_HZ, SERVO_HZ_DEFAULT};
use crate::calibration::{Calibration, CalibrationSettings, Outcome};
use crate::cycle_counter::DwtCycles;
use crate::gpio::{Button, Led};
use crate::heartbeat::ServoHeartbeat;
use crate::link::Link;
use crate::motor::Esc1Motor;
use crate::over_current::BreakEvent;
use crate::scaling;
use crate::watchdog::Iwdg;
use firmware::hardware::{BusVoltage, CurrentSense, Encoder, GateDriver, PhasePwm};
use firmware::{Controller, CurrentCommand, CurrentFeedback, JointStage, PowerStage};
use protocol::{Mode, MotorConfig};

/// How a calibration run ended, as the servo task reports it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CalibrationReport {
    /// The state machine finished (successfully or with a diagnosis).
    Finished(Outcome),
    /// A phase current exceeded the configured `current_max`: power stage off.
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
    pub reconfigure: Option<(MotorConfig, f32)>,
    /// A calibration the servo asks the current loop to start.
    pub calibration_request: Option<CalibrationSettings>,
    /// How the last calibration ended (taken by the servo).
    pub calibration_report: Option<CalibrationReport>,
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
}

impl Default for Exchange {
    fn default() -> Self {
        Self::new()
    }
}

/// State owned by the current-loop interrupt.
pub struct CurrentLoopTask {
    /// The motor stage.
    pub motor: Esc1Motor,
    iwdg: Iwdg,
    stage: JointStage,
    motor_config: Option<(MotorConfig, f32)>,
    calibration: Option<Calibration>,
    reversed_once: bool,
}

impl CurrentLoopTask {
    /// An unconfigured current loop (power stays off) on `motor`, feeding `iwdg`.
    pub fn new(motor: Esc1Motor, iwdg: Iwdg) -> Self {
        Self {
            motor,
            iwdg,
            stage: JointStage::new(),
            motor_config: None,
            calibration: None,
            reversed_once: false,
        }
    }

    /// Applies the motor configuration (again): PI states cleared, turn count kept; the
    /// comparator thresholds follow `current_max`.
    fn apply_config(&mut self) {
        if let Some((motor, current_max)) = &self.motor_config {
            self.stage.configure(motor, *current_max, PWM_HZ as f32);
            self.motor.trip.set_current_max(*current_max);
        }
    }

    /// One calibration period (the current loop does not drive); folds its feedback. Kept
    /// out of line, in flash: it is not time-critical and would fill CCM SRAM.
    #[inline(never)]
    fn calibration_step(&mut self, x: &mut Exchange, servo_alive: bool) {
        let currents = self.motor.phase_currents();
        let bus_voltage = self.motor.bus_voltage();
        let gate_fault = self.motor.fault();
        let over_temperature = self.motor.over_temperature();
        let limit = self.motor_config.map_or(0.0, |c| c.1);
        let hardware_trip = self.motor.take_hardware_trip();
        let over = hardware_trip || currents.iter().any(|i| i.is_nan() || i.abs() > limit);
        let angle = self.motor.angle();
        // The sweep turns the rotor: keep the multi-turn count following it.
        let rotor = self.stage.current_loop_mut().track_rotor(angle);
        let abort = if !servo_alive {
            Some(CalibrationReport::AbortedServoStalled)
        } else if x.command.power != PowerStage::Off {
            Some(CalibrationReport::AbortedByCommand)
        } else if over {
            Some(CalibrationReport::AbortedOverCurrent)
        } else if over_temperature {
            Some(CalibrationReport::AbortedOverTemperature)
        } else if gate_fault {
            Some(CalibrationReport::AbortedGateFault)
        } else {
            None
        };
        let mut report = abort;
        if report.is_none() {
            let reading = angle.map_err(|_| ());
            if let Some(cal) = self.calibration.as_mut() {
                match cal.step(reading) {
                    Some(v) => {
                        self.motor.set_duties(v.duties());
                        self.motor.enable();
                    }
                    None => {
                        self.motor.disable();
                        match cal.outcome() {
                            Some(Outcome::Reversed) if !self.reversed_once => {
                                // Flip the encoder and run once more.
                                self.reversed_once = true;
                                self.motor.encoder.reverse();
                                // Counted the other way, the old turn count means nothing.
                                self.stage.current_loop_mut().restart_turns();
                                let settings = cal.settings();
                                *cal = Calibration::new(settings);
                            }
                            Some(o) => report = Some(CalibrationReport::Finished(o)),
                            None => {}
                        }
                    }
                }
            }
        }
        if let Some(r) = report {
            self.motor.disable();
            self.calibration = None;
            x.calibration_report = Some(r);
            x.calibrating = false;
            self.apply_config();
        }
        self.stage.fold(CurrentFeedback {
            rotor,
            bus_voltage,
            gate_fault,
            over_temperature,
            ..CurrentFeedback::EMPTY
        });
    }

    /// One PWM period (call from the ADC end-of-sequence interrupt). Returns whether a servo
    /// tick is due.
    #[link_section = ".ccmram.text.current_period"]
    #[inline(never)]
    pub fn period(&mut self, x: &mut Exchange) -> bool {
        let start = DwtCycles::now();
        self.motor.sense.acknowledge();
        if let Some(config) = x.reconfigure.take() {
            self.motor_config = Some(config);
            self.apply_config();
            self.stage.end_period();
        }
        if let Some(settings) = x.calibration_request.take() {
            if x.command.power == PowerStage::Off && self.motor_config.is_some() {
                self.calibration = Some(Calibration::new(settings));
                self.reversed_once = false;
                x.calibrating = true;
            }
        }
        let servo_alive = x.heartbeat.period(x.divider);
        let command = if servo_alive {
            x.command
        } else {
            CurrentCommand::default()
        };
        if self.calibration.is_some() {
            self.calibration_step(x, servo_alive);
        } else {
            self.stage.step(&mut self.motor, &command);
        }
        if servo_alive {
            self.iwdg.feed();
        }
        x.ticks_in_period += 1;
        let due = x.ticks_in_period >= x.divider;
        if due {
            x.ticks_in_period = 0;
            x.ready = self.stage.end_period();
        }
        x.break_count = self.motor.break_count;
        x.last_break = self.motor.last_break;
        x.hardware_trip_a = self.motor.trip.trip_current();
        x.encoder_indexed = self.motor.encoder.is_indexed();
        x.encoder_reversed = self.motor.encoder.is_reversed();
        x.ntc_raw = self.motor.sense.ntc_raw();
        // The next sequence already finished: this period ran into the next one.
        if self.motor.sense.sequence_done() {
            x.overruns = x.overruns.saturating_add(1);
        }
        x.current_cycles = DwtCycles::now().wrapping_sub(start);
        due
    }
}

/// State owned by the servo task.
pub struct ServoTask {
    /// The joint controller (servo, modes, faults, link protocol).
    pub controller: Controller,
    link: Link,
    led: Led,
    button: Button,
    generation: u32,
    button_was_pressed: bool,
    ticks: u32,
    last_mode: Mode,
    last_over_temperature: bool,
    hot_raw: u16,
    breaks_logged: u32,
    break_periods: u32,
    trip_logged: f32,
}

fn mode_name(m: Mode) -> &'static str {
    match m {
        Mode::Stopped => "Stopped",
        Mode::PositionHold => "PositionHold",
        Mode::Torque => "Torque",
        Mode::BilateralFollower => "BilateralFollower",
        Mode::BilateralLeader => "BilateralLeader",
        Mode::Timeout => "Timeout",
        Mode::Fault => "Fault",
    }
}

impl ServoTask {
    /// The servo side of the board.
    pub fn new(controller: Controller, link: Link, led: Led, button: Button) -> Self {
        Self {
            controller,
            link,
            led,
            button,
            generation: 0,
            button_was_pressed: false,
            ticks: 0,
            last_mode: Mode::Stopped,
            last_over_temperature: false,
            hot_raw: scaling::ntc_raw_at(crate::board::OVER_TEMPERATURE_C),
            breaks_logged: 0,
            break_periods: 0,
            trip_logged: f32::NAN,
        }
    }

    /// One servo tick; `exchange` is the shared [`Exchange`] behind its RTIC lock.
    pub fn tick(&mut self, exchange: &mut impl rtic::Mutex<T = Exchange>) {
        let start = DwtCycles::now();
        let Self {
            controller, link, ..
        } = self;
        link.receive(|bytes| controller.receive(bytes));
        let (feedback, current_cycles, overruns) = exchange.lock(|x| {
            x.heartbeat.servo_ran();
            let o = x.overruns;
            x.overruns = 0;
            (x.ready, x.current_cycles, o)
        });
        for _ in 0..overruns {
            controller.record_overrun();
        }
        let mut out = [CurrentCommand::default()];
        controller.servo_tick(&[feedback], &mut out);

        let generation = controller.config_generation();
        let reconfigure = if generation != self.generation {
            self.generation = generation;
            controller.motor_config(0)
        } else {
            None
        };
        let divider = (PWM_HZ / controller.servo_hz().max(1)).max(1);
        let pressed = self.button.pressed();
        let press = pressed && !self.button_was_pressed;
        self.button_was_pressed = pressed;
        let mode = controller.mode();
        let calibration = if press && mode == Mode::Stopped {
            match controller.motor_config(0) {
                Some((motor, current_max)) => {
                    let current = (0.2 * current_max).min(2.0);
                    Some(CalibrationSettings::for_motor(
                        motor.pole_pairs,
                        motor.resistance,
                        current,
                        feedback.bus_voltage,
                        PWM_HZ as f32,
                    ))
                }
                None => {
                    defmt::warn!(
                        "calibration needs an accepted Configure (pole pairs, resistance)"
                    );
                    None
                }
            }
        } else {
            None
        };
        let (report, calibrating, indexed, reversed, ntc_raw, breaks) = exchange.lock(|x| {
            x.command = out[0];
            if let Some(c) = reconfigure {
                x.reconfigure = Some(c);
                x.ticks_in_period = 0;
            }
            x.divider = divider;
            if calibration.is_some() && !x.calibrating {
                x.calibration_request = calibration;
            }
            (
                x.calibration_report.take(),
                x.calibrating,
                x.encoder_indexed,
                x.encoder_reversed,
                x.ntc_raw,
                (x.break_count, x.last_break, x.hardware_trip_a),
            )
        });
        self.log_breaks(breaks);
        let Self {
            controller, link, ..
        } = self;
        let temperature = scaling::ntc_celsius(ntc_raw);
        controller.set_board_temperature(temperature);
        link.transmit(|buf| controller.transmit(buf));
        let servo_cycles = DwtCycles::now().wrapping_sub(start);
        controller.record_timing(current_cycles, servo_cycles);

        if calibration.is_some() {
            defmt::info!(
                "calibration started (modulation {})",
                calibration.map_or(0.0, |c| c.modulation)
            );
        }
        if let Some(r) = report {
            log_calibration(r, reversed);
        }
        if mode != self.last_mode {
            defmt::info!("mode {} → {}", mode_name(self.last_mode), mode_name(mode));
            if mode == Mode::Fault {
                let f = controller.fault();
                defmt::error!("fault code {} on joint {}", f.code as u8, f.joint);
            }
            self.last_mode = mode;
        }
        let hot = ntc_raw >= self.hot_raw;
        if hot != self.last_over_temperature {
            let t = temperature.unwrap_or(f32::NAN);
            defmt::warn!(
                "board temperature {} °C (limit {})",
                t,
                crate::board::OVER_TEMPERATURE_C
            );
            self.last_over_temperature = hot;
        }
        self.ticks = self.ticks.wrapping_add(1);
        self.led.set(led_pattern(
            mode,
            calibrating,
            indexed,
            self.ticks,
            controller.servo_hz(),
        ));
    }
}

impl ServoTask {
    /// Logs a TIM1 break episode (distinct from the software over-current trip, which the
    /// core reports as the same OverCurrent fault) once when it starts and once when the
    /// break flags stay clear again, and a changed hardware trip level.
    fn log_breaks(&mut self, (count, event, trip_a): (u32, BreakEvent, f32)) {
        let new_periods = count.wrapping_sub(self.breaks_logged);
        self.breaks_logged = count;
        if new_periods != 0 && self.break_periods == 0 {
            if event.over_current() {
                defmt::error!(
                    "hardware over-current trip: TIM1 break 2 cut the bridge (comparators U/V/W high: {=u8:03b}); latched as OverCurrent, Stop clears it",
                    event.phases
                );
            } else {
                defmt::error!(
                    "TIM1 break 1 cut the bridge (system break: {}, TIM1_SR {=u32:#x}); latched as OverCurrent, Stop clears it",
                    event.system(),
                    event.flags
                );
            }
        } else if new_periods == 0 && self.break_periods != 0 {
            defmt::warn!(
                "TIM1 break flags clear again after {} current-loop periods",
                self.break_periods
            );
        }
        self.break_periods = if new_periods == 0 {
            0
        } else {
            self.break_periods.saturating_add(new_periods)
        };
        // trip_logged starts as NaN, so the first level is logged too.
        if trip_a != self.trip_logged {
            self.trip_logged = trip_a;
            defmt::info!("hardware over-current trip at {} A", trip_a);
        }
    }
}

/// The LED pattern: energised → on; Fault / Timeout → 4 Hz; calibrating → 10 Hz; waiting
/// for the encoder index → 1 Hz; Stopped and ready → a 50 ms blip each second.
fn led_pattern(mode: Mode, calibrating: bool, indexed: bool, ticks: u32, servo_hz: u32) -> bool {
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

fn log_calibration(r: CalibrationReport, reversed: bool) {
    match r {
        CalibrationReport::Finished(Outcome::Done(c)) => {
            defmt::info!(
                "calibration done: encoder_offset = {} rad, measured pole pairs {}, hysteresis {} rad, encoder reversed: {}",
                c.encoder_offset,
                c.measured_pole_pairs,
                c.hysteresis,
                reversed
            );
            if reversed {
                defmt::warn!("the encoder counts against the field: set ENCODER_REVERSED = true in board.rs (or swap two motor leads) and re-run");
            }
        }
        CalibrationReport::Finished(Outcome::Reversed) => {
            defmt::error!(
                "calibration: encoder still reversed after flipping it (check the A/B wiring)"
            )
        }
        CalibrationReport::Finished(Outcome::NoMotion) => {
            defmt::error!(
                "calibration: rotor did not move (motor leads, bus voltage, calibration current)"
            )
        }
        CalibrationReport::Finished(Outcome::PolePairMismatch(p)) => {
            defmt::error!(
                "calibration: sweep implies {} pole pairs, configured differently",
                p
            )
        }
        CalibrationReport::Finished(Outcome::NoIndex) => {
            defmt::error!("calibration: no encoder index within 1.5 turns (Z wiring, encoder mode)")
        }
        CalibrationReport::Finished(Outcome::EncoderFailed) => {
            defmt::error!("calibration: encoder lost counts during the sweep")
        }
        CalibrationReport::AbortedOverCurrent => defmt::error!("calibration aborted: over-current"),
        CalibrationReport::AbortedGateFault => {
            defmt::error!("calibration aborted: power-stage fault (failed start-up check)")
        }
        CalibrationReport::AbortedOverTemperature => {
            defmt::error!("calibration aborted: board over-temperature")
        }
        CalibrationReport::AbortedByCommand => {
            defmt::warn!("calibration aborted: host asked for power")
        }
        CalibrationReport::AbortedServoStalled => {
            defmt::error!("calibration aborted: servo task stalled")
        }
    }
}
