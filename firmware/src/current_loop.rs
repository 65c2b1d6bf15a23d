//! The field-oriented current loop of one joint motor, run from the highest-priority interrupt
//! at the current-loop rate (default 20 kHz).
//!
//! One [`CurrentLoop::step`] per PWM period: read the phase currents and trip at once on
//! over-current, read the bus voltage, the encoder and the gate driver, unwrap the rotor angle
//! into turns, transform the currents into the rotor frame (Clarke, Park at the electrical
//! angle), run the d/q PI controllers (id_ref = 0) plus back-EMF and cross-coupling
//! feed-forward, limited to the voltage circle, transform back (inverse Park) and write SVPWM
//! duties, then apply the power-stage command.
//!
//! The step is allocation-free, panic-free, branch-light and calls no libm function (see
//! `scripts/bench-cycles.sh` for its cycle count on a Cortex-M4F).

use core::f32::consts::{PI, TAU};

use protocol::MotorConfig;

use crate::foc::{
    clarke, inverse_park, limit_to_circle, park, svpwm, voltage_circle_radius, Dq, PiController,
};
use crate::hardware::{EncoderError, MotorHardware};
use crate::math::{sin_cos, wrap_once};

/// Fraction of the space-vector voltage circle the loop uses at most, whatever the stage. The
/// 5 % left over keeps every low-side switch on for at least 2.5 % of each period; a stage
/// that needs more says so with a lower [`PhasePwm::DUTY_MAX`](crate::hardware::PhasePwm).
pub const MODULATION_LIMIT: f32 = 0.95;

/// The fraction of the voltage circle (radius `Vbus/√3`) usable on a stage whose largest duty
/// is `duty_max`: centred SVPWM puts the duties of a vector of modulation `m` within
/// `0.5 ± m/2`, so `m = 2·duty_max − 1`, capped at [`MODULATION_LIMIT`] (and at 0 for a
/// nonsensical `duty_max` below one half).
pub const fn modulation_limit(duty_max: f32) -> f32 {
    let m = 2.0 * duty_max - 1.0;
    if m > MODULATION_LIMIT {
        MODULATION_LIMIT
    } else if m > 0.0 {
        m
    } else {
        0.0
    }
}

/// Below this bus voltage, V, the loop does not drive (duties would be meaningless).
pub const MIN_DRIVE_BUS_VOLTAGE: f32 = 1.0;

/// How far ahead, in PWM periods, the output voltage is placed: duties computed from the
/// sample at t_k take effect from t_(k+1) and act, on average, half a period later, so the
/// rotor has turned by 1.5 periods' worth of electrical angle when the voltage acts.
pub const DELAY_COMPENSATION_PERIODS: f32 = 1.5;

/// Cut-off of the first-order filter on the rotor speed used for the feed-forward, Hz.
/// High enough to follow the rotor's acceleration, low enough that one 14-bit encoder count
/// per period (7.7 rad/s at 20 kHz) becomes a few hundredths of a volt.
pub const SPEED_FILTER_HZ: f32 = 500.0;

/// What the servo asks of a joint's power stage.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PowerStage {
    /// Every switch off, the motor coasts. Also clears a latched over-current trip.
    #[default]
    Off,
    /// All low-side switches on: the windings are shorted and the motor brakes.
    Brake,
    /// Field-oriented current control towards the commanded q current.
    Drive,
}

/// The servo's command to one current loop, held until the next servo tick.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CurrentCommand {
    /// q-axis (torque) current reference, A. The d-axis reference is always 0.
    pub iq_ref: f32,
    /// What the power stage should do.
    pub power: PowerStage,
}

/// The multi-turn mechanical rotor position, unwrapped from the single-turn encoder.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MotorPosition {
    /// Whole turns since the first valid encoder reading (which counts as turn 0).
    pub turns: i32,
    /// Angle within the turn, rad in `0.0..TAU`.
    pub angle: f32,
}

impl MotorPosition {
    /// The total rotor angle `TAU·turns + angle`, rad.
    pub fn radians(&self) -> f32 {
        TAU * self.turns as f32 + self.angle
    }
}

