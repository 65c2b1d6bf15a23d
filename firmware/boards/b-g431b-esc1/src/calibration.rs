//! Encoder-offset and direction calibration: a state machine stepped once per current-loop
//! period while the joint is Stopped.
//!
//! It drives a voltage vector of fixed amplitude (open loop, no current control) and reads the
//! encoder:
//! 1. ramp the vector up at electrical angle 0 so the rotor locks to it;
//! 2. turn the vector forward until the encoder reports an absolute angle (the ABZ encoder's
//!    index pulse has passed), at most 1.5 mechanical turns;
//! 3. settle at the next whole electrical turn and note the rotor angle (rest A);
//! 4. turn [`SWEEP_TURNS`] electrical turns forward and note the angle (rest B);
//! 5. turn back to rest A's electrical angle and note the angle again (rest C).
//!
//! From B − A it tells whether the encoder counts the way the field turns (the
//! [`Outcome::Reversed`] case: flip the encoder or swap two motor leads) and checks the pole
//! pairs; from A and C (the same electrical angle approached from both sides, which cancels
//! friction) it computes the electrical angle at encoder zero, the `encoder_offset` of
//! `protocol::MotorConfig`, with the convention
//! `electrical angle = pole_pairs · mechanical angle + encoder_offset`.

use core::f32::consts::{PI, TAU};

use firmware::foc::sine_duties;
use firmware::math::sin_cos;

/// Electrical turns of the measuring sweep.
pub const SWEEP_TURNS: f32 = 2.0;

/// What the calibration needs to know about the motor and how hard to push.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CalibrationSettings {
    /// Pole pairs of the motor (from the Configure the host sent).
    pub pole_pairs: u8,
    /// Amplitude of the voltage vector as a fraction of half the bus voltage (0..1);
    /// choose it so that amplitude·Vbus/2 / R is a safe current.
    pub modulation: f32,
    /// Current-loop rate the state machine is stepped at, Hz.
    pub loop_hz: f32,
    /// Speed of the vector while turning, electrical turns per second.
    pub turns_per_second: f32,
}

impl CalibrationSettings {
    /// Settings for a motor with `pole_pairs`, resistance `resistance` Ω and a target current of
    /// `current` A at bus voltage `bus_voltage` V, stepped at `loop_hz`.
    pub fn for_motor(
        pole_pairs: u8,
        resistance: f32,
        current: f32,
        bus_voltage: f32,
        loop_hz: f32,
    ) -> Self {
        let half_bus = if bus_voltage > 1.0 {
            bus_voltage * 0.5
        } else {
            1.0
        };
        let m = current * resistance / half_bus;
        let modulation = if m.is_finite() {
            m.clamp(0.01, 0.3)
        } else {
            0.05
        };
        Self {
            pole_pairs,
            modulation,
            loop_hz,
            turns_per_second: 1.0,
        }
    }
}

/// What the calibration found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CalibrationResult {
    /// Electrical angle at encoder zero, rad in 0..TAU (`MotorConfig::encoder_offset`).
    pub encoder_offset: f32,
    /// Pole pairs implied by the sweep (should equal the configured value).
    pub measured_pole_pairs: f32,
    /// Difference between the two rest angles A and C, rad (friction / cogging indicator).
    pub hysteresis: f32,
}

/// How a calibration ended.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Outcome {
    /// Success.
    Done(CalibrationResult),
    /// The encoder counts against the field: reverse the encoder (or swap two motor leads) and
    /// run again.
    Reversed,
    /// The rotor did not follow the field (no motor, stage off, too little voltage).
    NoMotion,
    /// The sweep implies a different number of pole pairs (the measured value).
    PolePairMismatch(f32),
    /// The encoder never reported an absolute angle (no index pulse seen).
    NoIndex,
    /// The encoder failed after it had reported an absolute angle.
    EncoderFailed,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    Ramp,
    IndexSearch,
    ToTurn { target: f32 },
    Settle { next: Next },
    Sweep { target: f32, next: Next },
    Finished(Outcome),
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Next {
    RestA,
    RestB,
    RestC,
}

/// One step's command to the power stage.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VoltageVector {
    /// Electrical angle of the vector, rad.
    pub angle: f32,
    /// Amplitude, fraction of half the bus voltage.
    pub modulation: f32,
}

impl VoltageVector {
    /// Phase duties (0..1) for a sinusoidal vector (`firmware::foc::sine_duties`).
    pub fn duties(&self) -> [f32; 3] {
        sine_duties(self.angle, self.modulation)
    }
}

