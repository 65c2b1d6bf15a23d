//! Motor calibration over the link: a state machine stepped once per current-loop period on
//! one joint's raw hardware while the board is Stopped (what [`crate::Board`] runs for
//! `ToBoard::Calibrate`).
//!
//! Steps ([`CalibrationStep`]), all open loop (no current control), with voltage vectors of
//! amplitude `V = current · R_configured`:
//! 1. **current offsets**: power stage off for [`OFFSET_SETTLE_S`], then each phase's reading
//!    averaged over [`OFFSET_AVERAGE_S`];
//! 2. **resistance**: the vector at electrical angle 0 is ramped up over [`RAMP_S`] (the rotor
//!    locks to it) and held for [`HOLD_S`]; `R = V_α / i_α` over the hold's last
//!    [`AVERAGE_S`], with `V_α = m·Vbus/2` the vector actually applied and `i_α` the
//!    amplitude-invariant Clarke current, offsets removed; the rotor angle is averaged over
//!    the same window (rest A);
//! 3. **encoder**: the vector turns one electrical turn forward over [`SWEEP_S`] and settles
//!    for [`HOLD_S`] (rest B). The encoder's travel B − A, followed period by period, gives the
//!    direction (its sign) and checks the pole pairs (`2π / |B − A|`); the electrical angle at
//!    encoder zero follows from both rests (`electrical = p·θ + offset`, θ in the corrected
//!    direction), averaged on the circle;
//! 4. **inductance**: the stage is off for [`DECAY_S`] (the current decays, the rotor stays
//!    aligned), then the same vector is applied as a step along the now aligned d axis (no
//!    torque): `i(t) = i∞(1 − e^(−t·R/L))`, so `ln(1 − i/i∞)` is a line of slope `−R/L` in t;
//!    its least-squares slope over the samples with `0.1 < i/i∞ < 0.9` (a constant sampling
//!    delay does not change a slope) gives L.
//!
//! A board whose encoder gives no absolute angle until it has seen an index pulse (the
//! B-G431B-ESC1's ABZ encoder) starts with [`Calibration::searching_index`]: step 0, **index
//! search** ([`CalibrationStep::IndexSearch`]), ramps the vector up at electrical angle 0
//! over [`RAMP_S`] and then turns it forward at one electrical turn per [`SWEEP_S`] until the
//! encoder answers, failing with `EncoderFailed` after [`INDEX_SEARCH_TURNS`] mechanical
//! turns; then holds the vector for [`HOLD_S`] (the rotor comes to rest), ramps it down over
//! [`RAMP_S`] and applies zero volts for [`OFFSET_SETTLE_S`], so that no current is left when
//! the power goes off for the offsets. An encoder that answers at once skips it.
//!
//! Throughout, a phase current above `current_max`, a gate-driver or temperature fault, a
//! non-finite reading or an encoder error ends it (power off) with the reason.

use core::f32::consts::{PI, TAU};

use protocol::{CalibrationFailure, CalibrationResult, CalibrationStep, FaultCode, MotorConfig};

use crate::foc::sine_duties;
use crate::hardware::{EncoderError, MotorHardware};
use crate::math::{sin_cos, wrap_once};
use crate::settings::OFFSET_MAX;

/// Power off before the offsets are averaged, s.
pub const OFFSET_SETTLE_S: f32 = 0.01;
/// Offset averaging window, s.
pub const OFFSET_AVERAGE_S: f32 = 0.025;
/// Ramp of the locking vector, s.
pub const RAMP_S: f32 = 0.1;
/// Hold at each rest, s.
pub const HOLD_S: f32 = 0.3;
/// Averaging window at the end of each hold, s.
pub const AVERAGE_S: f32 = 0.1;
/// One electrical turn of the sweep, s.
pub const SWEEP_S: f32 = 0.5;
/// Power off before the inductance step, s.
pub const DECAY_S: f32 = 0.05;
/// Longest inductance step, s.
pub const STEP_MAX_S: f32 = 0.02;
/// Largest modulation (fraction of half the bus voltage) the calibration applies.
pub const MODULATION_MAX: f32 = 0.5;
/// Longest index search, mechanical turns.
pub const INDEX_SEARCH_TURNS: f32 = 1.5;
/// Smallest current accepted as "the current rose", fraction of the test current.
pub const CURRENT_MIN_FRACTION: f32 = 0.2;

#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    IndexSearch,
    /// The index has passed with the vector at this electrical angle, rad: ramp it down.
    IndexRelease(f32),
    OffsetSettle,
    OffsetAverage,
    Ramp,
    HoldA,
    Sweep,
    HoldB,
    Decay,
    Step,
}

/// Running sums of a circular mean.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct Circle {
    cos: f32,
    sin: f32,
}

