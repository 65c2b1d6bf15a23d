//! Fault injection: a schedule of faults, each with a start time and a duration.

use firmware::hardware::EncoderError;
use heapless::Vec;

use crate::noise::NoiseSource;

/// Most faults one [`FaultPlan`] holds.
pub const MAX_FAULTS: usize = 16;

/// What goes wrong while a fault is active.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FaultKind {
    /// Each PWM period the encoder fails with `error` with this probability (1.0 = total loss;
    /// draws come from the simulation's seeded fault stream).
    EncoderDropout {
        /// Chance per period that a read fails, 0..=1.
        probability: f32,
        /// The error the read returns.
        error: EncoderError,
    },
    /// The encoder keeps answering with the last value it read before the fault.
    EncoderStuck,
    /// Phase `phase` (0 = a, 1 = b, 2 = c) is disconnected: its current is 0 whatever the
    /// inverter does.
    OpenPhase {
        /// Phase index 0..=2.
        phase: u8,
    },
    /// Phase `phase`'s leg is shorted to ground: while the stage drives, the leg carries
    /// `current` A through that phase's current sensor on top of the winding current (the
    /// winding current, and so the torque, is unchanged). The gate driver reports a fault
    /// while `current` ≥ the gate trip current.
    PhaseShort {
        /// Phase index 0..=2.
        phase: u8,
        /// Short current seen by the phase's sensor, A.
        current: f32,
    },
    /// The DC bus is off nominal by `volts` V (negative = sag, positive = over-voltage); the
    /// inverter and the bus measurement both see it.
    BusOffset {
        /// Change of the bus voltage, V.
        volts: f32,
    },
    /// Phase `phase`'s current sensor keeps reporting its last reading before the fault.
    CurrentSensorStuck {
        /// Phase index 0..=2.
        phase: u8,
    },
    /// The gate driver's fault output is asserted (the power stage itself keeps working).
    GateDriverFault,
}

/// One fault and when it is active: from `start` (inclusive) for `duration`, s of simulation time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScheduledFault {
    /// What goes wrong.
    pub kind: FaultKind,
    /// Simulation time the fault starts, s.
    pub start: f64,
    /// How long it lasts, s (`f64::INFINITY` for a permanent fault).
    pub duration: f64,
}

impl ScheduledFault {
    /// Whether the fault is active at simulation time `t`, s.
    pub fn is_active(&self, t: f64) -> bool {
        t >= self.start && t - self.start < self.duration
    }
}

/// The plan already holds [`MAX_FAULTS`] faults.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FaultPlanFull;

impl core::fmt::Display for FaultPlanFull {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "the fault plan already holds {MAX_FAULTS} faults")
    }
}

impl core::error::Error for FaultPlanFull {}

/// A schedule of faults (at most [`MAX_FAULTS`]). Faults may overlap.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FaultPlan {
    faults: Vec<ScheduledFault, MAX_FAULTS>,
}

/// Settings for [`FaultPlan::random`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RandomFaults {
    /// How many faults (at most [`MAX_FAULTS`]).
    pub count: usize,
    /// Faults start uniformly in `[0, horizon)`, s.
    pub horizon: f64,
    /// Shortest fault, s.
    pub min_duration: f64,
    /// Longest fault, s.
    pub max_duration: f64,
}

impl FaultPlan {
    /// An empty plan: nothing goes wrong.
    pub const fn new() -> Self {
        Self { faults: Vec::new() }
    }

    /// Adds `kind`, active from `start` for `duration` (both s).
    pub fn push(
        &mut self,
        kind: FaultKind,
        start: f64,
        duration: f64,
    ) -> Result<(), FaultPlanFull> {
        self.faults
            .push(ScheduledFault {
                kind,
                start,
                duration,
            })
            .map_err(|_| FaultPlanFull)
    }

    /// Builder form of [`FaultPlan::push`]; a fault that does not fit is dropped.
    pub fn with(mut self, kind: FaultKind, start: f64, duration: f64) -> Self {
        let _ = self.push(kind, start, duration);
        self
    }

    /// A random plan drawn from `seed`: `spec.count` faults of random kinds, phases and
    /// magnitudes (dropout probability 0.2–1, short current 20–80 A, bus offset ±3–12 V),
    /// random starts and durations. Same seed ⇒ same plan.
    pub fn random(seed: u64, spec: &RandomFaults) -> Self {
        let mut rng = NoiseSource::new(seed, 0xFA17);
        let mut plan = Self::new();
        let (dmin, dmax) = if spec.min_duration <= spec.max_duration {
            (spec.min_duration, spec.max_duration)
        } else {
            (spec.max_duration, spec.min_duration)
        };
        for _ in 0..spec.count.min(MAX_FAULTS) {
            let phase = rng.below(3) as u8;
            let kind = match rng.below(7) {
                0 => FaultKind::EncoderDropout {
                    probability: rng.uniform_in(0.2, 1.0),
                    error: if rng.below(2) == 0 {
                        EncoderError::NoResponse
                    } else {
                        EncoderError::BadData
                    },
                },
                1 => FaultKind::EncoderStuck,
                2 => FaultKind::OpenPhase { phase },
                3 => FaultKind::PhaseShort {
                    phase,
                    current: rng.uniform_in(20.0, 80.0),
                },
                4 => {
                    let magnitude = rng.uniform_in(3.0, 12.0);
                    let sign = if rng.below(2) == 0 { -1.0 } else { 1.0 };
                    FaultKind::BusOffset {
                        volts: sign * magnitude,
                    }
                }
                5 => FaultKind::CurrentSensorStuck { phase },
                _ => FaultKind::GateDriverFault,
            };
            let start = spec.horizon * rng.uniform() as f64;
            let duration = dmin + (dmax - dmin) * rng.uniform() as f64;
            let _ = plan.push(kind, start, duration);
        }
        plan
    }