/// What one current-loop period measured and did, handed to the servo.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CurrentFeedback {
    /// Multi-turn unwrapped mechanical rotor position, or why the encoder failed this period.
    pub rotor: Result<MotorPosition, EncoderError>,
    /// Measured d-axis current, A.
    pub id: f32,
    /// Measured q-axis current, A.
    pub iq: f32,
    /// Measured DC bus voltage, V.
    pub bus_voltage: f32,
    /// The PI output had to be scaled onto the voltage circle this period: the circle of the
    /// stage's own duty limit ([`modulation_limit`] of `PhasePwm::DUTY_MAX`), so a duty the
    /// board would have to clip always shows here.
    pub voltage_limited: bool,
    /// Latched fast trip: some |phase current| exceeded `current_max`, or the stage's own
    /// hardware trip fired (`PhasePwm::take_hardware_trip`), and the PWM was disabled in that
    /// very period. Cleared only by a command with power Off while the hardware trip is no
    /// longer active.
    pub over_current: bool,
    /// The gate driver reports a fault (passed through as read this period).
    pub gate_fault: bool,
    /// The power stage is over its temperature limit (passed through as read this period).
    pub over_temperature: bool,
    /// A NaN or infinity was seen in the inputs or the state this period (the power stage
    /// was kept off for the period).
    pub non_finite: bool,
}

impl CurrentFeedback {
    /// The feedback before any period ran: no encoder reading yet, nothing measured.
    pub const EMPTY: Self = Self {
        rotor: Err(EncoderError::NoResponse),
        id: 0.0,
        iq: 0.0,
        bus_voltage: 0.0,
        voltage_limited: false,
        over_current: false,
        gate_fault: false,
        over_temperature: false,
        non_finite: false,
    };
}

impl Default for CurrentFeedback {
    /// [`CurrentFeedback::EMPTY`].
    fn default() -> Self {
        Self::EMPTY
    }
}

/// One joint's field-oriented current controller. See the module documentation.
#[derive(Debug, Clone)]
pub struct CurrentLoop {
    /// Gains and motor parameters were set by a valid [`CurrentLoop::configure`].
    configured: bool,
    /// Pole pairs, as f32.
    pole_pairs: f32,
    /// Electrical angle at encoder zero, rad.
    encoder_offset: f32,
    /// Phase inductance, H (cross-coupling feed-forward).
    inductance: f32,
    /// Permanent-magnet flux linkage, Wb (back-EMF feed-forward), from the torque constant.
    flux_linkage: f32,
    /// Loop rate, Hz (angle difference per period → speed).
    loop_hz: f32,
    /// Speed filter gain per period, 0..1.
    speed_gain: f32,
    /// Angle advance per unit electrical speed, s (DELAY_COMPENSATION_PERIODS / loop_hz).
    advance_time: f32,
    /// Filtered electrical speed, rad/s.
    electrical_speed: f32,
    /// Over-current trip threshold on each phase current, A.
    current_max: f32,
    /// d-axis current PI.
    pi_d: PiController,
    /// q-axis current PI.
    pi_q: PiController,
    /// The over-current trip is latched.
    tripped: bool,
    /// Unwrapping state: a valid encoder angle was seen.
    has_angle: bool,
    /// The last encoder reading was valid (the next difference is a speed sample).
    previous_valid: bool,
    /// Last valid single-turn angle, rad.
    last_angle: f32,
    /// Turn count of the last valid angle.
    turns: i32,
    /// Sine and cosine of the last valid electrical angle (used to report currents while the
    /// encoder fails).
    last_sin_cos: (f32, f32),
}

impl Default for CurrentLoop {
    fn default() -> Self {
        Self::new()
    }
}

impl CurrentLoop {
    /// An unconfigured loop: it measures and reports, but keeps the power stage off.
    pub const fn new() -> Self {
        Self {
            configured: false,
            pole_pairs: 1.0,
            encoder_offset: 0.0,
            inductance: 0.0,
            flux_linkage: 0.0,
            loop_hz: 0.0,
            speed_gain: 0.0,
            advance_time: 0.0,
            electrical_speed: 0.0,
            current_max: 0.0,
            pi_d: PiController::new(),
            pi_q: PiController::new(),
            tripped: false,
            has_angle: false,
            previous_valid: false,
            last_angle: 0.0,
            turns: 0,
            last_sin_cos: (0.0, 1.0),
        }
    }