impl Circle {
    fn add(&mut self, angle: f32) {
        let (sin, cos) = sin_cos(angle);
        self.cos += cos;
        self.sin += sin;
    }
    fn mean(&self) -> f32 {
        wrap_once(libm::atan2f(self.sin, self.cos))
    }
}

/// What one step of a calibration came to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Progress {
    /// Still running, in this step.
    Running(CalibrationStep),
    /// Finished (the power stage is off).
    Finished(Result<CalibrationResult, CalibrationFailure>),
}

/// One joint's calibration. See the module docs.
#[derive(Debug, Clone, PartialEq)]
pub struct Calibration {
    phase: Phase,
    n: u32,
    loop_hz: f32,
    pole_pairs: u8,
    current: f32,
    current_max: f32,
    voltage: f32,
    offsets: [f32; 3],
    offset_sum: [f32; 3],
    i_sum: f32,
    v_sum: f32,
    samples: u32,
    rest_a: Circle,
    rest_b: Circle,
    travel: f32,
    previous: f32,
    resistance: f32,
    step_voltage: f32,
    fit: [f32; 5],
    finished: bool,
}

/// Periods in `seconds` at `hz`, at least 1.
fn periods(seconds: f32, hz: f32) -> u32 {
    let n = seconds * hz;
    if n >= 1.0 {
        n as u32
    } else {
        1
    }
}

impl Calibration {
    /// A calibration of the motor `motor` (pole pairs and nominal resistance) with test
    /// current `current` A and over-current trip `current_max` A, stepped at `loop_hz` Hz.
    pub fn new(motor: &MotorConfig, current: f32, current_max: f32, loop_hz: f32) -> Self {
        Self {
            phase: Phase::OffsetSettle,
            n: 0,
            loop_hz,
            pole_pairs: motor.pole_pairs.max(1),
            current,
            current_max,
            voltage: current * motor.resistance,
            offsets: [0.0; 3],
            offset_sum: [0.0; 3],
            i_sum: 0.0,
            v_sum: 0.0,
            samples: 0,
            rest_a: Circle::default(),
            rest_b: Circle::default(),
            travel: 0.0,
            previous: 0.0,
            resistance: 0.0,
            step_voltage: 0.0,
            fit: [0.0; 5],
            finished: false,
        }
    }

    /// The same calibration, first turning the rotor until the encoder answers (its index
    /// has passed); see the module docs.
    pub fn searching_index(mut self) -> Self {
        self.phase = Phase::IndexSearch;
        self
    }

    /// The step the calibration is in.
    pub fn step_name(&self) -> CalibrationStep {
        match self.phase {
            Phase::IndexSearch | Phase::IndexRelease(_) => CalibrationStep::IndexSearch,
            Phase::OffsetSettle | Phase::OffsetAverage => CalibrationStep::CurrentOffsets,
            Phase::Ramp | Phase::HoldA => CalibrationStep::Resistance,
            Phase::Sweep | Phase::HoldB => CalibrationStep::Encoder,
            Phase::Decay | Phase::Step => CalibrationStep::Inductance,
        }
    }

    fn goto(&mut self, phase: Phase) {
        self.phase = phase;
        self.n = 0;
        self.samples = 0;
        self.i_sum = 0.0;
        self.v_sum = 0.0;
    }

    fn finish<H: MotorHardware>(
        &mut self,
        hw: &mut H,
        result: Result<CalibrationResult, CalibrationFailure>,
    ) -> Progress {
        hw.disable();
        self.finished = true;
        Progress::Finished(result)
    }

    /// Applies a vector of amplitude `volts` at electrical `angle`; the modulation used.
    fn drive<H: MotorHardware>(&self, hw: &mut H, angle: f32, volts: f32, bus: f32) -> f32 {
        let m = (volts / (0.5 * bus)).clamp(0.0, MODULATION_MAX);
        hw.set_duties(sine_duties(angle, m));
        if !hw.is_enabled() {
            hw.enable();
        }
        m
    }