/// The calibration state machine.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Calibration {
    settings: CalibrationSettings,
    phase: Phase,
    /// Electrical angle of the vector, rad (unbounded).
    angle: f32,
    /// Periods spent in the current phase.
    ticks: u32,
    /// Last single-turn reading and the unwrapped mechanical angle, rad.
    last_reading: Option<f32>,
    unwrapped: f32,
    /// Accumulated rest readings (unwrapped) for averaging.
    accumulator: f32,
    samples: u32,
    rest_a: f32,
    rest_a_angle: f32,
    rest_b: f32,
    rest_c_single: f32,
    rest_a_single: f32,
    index_search_start: f32,
}

/// `x` wrapped into 0..TAU (`f32::rem_euclid` needs std).
fn wrap(x: f32) -> f32 {
    let r = x - TAU * libm::floorf(x / TAU);
    if r >= TAU {
        0.0
    } else {
        r
    }
}

const RAMP_S: f32 = 0.25;
const SETTLE_S: f32 = 0.5;
const AVERAGE_S: f32 = 0.1;

impl Calibration {
    /// A calibration that starts at electrical angle 0 with zero amplitude.
    pub fn new(settings: CalibrationSettings) -> Self {
        Self {
            settings,
            phase: Phase::Ramp,
            angle: 0.0,
            ticks: 0,
            last_reading: None,
            unwrapped: 0.0,
            accumulator: 0.0,
            samples: 0,
            rest_a: 0.0,
            rest_a_angle: 0.0,
            rest_b: 0.0,
            rest_c_single: 0.0,
            rest_a_single: 0.0,
            index_search_start: 0.0,
        }
    }

    /// The settings this calibration runs with.
    pub fn settings(&self) -> CalibrationSettings {
        self.settings
    }

    /// How the calibration ended, once it has.
    pub fn outcome(&self) -> Option<Outcome> {
        match self.phase {
            Phase::Finished(o) => Some(o),
            _ => None,
        }
    }

    fn seconds(&self, s: f32) -> u32 {
        (s * self.settings.loop_hz) as u32
    }

    fn step_angle(&self) -> f32 {
        TAU * self.settings.turns_per_second / self.settings.loop_hz
    }

    fn finish(&mut self, o: Outcome) -> Option<VoltageVector> {
        self.phase = Phase::Finished(o);
        None
    }