    /// Applies a motor configuration: PI gains Kp = L·ωc (V/A) and Ki = R·ωc (V/(A·s)) with
    /// ωc = `motor.current_bandwidth` (rad/s), sample period 1/`loop_hz` (Hz), over-current
    /// trip at `current_max` (A, on each phase), feed-forward flux linkage
    /// λ = torque_constant / (1.5·pole_pairs) (Wb).
    ///
    /// A configuration with a non-finite or non-positive R, L, ωc, `current_max` or
    /// `loop_hz`, a non-finite or negative torque constant, or zero pole pairs, leaves the
    /// loop unconfigured (power stage held off).
    /// The PI states are cleared; a latched over-current trip stays latched; the turn count
    /// is kept (the rotor did not move because the configuration changed).
    pub fn configure(&mut self, motor: &MotorConfig, current_max: f32, loop_hz: f32) {
        let positive = |x: f32| x.is_finite() && x > 0.0;
        let valid = motor.pole_pairs >= 1
            && positive(motor.resistance)
            && positive(motor.inductance)
            && positive(motor.current_bandwidth)
            && positive(current_max)
            && positive(loop_hz)
            && motor.encoder_offset.is_finite()
            && motor.torque_constant.is_finite()
            && motor.torque_constant >= 0.0;
        self.pi_d.reset();
        self.pi_q.reset();
        if !valid {
            self.configured = false;
            return;
        }
        let kp = motor.inductance * motor.current_bandwidth;
        let ki = motor.resistance * motor.current_bandwidth;
        let dt = 1.0 / loop_hz;
        self.pi_d.set_gains(kp, ki, dt);
        self.pi_q.set_gains(kp, ki, dt);
        self.pole_pairs = f32::from(motor.pole_pairs);
        self.encoder_offset = motor.encoder_offset;
        self.inductance = motor.inductance;
        self.flux_linkage = motor.torque_constant / (1.5 * self.pole_pairs);
        self.loop_hz = loop_hz;
        // Backward-Euler first-order low-pass: gain x/(1+x) with x = 2π·f·Ts, in (0, 1) for
        // any rate.
        let x = TAU * SPEED_FILTER_HZ * dt;
        self.speed_gain = x / (1.0 + x);
        self.advance_time = DELAY_COMPENSATION_PERIODS * dt;
        self.electrical_speed = 0.0;
        self.current_max = current_max;
        self.configured = true;
    }

    /// Whether a valid configuration was applied.
    pub fn is_configured(&self) -> bool {
        self.configured
    }