    /// One current-loop period on the joint's raw hardware `hw` (no direction or offset
    /// correction applied).
    pub fn step<H: MotorHardware>(&mut self, hw: &mut H) -> Progress {
        if self.finished {
            hw.disable();
            return Progress::Finished(Err(CalibrationFailure::NotStopped));
        }
        let raw = hw.phase_currents();
        let bus = hw.bus_voltage();
        let angle = hw.angle();
        let fault = hw.fault();
        let hot = hw.over_temperature();
        if fault || hot {
            let code = if fault {
                FaultCode::GateDriver
            } else {
                FaultCode::OverTemperature
            };
            return self.finish(hw, Err(CalibrationFailure::Fault(code)));
        }
        if !(raw.iter().all(|x| x.is_finite()) && bus.is_finite()) {
            return self.finish(hw, Err(CalibrationFailure::Fault(FaultCode::NonFinite)));
        }
        let i = [
            raw[0] - self.offsets[0],
            raw[1] - self.offsets[1],
            raw[2] - self.offsets[2],
        ];
        if i.iter().any(|x| x.abs() > self.current_max) {
            return self.finish(hw, Err(CalibrationFailure::Fault(FaultCode::OverCurrent)));
        }
        if self.phase == Phase::IndexSearch {
            return self.search_index(hw, angle, bus);
        }
        let theta = match angle {
            Ok(a) if a.is_finite() => wrap_once(a),
            _ => return self.finish(hw, Err(CalibrationFailure::EncoderFailed)),
        };
        let i_alpha = (2.0 * i[0] - i[1] - i[2]) / 3.0;
        let hz = self.loop_hz;
        self.n += 1;
        match self.phase {
            // Stepped by `search_index` above, before an angle is required.
            Phase::IndexSearch => {}
            Phase::IndexRelease(angle) => {
                // Held until the rotor rests, down to zero, and zero (the windings shorted
                // through the bridge) while the current decays, before the power goes off:
                // no current is left to freewheel while the offsets are measured.
                let (hold, ramp) = (periods(HOLD_S, hz), periods(RAMP_S, hz));
                let down = self.n.saturating_sub(hold) as f32 / ramp as f32;
                let left = 1.0 - down.min(1.0);
                self.drive(hw, angle, self.voltage * left, bus);
                if self.n >= hold + ramp + periods(OFFSET_SETTLE_S, hz) {
                    hw.disable();
                    self.goto(Phase::OffsetSettle);
                }
            }
            Phase::OffsetSettle => {
                hw.disable();
                if self.n >= periods(OFFSET_SETTLE_S, hz) {
                    self.goto(Phase::OffsetAverage);
                }
            }
            Phase::OffsetAverage => {
                hw.disable();
                for (o, r) in self.offset_sum.iter_mut().zip(raw) {
                    *o += r;
                }
                if self.n >= periods(OFFSET_AVERAGE_S, hz) {
                    let n = self.n as f32;
                    for (o, sum) in self.offsets.iter_mut().zip(self.offset_sum) {
                        *o = sum / n;
                    }
                    if let Some(&o) = self.offsets.iter().find(|o| o.abs() > OFFSET_MAX) {
                        return self.finish(hw, Err(CalibrationFailure::OffsetTooLarge(o)));
                    }
                    if bus < 1.0 {
                        let low = CalibrationFailure::Fault(FaultCode::BusUnderVoltage);
                        return self.finish(hw, Err(low));
                    }
                    self.goto(Phase::Ramp);
                }
            }
            Phase::Ramp => {
                let ramp = periods(RAMP_S, hz);
                let volts = self.voltage * (self.n as f32 / ramp as f32).min(1.0);
                self.drive(hw, 0.0, volts, bus);
                if self.n >= ramp {
                    self.goto(Phase::HoldA);
                }
            }
            Phase::HoldA => {
                let m = self.drive(hw, 0.0, self.voltage, bus);
                let hold = periods(HOLD_S, hz);
                if self.n + periods(AVERAGE_S, hz) > hold {
                    self.i_sum += i_alpha;
                    self.v_sum += 0.5 * m * bus;
                    self.samples += 1;
                    self.rest_a.add(theta);
                }
                if self.n >= hold {
                    let n = self.samples.max(1) as f32;
                    let (current, volts) = (self.i_sum / n, self.v_sum / n);
                    if current.is_nan() || current <= CURRENT_MIN_FRACTION * self.current {
                        return self.finish(hw, Err(CalibrationFailure::NoCurrent(current)));
                    }
                    self.resistance = volts / current;
                    self.previous = theta;
                    self.travel = 0.0;
                    self.goto(Phase::Sweep);
                }
            }
            Phase::Sweep => {
                self.follow(theta);
                let sweep = periods(SWEEP_S, hz);
                let electrical = TAU * (self.n as f32 / sweep as f32).min(1.0);
                self.drive(hw, electrical, self.voltage, bus);
                if self.n >= sweep {
                    self.goto(Phase::HoldB);
                }
            }
            Phase::HoldB => {
                self.follow(theta);
                self.drive(hw, 0.0, self.voltage, bus);
                let hold = periods(HOLD_S, hz);
                if self.n + periods(AVERAGE_S, hz) > hold {
                    self.rest_b.add(theta);
                }
                if self.n >= hold {
                    let expected = TAU / self.pole_pairs as f32;
                    if self.travel.abs() < 0.25 * expected {
                        return self.finish(hw, Err(CalibrationFailure::NoMotion));
                    }
                    let measured = TAU / self.travel.abs();
                    if (measured - self.pole_pairs as f32).abs() > 0.25 * self.pole_pairs as f32 {
                        let mismatch = CalibrationFailure::PolePairMismatch(measured);
                        return self.finish(hw, Err(mismatch));
                    }
                    hw.disable();
                    self.goto(Phase::Decay);
                }
            }
            Phase::Decay => {
                hw.disable();
                if self.n >= periods(DECAY_S, hz) {
                    self.goto(Phase::Step);
                }
            }
            Phase::Step => {
                if self.n > 1 {
                    // This sample answers the vector applied since the previous period(s).
                    let steady = self.step_voltage / self.resistance;
                    let x = i_alpha / steady;
                    if (0.1..0.9).contains(&x) {
                        let (k, y) = (self.n as f32, libm::logf(1.0 - x));
                        let f = &mut self.fit;
                        f[0] += 1.0;
                        f[1] += k;
                        f[2] += y;
                        f[3] += k * k;
                        f[4] += k * y;
                    }
                    if x >= 0.9 || self.n >= periods(STEP_MAX_S, hz) {
                        return self.finish_inductance(hw);
                    }
                }
                let m = self.drive(hw, 0.0, self.voltage, bus);
                self.step_voltage = 0.5 * m * bus;
            }
        }
        Progress::Running(self.step_name())
    }