    /// Advances one period with this period's encoder reading (`Ok(angle)`: absolute single-turn
    /// mechanical angle, rad; `Err(())`: no absolute angle). Returns the vector to apply, or
    /// `None` once finished (power stage off).
    pub fn step(&mut self, reading: Result<f32, ()>) -> Option<VoltageVector> {
        if let Phase::Finished(_) = self.phase {
            return None;
        }
        // Unwrap the mechanical angle.
        let absolute = match reading {
            Ok(a) => {
                match self.last_reading {
                    Some(prev) => {
                        let mut d = a - prev;
                        if d > PI {
                            d -= TAU;
                        } else if d < -PI {
                            d += TAU;
                        }
                        self.unwrapped += d;
                    }
                    None => self.unwrapped = a,
                }
                self.last_reading = Some(a);
                true
            }
            Err(()) => {
                if self.last_reading.is_some() {
                    return self.finish(Outcome::EncoderFailed);
                }
                false
            }
        };
        self.ticks += 1;
        let pp = self.settings.pole_pairs.max(1) as f32;
        let m = self.settings.modulation;
        match self.phase {
            Phase::Ramp => {
                let ramp = self.seconds(RAMP_S).max(1);
                let k = self.ticks as f32 / ramp as f32;
                let k = if k > 1.0 { 1.0 } else { k };
                if self.ticks >= ramp {
                    self.phase = Phase::IndexSearch;
                    self.index_search_start = self.angle;
                    self.ticks = 0;
                }
                return Some(VoltageVector {
                    angle: self.angle,
                    modulation: m * k,
                });
            }
            Phase::IndexSearch => {
                if absolute {
                    let target = libm::floorf(self.angle / TAU + 1.0) * TAU;
                    self.phase = Phase::ToTurn { target };
                    self.ticks = 0;
                } else if self.angle - self.index_search_start > 1.5 * pp * TAU {
                    return self.finish(Outcome::NoIndex);
                } else {
                    self.angle += self.step_angle();
                }
            }
            Phase::ToTurn { target } => {
                let next = self.angle + self.step_angle();
                self.angle = if next > target { target } else { next };
                if self.angle >= target {
                    self.phase = Phase::Settle { next: Next::RestA };
                    self.ticks = 0;
                }
            }
            Phase::Settle { next } => {
                let settle = self.seconds(SETTLE_S);
                let average = self.seconds(AVERAGE_S).max(1);
                if self.ticks == settle {
                    self.accumulator = 0.0;
                    self.samples = 0;
                }
                if self.ticks > settle {
                    self.accumulator += self.unwrapped;
                    self.samples += 1;
                }
                if self.ticks >= settle + average {
                    let rest = self.accumulator / self.samples.max(1) as f32;
                    let single = wrap(rest);
                    self.ticks = 0;
                    match next {
                        Next::RestA => {
                            self.rest_a = rest;
                            self.rest_a_angle = self.angle;
                            self.rest_a_single = single;
                            let target = self.angle + SWEEP_TURNS * TAU;
                            self.phase = Phase::Sweep {
                                target,
                                next: Next::RestB,
                            };
                        }
                        Next::RestB => {
                            self.rest_b = rest;
                            let target = self.rest_a_angle;
                            self.phase = Phase::Sweep {
                                target,
                                next: Next::RestC,
                            };
                        }
                        Next::RestC => {
                            self.rest_c_single = single;
                            let o = self.evaluate(pp);
                            return self.finish(o);
                        }
                    }
                }
            }
            Phase::Sweep { target, next } => {
                let step = self.step_angle();
                // Plain comparisons: f32::min/max are libm calls on thumbv7em.
                if target > self.angle {
                    let next = self.angle + step;
                    self.angle = if next > target { target } else { next };
                } else {
                    let next = self.angle - step;
                    self.angle = if next < target { target } else { next };
                }
                if self.angle == target {
                    self.phase = Phase::Settle { next };
                    self.ticks = 0;
                }
            }
            Phase::Finished(_) => return None,
        }
        Some(VoltageVector {
            angle: self.angle,
            modulation: m,
        })
    }