    /// One current-loop period: measure, control, write duties and apply `cmd.power`.
    ///
    /// The power stage is driven only when the loop is configured, `cmd.power` is Drive, no
    /// over-current trip is latched, the encoder answered, every input is finite and the bus
    /// is above [`MIN_DRIVE_BUS_VOLTAGE`]; otherwise it is disabled (or braked, when Brake is
    /// asked and neither an unconfigured loop nor a trip forbids it), and the PI states are
    /// cleared.
    ///
    /// Always inlined: a board places its current-loop interrupt in fast RAM (the
    /// B-G431B-ESC1's CCM SRAM), and the step must land there with it, not in flash.
    #[inline(always)]
    pub fn step<H: MotorHardware>(&mut self, hw: &mut H, cmd: &CurrentCommand) -> CurrentFeedback {
        // 1. Phase currents and the fast over-current trip, before anything else.
        let currents = hw.phase_currents();
        if cmd.power == PowerStage::Off {
            self.tripped = false;
        }
        let [ia, ib, ic] = currents;
        let limit = self.current_max;
        let hardware_trip = hw.take_hardware_trip();
        if hardware_trip || ia.abs() > limit || ib.abs() > limit || ic.abs() > limit {
            hw.disable();
            self.tripped = true;
        }

        // 2. The other inputs.
        let bus_voltage = hw.bus_voltage();
        let encoder = hw.angle();
        let gate_fault = hw.fault();
        let over_temperature = hw.over_temperature();

        // 3. Rotor position: unwrap turns, electrical angle.
        let mut non_finite = !(ia.is_finite()
            && ib.is_finite()
            && ic.is_finite()
            && bus_voltage.is_finite()
            && cmd.iq_ref.is_finite());
        let (rotor, bad_angle) = self.track(encoder);
        non_finite |= bad_angle;
        let mut electrical = 0.0;
        if let Ok(position) = rotor {
            electrical = self.pole_pairs * position.angle + self.encoder_offset;
            self.last_sin_cos = sin_cos(electrical);
        }
        let (sin, cos) = self.last_sin_cos;

        // 4. Measured currents in the rotor frame.
        let measured = park(clarke(currents), sin, cos);

        // 5. Control, or power stage off.
        let may_drive = self.configured
            && !self.tripped
            && rotor.is_ok()
            && !non_finite
            && bus_voltage >= MIN_DRIVE_BUS_VOLTAGE;
        let mut voltage_limited = false;
        if cmd.power == PowerStage::Drive && may_drive {
            let v_max = voltage_circle_radius(bus_voltage, modulation_limit(H::DUTY_MAX));
            let error = Dq {
                d: -measured.d,
                q: cmd.iq_ref - measured.q,
            };
            // Feed-forward of the motor's own voltages at this speed: −ω·L·iq on d,
            // ω·(L·id + λ) on q. The PIs then only handle what the model misses.
            let omega = self.electrical_speed;
            let wanted = Dq {
                d: self.pi_d.output(error.d) - omega * self.inductance * measured.q,
                q: self.pi_q.output(error.q)
                    + omega * (self.inductance * measured.d + self.flux_linkage),
            };
            let (applied, limited) = limit_to_circle(wanted, v_max);
            if applied.d.is_finite() && applied.q.is_finite() {
                voltage_limited = limited;
                self.pi_d.integrate(error.d, wanted.d, limited, v_max);
                self.pi_q.integrate(error.q, wanted.q, limited, v_max);
                // Place the voltage where the rotor will be when it acts.
                let (sin_out, cos_out) = sin_cos(electrical + omega * self.advance_time);
                let duties = svpwm(inverse_park(applied, sin_out, cos_out), 1.0 / bus_voltage);
                hw.set_duties(duties);
                if !hw.is_enabled() {
                    hw.enable();
                }
            } else {
                non_finite = true;
                self.power_down(hw);
            }
        } else if cmd.power == PowerStage::Brake && self.configured && !self.tripped {
            self.pi_d.reset();
            self.pi_q.reset();
            hw.brake();
        } else {
            self.power_down(hw);
        }

        CurrentFeedback {
            rotor,
            id: measured.d,
            iq: measured.q,
            bus_voltage,
            voltage_limited,
            over_current: self.tripped,
            gate_fault,
            over_temperature,
            non_finite,
        }
    }

    /// Power stage off and PI states cleared.
    #[inline(always)]
    fn power_down<H: MotorHardware>(&mut self, hw: &mut H) {
        self.pi_d.reset();
        self.pi_q.reset();
        hw.disable();
    }

    /// Follows the rotor through one encoder `reading` (rad, single turn) without driving:
    /// unwraps it into the multi-turn position (as [`CurrentLoop::step`] does) and returns it,
    /// or the error (a non-finite angle is [`EncoderError::BadData`]). For code that moves the
    /// rotor itself (an encoder calibration) so that the turn count stays right meanwhile.
    #[inline(always)]
    pub fn track_rotor(
        &mut self,
        reading: Result<f32, EncoderError>,
    ) -> Result<MotorPosition, EncoderError> {
        self.track(reading).0
    }

    /// [`CurrentLoop::track_rotor`], also saying whether the reading was a non-finite angle.
    #[inline(always)]
    fn track(
        &mut self,
        reading: Result<f32, EncoderError>,
    ) -> (Result<MotorPosition, EncoderError>, bool) {
        match reading {
            Ok(angle) if angle.is_finite() => (Ok(self.unwrap(wrap_once(angle))), false),
            Ok(_) => {
                self.previous_valid = false;
                (Err(EncoderError::BadData), true)
            }
            Err(e) => {
                self.previous_valid = false;
                (Err(e), false)
            }
        }
    }

    /// Forgets the turn count: the next valid encoder reading counts as turn 0 (after the
    /// encoder's counting direction was reversed, when the old count means nothing).
    pub fn restart_turns(&mut self) {
        self.has_angle = false;
        self.previous_valid = false;
        self.turns = 0;
        self.electrical_speed = 0.0;
    }