    /// One period of the index search: done once the encoder answers with an `angle`, failed
    /// if it answers with bad data; while it does not answer, the vector ramps up at
    /// electrical 0 and then turns forward.
    fn search_index<H: MotorHardware>(
        &mut self,
        hw: &mut H,
        angle: Result<f32, EncoderError>,
        bus: f32,
    ) -> Progress {
        let hz = self.loop_hz;
        let (ramp, sweep) = (periods(RAMP_S, hz), periods(SWEEP_S, hz));
        let electrical = if self.n <= ramp {
            0.0
        } else {
            TAU * ((self.n - ramp) as f32 / sweep as f32)
        };
        match angle {
            // An encoder that answers at once needs no search.
            Ok(_) if self.n == 0 => {
                self.goto(Phase::OffsetSettle);
                return Progress::Running(self.step_name());
            }
            Ok(_) => {
                self.goto(Phase::IndexRelease(electrical));
                return Progress::Running(self.step_name());
            }
            Err(EncoderError::BadData) => {
                return self.finish(hw, Err(CalibrationFailure::EncoderFailed));
            }
            Err(EncoderError::NoResponse) => {}
        }
        if bus < 1.0 {
            let low = CalibrationFailure::Fault(FaultCode::BusUnderVoltage);
            return self.finish(hw, Err(low));
        }
        self.n += 1;
        let (electrical, volts) = if self.n <= ramp {
            (0.0, self.voltage * (self.n as f32 / ramp as f32))
        } else {
            (TAU * ((self.n - ramp) as f32 / sweep as f32), self.voltage)
        };
        if electrical > INDEX_SEARCH_TURNS * TAU * f32::from(self.pole_pairs) {
            return self.finish(hw, Err(CalibrationFailure::EncoderFailed));
        }
        self.drive(hw, electrical, volts, bus);
        Progress::Running(self.step_name())
    }

    /// Follows the encoder's travel by each period's shortest difference.
    fn follow(&mut self, theta: f32) {
        let mut d = theta - self.previous;
        if d > PI {
            d -= TAU;
        } else if d < -PI {
            d += TAU;
        }
        self.travel += d;
        self.previous = theta;
    }

    fn finish_inductance<H: MotorHardware>(&mut self, hw: &mut H) -> Progress {
        let [n, sk, sy, skk, sky] = self.fit;
        let denominator = n * skk - sk * sk;
        let slope = if n >= 3.0 && denominator > 0.0 {
            (n * sky - sk * sy) / denominator
        } else {
            0.0
        };
        if slope.is_nan() || slope >= 0.0 {
            return self.finish(hw, Err(CalibrationFailure::InductanceUnmeasurable));
        }
        let inductance = -self.resistance / (slope * self.loop_hz);
        let direction: i8 = if self.travel > 0.0 { 1 } else { -1 };
        let p = self.pole_pairs as f32;
        // θ in the corrected direction; rest A at electrical 0, rest B at electrical 2π ≡ 0.
        let corrected = |theta: f32| {
            if direction > 0 {
                theta
            } else {
                wrap_once(-theta)
            }
        };
        let mut offsets = Circle::default();
        offsets.add(-p * corrected(self.rest_a.mean()));
        offsets.add(-p * corrected(self.rest_b.mean()));
        let result = CalibrationResult {
            current_offsets: self.offsets,
            encoder_offset: offsets.mean(),
            encoder_direction: direction,
            resistance: self.resistance,
            inductance,
        };
        self.finish(hw, Ok(result))
    }

    /// Ends the calibration early (abort): power stage off.
    pub fn abort<H: MotorHardware>(&mut self, hw: &mut H) {
        hw.disable();
        self.finished = true;
    }
}