    /// The scheduled faults, in the order they were added.
    pub fn faults(&self) -> &[ScheduledFault] {
        &self.faults
    }

    /// What is wrong at simulation time `t`, s: every active fault combined.
    pub fn active_at(&self, t: f64) -> ActiveFaults {
        if self.faults.is_empty() {
            return ActiveFaults::NONE;
        }
        let mut a = ActiveFaults::NONE;
        for f in self.faults.iter().filter(|f| f.is_active(t)) {
            match f.kind {
                FaultKind::EncoderDropout { probability, error } => {
                    if probability >= a.encoder_dropout_probability {
                        a.encoder_dropout_probability = probability;
                        a.encoder_error = error;
                    }
                }
                FaultKind::EncoderStuck => a.encoder_stuck = true,
                FaultKind::OpenPhase { phase } => {
                    if let Some(p) = a.open_phase.get_mut(phase as usize) {
                        *p = true;
                    }
                }
                FaultKind::PhaseShort { phase, current } => {
                    if let Some(p) = a.short_current.get_mut(phase as usize) {
                        *p += current;
                    }
                }
                FaultKind::BusOffset { volts } => a.bus_offset += volts,
                FaultKind::CurrentSensorStuck { phase } => {
                    if let Some(p) = a.current_sensor_stuck.get_mut(phase as usize) {
                        *p = true;
                    }
                }
                FaultKind::GateDriverFault => a.gate_driver_fault = true,
            }
        }
        a
    }
}

/// Every fault active at one instant, combined (see [`FaultPlan::active_at`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActiveFaults {
    /// Chance per period that an encoder read fails, 0..=1 (the largest active one).
    pub encoder_dropout_probability: f32,
    /// The error a failed encoder read returns.
    pub encoder_error: EncoderError,
    /// The encoder is frozen.
    pub encoder_stuck: bool,
    /// Per phase: disconnected.
    pub open_phase: [bool; 3],
    /// Per phase: short-to-ground current while driving, A (summed over active shorts).
    pub short_current: [f32; 3],
    /// Bus voltage change, V (summed).
    pub bus_offset: f32,
    /// Per phase: current sensor frozen.
    pub current_sensor_stuck: [bool; 3],
    /// Gate driver fault output asserted.
    pub gate_driver_fault: bool,
}

impl ActiveFaults {
    /// Nothing wrong.
    pub const NONE: Self = Self {
        encoder_dropout_probability: 0.0,
        encoder_error: EncoderError::NoResponse,
        encoder_stuck: false,
        open_phase: [false; 3],
        short_current: [0.0; 3],
        bus_offset: 0.0,
        current_sensor_stuck: [false; 3],
        gate_driver_fault: false,
    };
}

impl Default for ActiveFaults {
    fn default() -> Self {
        Self::NONE
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn windows_are_half_open() {
        let f = ScheduledFault {
            kind: FaultKind::EncoderStuck,
            start: 1.0,
            duration: 0.5,
        };
        assert!(!f.is_active(0.999));
        assert!(f.is_active(1.0));
        assert!(f.is_active(1.499));
        assert!(!f.is_active(1.5));
    }

    #[test]
    fn random_plans_are_reproducible_per_seed() {
        let spec = RandomFaults {
            count: 8,
            horizon: 10.0,
            min_duration: 0.01,
            max_duration: 1.0,
        };
        let a = FaultPlan::random(3, &spec);
        let b = FaultPlan::random(3, &spec);
        let c = FaultPlan::random(4, &spec);
        assert_eq!(a, b);
        assert_ne!(a, c);
        assert_eq!(a.faults().len(), 8);
        for f in a.faults() {
            assert!((0.0..10.0).contains(&f.start), "start {}", f.start);
            assert!(
                (0.01..=1.0).contains(&f.duration),
                "duration {}",
                f.duration
            );
        }
    }

    #[test]
    fn the_plan_is_bounded() {
        let mut p = FaultPlan::new();
        for i in 0..MAX_FAULTS {
            assert_eq!(p.push(FaultKind::GateDriverFault, i as f64, 1.0), Ok(()));
        }
        assert_eq!(
            p.push(FaultKind::GateDriverFault, 0.0, 1.0),
            Err(FaultPlanFull)
        );
    }

    #[test]
    fn active_faults_combine() {
        let p = FaultPlan::new()
            .with(FaultKind::BusOffset { volts: -4.0 }, 0.0, 1.0)
            .with(FaultKind::BusOffset { volts: -2.0 }, 0.5, 1.0)
            .with(FaultKind::OpenPhase { phase: 2 }, 0.5, 1.0);
        let a = p.active_at(0.7);
        assert_eq!(a.bus_offset, -6.0);
        assert_eq!(a.open_phase, [false, false, true]);
        assert_eq!(p.active_at(0.2).open_phase, [false; 3]);
    }
}
