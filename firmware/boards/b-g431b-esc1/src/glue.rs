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
//!   accepted Configure), the current-loop divider, a calibration start on a button press
//!   while Stopped.
//! - [`Exchange`]: the only state the two share (an RTIC resource on the chip), with
//!   [`Exchange::take_feedback`] and [`Exchange::hand_over`] for the servo's two locks.

use crate::board::{PWM_HZ, SERVO_HZ_DEFAULT};
use crate::calibration::{Calibration, CalibrationSettings, Outcome};
use crate::heartbeat::ServoHeartbeat;
use crate::over_current::BreakEvent;
use firmware::hardware::MotorHardware;
use firmware::{CurrentCommand, CurrentFeedback, JointStage, PowerStage};
use protocol::{Mode, MotorConfig};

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
    /// A new motor configuration and `current_max` (A) for the current loop (after
    /// Configure was accepted).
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

/// What the servo takes back from the current loop after handing its tick over.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Handback {
    /// How the last calibration ended, once.
    pub report: Option<CalibrationReport>,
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
        Handback {
            report: self.calibration_report.take(),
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
    motor_config: Option<(MotorConfig, f32)>,
    calibration: Option<Calibration>,
    reversed_once: bool,
}

impl CurrentGlue {
    /// Unconfigured: the power stays off until a configuration arrives.
    pub fn new() -> Self {
        Self {
            stage: JointStage::new(),
            motor_config: None,
            calibration: None,
            reversed_once: false,
        }
    }

    /// The joint stage (current loop and its feedback fold).
    pub fn stage(&self) -> &JointStage {
        &self.stage
    }

    /// Applies the motor configuration (again): PI states cleared, turn count kept; the
    /// hardware trip follows `current_max`.
    fn apply_config<M: BoardMotor>(&mut self, motor: &mut M) {
        if let Some((config, current_max)) = &self.motor_config {
            self.stage.configure(config, *current_max, PWM_HZ as f32);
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
        let servo_alive = x.heartbeat.period(x.divider);
        let command = if servo_alive {
            x.command
        } else {
            CurrentCommand::default()
        };
        if self.calibration.is_some() {
            self.calibration_step(motor, x, servo_alive);
        } else {
            self.stage.step(motor, &command);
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
            x.calibrating = false;
            self.apply_config(motor);
        }
        self.stage.fold(CurrentFeedback {
            rotor,
            bus_voltage,
            gate_fault,
            over_temperature,
            ..CurrentFeedback::EMPTY
        });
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
    /// A newly accepted motor configuration and `current_max` (A), once per Configure.
    pub reconfigure: Option<(MotorConfig, f32)>,
    /// Current-loop periods per servo tick.
    pub divider: u32,
    /// Whether to start a calibration.
    pub calibration: CalibrationStart,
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
    /// `generation` and `motor_config` (joint 0's motor and `current_max`, A), `servo_hz`
    /// (Hz) and `mode`; the button level `pressed`, and the last measured `bus_voltage` (V).
    pub fn plan(
        &mut self,
        generation: u32,
        motor_config: Option<(MotorConfig, f32)>,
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
                Some((motor, current_max)) => {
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
        x.reconfigure = Some((motor(), current_max));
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
        x.reconfigure = Some((motor(), 8.0));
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
        let cfg = Some((motor(), 10.0));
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
        let cfg = Some((motor(), 10.0));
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
            reconfigure: Some((motor(), 10.0)),
            divider: 40,
            calibration: CalibrationStart::Start(settings()),
        };
        let back = x.hand_over(DRIVE, &plan);
        assert_eq!(x.command, DRIVE);
        assert_eq!(x.reconfigure, Some((motor(), 10.0)));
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