    /// Unwraps a valid single-turn `angle` (rad, `0.0..TAU`) into a multi-turn position,
    /// assuming the rotor moved less than half a turn since the last valid reading, and
    /// updates the speed estimate when the previous period's reading was valid too.
    #[inline(always)]
    fn unwrap(&mut self, angle: f32) -> MotorPosition {
        if self.has_angle {
            let mut delta = angle - self.last_angle;
            if delta > PI {
                self.turns = self.turns.wrapping_sub(1);
                delta -= TAU;
            } else if delta < -PI {
                self.turns = self.turns.wrapping_add(1);
                delta += TAU;
            }
            if self.previous_valid {
                let speed = delta * self.loop_hz * self.pole_pairs;
                self.electrical_speed += self.speed_gain * (speed - self.electrical_speed);
            }
        }
        self.has_angle = true;
        self.previous_valid = true;
        self.last_angle = angle;
        MotorPosition {
            turns: self.turns,
            angle,
        }
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use crate::scripted::{motor, Scripted};

    const DRIVE: CurrentCommand = CurrentCommand {
        iq_ref: 1.0,
        power: PowerStage::Drive,
    };

    #[test]
    fn unconfigured_loop_keeps_power_off() {
        let mut hw = Scripted::new();
        let mut current_loop = CurrentLoop::new();
        current_loop.step(&mut hw, &DRIVE);
        assert!(!hw.enabled);
    }

    #[test]
    fn invalid_configuration_keeps_power_off() {
        let mut hw = Scripted::new();
        let mut current_loop = CurrentLoop::new();
        let mut bad = motor();
        bad.inductance = f32::NAN;
        current_loop.configure(&bad, 10.0, 20_000.0);
        assert!(!current_loop.is_configured());
        current_loop.step(&mut hw, &DRIVE);
        assert!(!hw.enabled);
    }

    #[test]
    fn drive_enables_and_writes_duties_in_range() {
        let mut hw = Scripted::new();
        let mut current_loop = CurrentLoop::new();
        current_loop.configure(&motor(), 10.0, 20_000.0);
        let feedback = current_loop.step(&mut hw, &DRIVE);
        assert!(hw.enabled);
        assert!(hw.duties.iter().all(|d| (0.0..=1.0).contains(d)));
        assert!(
            hw.duties != [0.5; 3],
            "a q-current error must give a non-zero voltage"
        );
        assert!(!feedback.non_finite && !feedback.over_current);
    }

    #[test]
    fn over_current_trips_at_once_and_latches_until_off() {
        let mut hw = Scripted::new();
        let mut current_loop = CurrentLoop::new();
        current_loop.configure(&motor(), 10.0, 20_000.0);
        current_loop.step(&mut hw, &DRIVE);
        assert!(hw.enabled);
        hw.currents = [-10.5, 5.0, 5.5];
        let feedback = current_loop.step(&mut hw, &DRIVE);
        assert!(feedback.over_current && !hw.enabled);
        // Current back to normal: still latched while Drive or Brake is asked.
        hw.currents = [0.0; 3];
        for power in [PowerStage::Drive, PowerStage::Brake] {
            let cmd = CurrentCommand { iq_ref: 1.0, power };
            let feedback = current_loop.step(&mut hw, &cmd);
            assert!(feedback.over_current && !hw.enabled && !hw.braking);
        }
        let off = CurrentCommand::default();
        assert!(!current_loop.step(&mut hw, &off).over_current);
        current_loop.step(&mut hw, &DRIVE);
        assert!(hw.enabled);
    }

    #[test]
    fn hardware_trip_latches_like_a_sampled_over_current() {
        let mut hw = Scripted::new();
        let mut current_loop = CurrentLoop::new();
        current_loop.configure(&motor(), 10.0, 20_000.0);
        current_loop.step(&mut hw, &DRIVE);
        assert!(hw.enabled);
        // The comparators fire although the sampled currents look normal.
        hw.hardware_trip = true;
        let feedback = current_loop.step(&mut hw, &DRIVE);
        assert!(feedback.over_current && !hw.enabled);
        hw.hardware_trip = false;
        let feedback = current_loop.step(&mut hw, &DRIVE);
        assert!(
            feedback.over_current && !hw.enabled,
            "latched while Drive is asked"
        );
        // Off while the protection is still active does not clear it.
        hw.hardware_trip = true;
        let off = CurrentCommand::default();
        assert!(current_loop.step(&mut hw, &off).over_current);
        assert!(current_loop.step(&mut hw, &DRIVE).over_current && !hw.enabled);
        hw.hardware_trip = false;
        assert!(!current_loop.step(&mut hw, &off).over_current);
        current_loop.step(&mut hw, &DRIVE);
        assert!(hw.enabled);
        assert_eq!(hw.trips_taken, 7, "asked once per period");
    }

    #[test]
    fn brake_and_off_are_applied() {
        let mut hw = Scripted::new();
        let mut current_loop = CurrentLoop::new();
        current_loop.configure(&motor(), 10.0, 20_000.0);
        let brake = CurrentCommand {
            iq_ref: 0.0,
            power: PowerStage::Brake,
        };
        current_loop.step(&mut hw, &brake);
        assert!(hw.braking);
        current_loop.step(&mut hw, &CurrentCommand::default());
        assert!(!hw.braking && !hw.enabled);
    }

    #[test]
    fn encoder_error_propagates_and_stops_driving() {
        let mut hw = Scripted::new();
        let mut current_loop = CurrentLoop::new();
        current_loop.configure(&motor(), 10.0, 20_000.0);
        current_loop.step(&mut hw, &DRIVE);
        hw.angle = Err(EncoderError::NoResponse);
        let feedback = current_loop.step(&mut hw, &DRIVE);
        assert_eq!(feedback.rotor, Err(EncoderError::NoResponse));
        assert!(!hw.enabled);
        hw.angle = Ok(f32::NAN);
        let feedback = current_loop.step(&mut hw, &DRIVE);
        assert_eq!(feedback.rotor, Err(EncoderError::BadData));
        assert!(feedback.non_finite && !hw.enabled);
    }

    #[test]
    fn non_finite_inputs_are_flagged_and_keep_power_off() {
        let mut current_loop = CurrentLoop::new();
        current_loop.configure(&motor(), 10.0, 20_000.0);
        for case in 0..3 {
            let mut hw = Scripted::new();
            let mut cmd = DRIVE;
            match case {
                0 => hw.currents = [f32::NAN, 0.0, 0.0],
                1 => hw.bus = f32::INFINITY,
                _ => cmd.iq_ref = f32::NAN,
            }
            let feedback = current_loop.step(&mut hw, &cmd);
            assert!(feedback.non_finite, "case {case}");
            assert!(!hw.enabled, "case {case}");
        }
    }

    #[test]
    fn gate_fault_is_passed_through() {
        let mut hw = Scripted::new();
        let mut current_loop = CurrentLoop::new();
        current_loop.configure(&motor(), 10.0, 20_000.0);
        hw.fault = true;
        assert!(current_loop.step(&mut hw, &DRIVE).gate_fault);
        hw.fault = false;
        assert!(!current_loop.step(&mut hw, &DRIVE).gate_fault);
    }

    #[test]
    fn rotor_angle_unwraps_across_turns() {
        let mut hw = Scripted::new();
        let mut current_loop = CurrentLoop::new();
        let off = CurrentCommand::default();
        // Forward 3 turns, then back 5, in steps of 0.5 rad.
        let mut total = 0.0_f32;
        let steps = core::iter::repeat_n(0.5_f32, 38).chain(core::iter::repeat_n(-0.5, 63));
        for delta in steps {
            total += delta;
            hw.angle = Ok(total.rem_euclid(TAU));
            let feedback = current_loop.step(&mut hw, &off);
            let position = feedback.rotor.expect("valid angle");
            assert!(
                (position.radians() - total).abs() < 1e-3,
                "{position:?} vs {total}"
            );
        }
        assert!(total < -TAU, "went negative: {total}");
    }

    #[test]
    fn voltage_limit_is_reported_on_a_large_step() {
        let mut hw = Scripted::new();
        hw.bus = 5.0;
        let mut current_loop = CurrentLoop::new();
        current_loop.configure(&motor(), 100.0, 20_000.0);
        let cmd = CurrentCommand {
            iq_ref: 50.0,
            power: PowerStage::Drive,
        };
        let feedback = current_loop.step(&mut hw, &cmd);
        assert!(feedback.voltage_limited);
        assert!(hw.duties.iter().all(|d| (0.0..=1.0).contains(d)));
    }

    #[test]
    fn modulation_limit_follows_the_stage_duty_limit() {
        assert_eq!(modulation_limit(1.0), MODULATION_LIMIT);
        assert!((modulation_limit(0.94) - 0.88).abs() < 1e-6);
        assert_eq!(modulation_limit(0.4), 0.0);
    }

    /// A q-voltage demand of modulation 0.91 (between a 0.94-duty stage's 0.88 and the core's
    /// 0.95): the B-G431B-ESC1 used to clip it silently in its PWM driver.
    #[test]
    fn a_demand_beyond_the_stage_duty_limit_is_limited_and_reported() {
        let bus = 24.0_f32;
        // First period: the PI output is Kp·iq_ref = L·ωc·iq_ref (no integral, no speed).
        let kp = motor().inductance * motor().current_bandwidth;
        let wanted = 0.91 * bus / 3.0_f32.sqrt();
        let cmd = CurrentCommand {
            iq_ref: wanted / kp,
            power: PowerStage::Drive,
        };
        let mut limited_stage = Scripted::<940>::with_duty_limit();
        let mut full_stage = Scripted::new();
        let mut worst = 0.0_f32;
        for k in 0..64 {
            let angle = k as f32 * TAU / 64.0;
            limited_stage.angle = Ok(angle);
            full_stage.angle = Ok(angle);
            let mut a = CurrentLoop::new();
            a.configure(&motor(), 10.0, 20_000.0);
            let fb = a.step(&mut limited_stage, &cmd);
            assert!(
                fb.voltage_limited,
                "angle {angle}: clipping must be reported"
            );
            for d in limited_stage.duties {
                worst = worst.max(d).max(1.0 - d);
            }
            let mut b = CurrentLoop::new();
            b.configure(&motor(), 10.0, 20_000.0);
            let fb = b.step(&mut full_stage, &cmd);
            assert!(
                !fb.voltage_limited,
                "angle {angle}: within 0.95 on a full stage"
            );
        }
        std::println!(
            "0.94-duty stage, modulation-0.91 demand: duties within {worst:.5} of the rails"
        );
        assert!(worst <= 0.94 + 1e-5, "{worst}");
    }

    #[test]
    fn duties_never_exceed_the_stage_limit_on_any_demand() {
        let mut hw = Scripted::<940>::with_duty_limit();
        hw.bus = 12.0;
        let mut worst = 0.0_f32;
        let mut limited = 0;
        let mut current_loop = CurrentLoop::new();
        current_loop.configure(&motor(), 100.0, 20_000.0);
        for k in 0..500 {
            hw.angle = Ok((k as f32 * 0.37).rem_euclid(TAU));
            let cmd = CurrentCommand {
                iq_ref: if k % 2 == 0 { 80.0 } else { -80.0 },
                power: PowerStage::Drive,
            };
            if current_loop.step(&mut hw, &cmd).voltage_limited {
                limited += 1;
            }
            for d in hw.duties {
                worst = worst.max(d).max(1.0 - d);
            }
        }
        std::println!(
            "80 A demands at 12 V, rotor jumping: {limited}/500 limited, duties within {worst:.5}"
        );
        assert!(limited > 400, "{limited}");
        assert!(worst <= 0.94 + 1e-5, "{worst}");
    }

    #[test]
    fn turn_count_survives_configure_and_tracking() {
        let mut hw = Scripted::new();
        let mut current_loop = CurrentLoop::new();
        let off = CurrentCommand::default();
        let mut total = 0.0_f32;
        for _ in 0..40 {
            total += 0.5;
            hw.angle = Ok(total.rem_euclid(TAU));
            current_loop.step(&mut hw, &off);
        }
        current_loop.configure(&motor(), 10.0, 20_000.0);
        // Moved by something else (a calibration) while the loop only tracks.
        for _ in 0..20 {
            total += 0.5;
            let p = current_loop.track_rotor(Ok(total.rem_euclid(TAU)));
            assert!((p.expect("valid").radians() - total).abs() < 1e-3);
        }
        current_loop.configure(&motor(), 10.0, 20_000.0);
        hw.angle = Ok(total.rem_euclid(TAU));
        let p = current_loop.step(&mut hw, &off).rotor.expect("valid");
        std::println!(
            "after 2 configures: {} turns + {:.3} rad vs {total:.3} rad",
            p.turns,
            p.angle
        );
        assert!(p.turns >= 4 && (p.radians() - total).abs() < 1e-3);
        current_loop.restart_turns();
        let p = current_loop.step(&mut hw, &off).rotor.expect("valid");
        assert_eq!(p.turns, 0);
    }
}