    fn evaluate(&self, pp: f32) -> Outcome {
        let moved = self.rest_b - self.rest_a;
        let expected = SWEEP_TURNS * TAU / pp;
        if moved.abs() < 0.5 * expected {
            return Outcome::NoMotion;
        }
        let measured_pp = SWEEP_TURNS * TAU / moved.abs();
        if (measured_pp - pp).abs() > 0.25 * pp {
            return Outcome::PolePairMismatch(measured_pp);
        }
        if moved < 0.0 {
            return Outcome::Reversed;
        }
        // At both rests the field is at a whole electrical turn (electrical angle ≡ 0), so
        // 0 ≡ pp·θ + offset. Average the two offsets on the circle.
        let off_a = wrap(-pp * self.rest_a_single);
        let off_c = wrap(-pp * self.rest_c_single);
        let ((sin_a, cos_a), (sin_c, cos_c)) = (sin_cos(off_a), sin_cos(off_c));
        let (s, c) = (sin_a + sin_c, cos_a + cos_c);
        let offset = wrap(libm::atan2f(s, c));
        let mut hysteresis = self.rest_c_single - self.rest_a_single;
        if hysteresis > PI {
            hysteresis -= TAU;
        } else if hysteresis < -PI {
            hysteresis += TAU;
        }
        Outcome::Done(CalibrationResult {
            encoder_offset: offset,
            measured_pole_pairs: measured_pp,
            hysteresis,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An ideal rotor that follows the field: θ_mech = direction·(θ_e − offset)/pp, plus a
    /// friction lag that opposes the last motion; the encoder reports an absolute angle once
    /// the rotor has crossed its index at mechanical angle `index`.
    struct Rotor {
        pp: f32,
        direction: f32,
        lag: f32,
        start: f32,
        index: f32,
        first_turn: Option<f32>,
        seen_index: bool,
        last_e: f32,
        last_sign: f32,
        start_e: Option<f32>,
    }

    impl Rotor {
        fn read(&mut self, v: Option<VoltageVector>) -> Result<f32, ()> {
            let e = v.map(|v| v.angle).unwrap_or(self.last_e);
            let base = *self.start_e.get_or_insert(e);
            if e > self.last_e {
                self.last_sign = 1.0;
            } else if e < self.last_e {
                self.last_sign = -1.0;
            }
            self.last_e = e;
            let theta =
                self.start + self.direction * ((e - base) / self.pp) - self.last_sign * self.lag;
            let turn = ((theta - self.index) / TAU).floor();
            match self.first_turn {
                None => self.first_turn = Some(turn),
                Some(t) if t != turn => self.seen_index = true,
                _ => {}
            }
            if self.seen_index {
                Ok((theta - self.index).rem_euclid(TAU))
            } else {
                Err(())
            }
        }
    }

    fn run(pp_motor: f32, pp_configured: u8, direction: f32, offset: f32, lag: f32) -> Outcome {
        let settings = CalibrationSettings {
            pole_pairs: pp_configured,
            modulation: 0.1,
            loop_hz: 2_000.0,
            turns_per_second: 2.0,
        };
        // Power-on alignment: the rotor locks to electrical angle 0, i.e. θ_e = pp·θ + offset
        // ≡ 0 ⇒ θ = −offset/pp (relative to the index at 0), for an encoder that counts along
        // the field.
        let start = if direction > 0.0 {
            -offset / pp_motor
        } else {
            offset / pp_motor
        };
        let mut rotor = Rotor {
            pp: pp_motor,
            direction,
            lag,
            start,
            index: 0.0,
            first_turn: None,
            seen_index: false,
            last_e: 0.0,
            last_sign: 1.0,
            start_e: None,
        };
        let mut cal = Calibration::new(settings);
        let mut v = None;
        for _ in 0..2_000_000 {
            let reading = rotor.read(v);
            v = cal.step(reading);
            if let Some(o) = cal.outcome() {
                return o;
            }
        }
        panic!("calibration did not finish");
    }

    #[test]
    fn finds_the_offset_of_an_aligned_rotor() {
        for offset in [0.3_f32, 2.0, 4.5, 6.0] {
            let o = run(7.0, 7, 1.0, offset, 0.0);
            match o {
                Outcome::Done(r) => {
                    let mut err = r.encoder_offset - offset;
                    err = (err + PI).rem_euclid(TAU) - PI;
                    println!(
                        "true {offset} → found {} (err {err} rad, pp {})",
                        r.encoder_offset, r.measured_pole_pairs
                    );
                    assert!(err.abs() < 0.01, "offset error {err}");
                    assert!((r.measured_pole_pairs - 7.0).abs() < 0.05);
                }
                other => panic!("{other:?}"),
            }
        }
    }

    #[test]
    fn friction_lag_cancels_between_the_two_rests() {
        let o = run(7.0, 7, 1.0, 1.0, 0.01);
        match o {
            Outcome::Done(r) => {
                let err = ((r.encoder_offset - 1.0) + PI).rem_euclid(TAU) - PI;
                println!(
                    "lag 0.01 rad mech → offset err {err} rad el, hysteresis {}",
                    r.hysteresis
                );
                assert!(err.abs() < 0.02);
                assert!(r.hysteresis.abs() > 0.015);
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn detects_a_reversed_encoder_and_a_wrong_pole_count() {
        let o = run(7.0, 7, -1.0, 1.0, 0.0);
        println!("reversed → {o:?}");
        assert_eq!(o, Outcome::Reversed);
        let o = run(11.0, 7, 1.0, 1.0, 0.0);
        println!("11 pp motor configured as 7 → {o:?}");
        assert!(matches!(o, Outcome::PolePairMismatch(p) if (p - 11.0).abs() < 0.1));
    }

    #[test]
    fn a_rotor_that_does_not_move_is_reported() {
        let settings = CalibrationSettings {
            pole_pairs: 7,
            modulation: 0.1,
            loop_hz: 2_000.0,
            turns_per_second: 2.0,
        };
        let mut cal = Calibration::new(settings);
        let mut outcome = None;
        for _ in 0..1_000_000 {
            let _ = cal.step(Ok(1.0));
            if let Some(o) = cal.outcome() {
                outcome = Some(o);
                break;
            }
        }
        println!("stuck rotor → {outcome:?}");
        assert_eq!(outcome, Some(Outcome::NoMotion));
        let mut cal = Calibration::new(settings);
        for _ in 0..1_000_000 {
            let _ = cal.step(Err(()));
            if cal.outcome().is_some() {
                break;
            }
        }
        println!("no index → {:?}", cal.outcome());
        assert_eq!(cal.outcome(), Some(Outcome::NoIndex));
    }
}
