//! The PMSM's electrical part in the stationary αβ frame, integrated exactly.
//!
//! With Ld = Lq = L the star-connected winding is two decoupled first-order circuits in αβ
//! (amplitude-invariant Clarke transform):
//!
//! `v_αβ = R·i_αβ + L·di_αβ/dt + e_αβ`, with back-EMF `e_αβ = ω_e·λ·(−sin θe, cos θe)`,
//!
//! where `v_αβ` is the Clarke transform of the terminal voltages (it drops the common mode,
//! which a floating neutral cannot pass). Over a sub-step of length h with v and e held, the
//! solution is exact: `i ← i_ss + (i − i_ss)·e^(−R·h/L)`, `i_ss = (v − e)/R`, so any sub-step
//! is stable, however short L/R. With one phase open its current is zero and the current
//! lies on the axis perpendicular to that phase, along which the same equation holds; with two
//! or three open no current flows. Torque on the rotor is `1.5·p·λ·iq`.

use crate::inverter::Leg;

const SQRT3_2: f32 = 0.866_025_4;
const INV_SQRT3: f32 = 0.577_350_26;

/// Unit vector of each phase axis in αβ: `i_k = u_k · i_αβ`.
const PHASE_AXIS: [[f32; 2]; 3] = [[1.0, 0.0], [-0.5, SQRT3_2], [-0.5, -SQRT3_2]];
/// Unit vector perpendicular to each phase axis: where the current lies if that phase is open.
const PERPENDICULAR: [[f32; 2]; 3] = [[0.0, 1.0], [SQRT3_2, 0.5], [SQRT3_2, -0.5]];

/// Amplitude-invariant Clarke transform of three phase quantities (common mode dropped).
pub fn clarke(abc: [f32; 3]) -> [f32; 2] {
    [
        (2.0 * abc[0] - abc[1] - abc[2]) * (1.0 / 3.0),
        (abc[1] - abc[2]) * INV_SQRT3,
    ]
}

/// Inverse Clarke: the three phase quantities of an αβ vector (they sum to zero).
pub fn inverse_clarke(ab: [f32; 2]) -> [f32; 3] {
    [
        ab[0],
        -0.5 * ab[0] + SQRT3_2 * ab[1],
        -0.5 * ab[0] - SQRT3_2 * ab[1],
    ]
}

/// Rotates αβ into dq at electrical angle θe given as `(sin θe, cos θe)`.
pub fn park(ab: [f32; 2], sin: f32, cos: f32) -> [f32; 2] {
    [cos * ab[0] + sin * ab[1], -sin * ab[0] + cos * ab[1]]
}

/// Rotates dq back into αβ at electrical angle θe given as `(sin θe, cos θe)`.
pub fn inverse_park(dq: [f32; 2], sin: f32, cos: f32) -> [f32; 2] {
    [cos * dq[0] - sin * dq[1], sin * dq[0] + cos * dq[1]]
}

fn dot(a: [f32; 2], b: [f32; 2]) -> f32 {
    a[0] * b[0] + a[1] * b[1]
}

fn scale(a: [f32; 2], s: f32) -> [f32; 2] {
    [a[0] * s, a[1] * s]
}

/// Constants of the exact discretisation for one sub-step length.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Discretisation {
    /// Sub-step length h, s.
    pub h: f32,
    /// Winding inductance L, H.
    pub inductance: f32,
    /// e^(−R·h/L): how much of the current's deviation from steady state survives one sub-step.
    pub decay: f32,
    /// `(1 − decay)·L/(R·h)`: the deviation's average over the sub-step, as a fraction of its start.
    pub mean_fraction: f32,
}

impl Discretisation {
    /// The constants for resistance `r`, Ω, inductance `l`, H and sub-step `h`, s (all > 0).
    pub fn new(r: f32, l: f32, h: f32) -> Self {
        let x = r * h / l;
        let decay = libm::expf(-x);
        // (1 − e^−x)/x, with its series near 0 where the division loses precision.
        let mean_fraction = if x < 1e-4 {
            1.0 - 0.5 * x
        } else {
            -libm::expm1f(-x) / x
        };
        Self {
            h,
            inductance: l,
            decay,
            mean_fraction,
        }
    }
}

/// What one sub-step did, for torque and energy bookkeeping.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SubstepOutcome {
    /// Length of the sub-step, s.
    pub duration: f32,
    /// Mean αβ current over the sub-step, A.
    pub mean_current: [f32; 2],
    /// Energy drawn from the bus, J (negative = returned).
    pub bus_energy: f32,
    /// Energy dissipated in the winding resistance, J.
    pub copper_loss: f32,
    /// Energy converted to mechanical work on the rotor, J (= ∫ e·i).
    pub converted: f32,
    /// Magnetic energy dropped because a current was cut off at once (a phase opened), J.
    pub cut_off: f32,
}

/// The winding currents.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PmsmElectrical {
    /// αβ current (amplitude-invariant), A.
    pub current: [f32; 2],
}

impl PmsmElectrical {
    /// The three phase currents, A (positive into the motor).
    pub fn phase_currents(&self) -> [f32; 3] {
        inverse_clarke(self.current)
    }

    /// Magnetic energy stored in the windings, `(L/2)·Σ i_k² = 0.75·L·|i_αβ|²`, J.
    pub fn magnetic_energy(&self, inductance: f32) -> f32 {
        0.75 * inductance * dot(self.current, self.current)
    }

    /// Advances one sub-step with the given legs, bus voltage `bus` (V), back-EMF `emf`
    /// (αβ, V, held over the sub-step) and resistance `r` (Ω).
    pub fn substep(
        &mut self,
        legs: &[Leg; 3],
        bus: f32,
        emf: [f32; 2],
        r: f32,
        d: &Discretisation,
    ) -> SubstepOutcome {
        let mut terminal = [0.0f32; 3];
        let mut open_count = 0;
        let mut open_phase = 0;
        for (k, leg) in legs.iter().enumerate() {
            match leg.voltage(bus) {
                Some(v) => terminal[k] = v,
                None => {
                    open_count += 1;
                    open_phase = k;
                }
            }
        }
        let v = clarke(terminal);
        if open_count == 0 {
            return self.substep_connected(v, emf, r, d);
        }
        let mut start = self.current;
        let mut cut_off = 0.0;
        if open_count == 1 {
            // Whatever flowed in the opened phase stops at once.
            let along = dot(PHASE_AXIS[open_phase], start);
            cut_off = 0.75 * d.inductance * along * along;
            start = scale(
                PERPENDICULAR[open_phase],
                dot(PERPENDICULAR[open_phase], start),
            );
        } else if open_count > 1 {
            cut_off = 0.75 * d.inductance * dot(start, start);
            start = [0.0; 2];
        }
        let (end, mean) = match open_count {
            1 => {
                // The open terminal's voltage does not enter `w·v` (see the module docs).
                let w = PERPENDICULAR[open_phase];
                let ss = (dot(w, v) - dot(w, emf)) / r;
                let dev = dot(w, start) - ss;
                (
                    scale(w, ss + dev * d.decay),
                    scale(w, ss + dev * d.mean_fraction),
                )
            }
            _ => ([0.0; 2], [0.0; 2]),
        };
        self.current = end;
        let mean_square = (dot(start, start) + dot(start, end) + dot(end, end)) * (1.0 / 3.0);
        SubstepOutcome {
            duration: d.h,
            mean_current: mean,
            bus_energy: 1.5 * dot(v, mean) * d.h,
            copper_loss: 1.5 * r * mean_square * d.h,
            converted: 1.5 * dot(emf, mean) * d.h,
            cut_off,
        }
    }

    /// Advances one sub-step with all three phases connected to terminal voltages whose
    /// Clarke transform is `v` (αβ, V), back-EMF `emf` (αβ, V, held over the sub-step) and
    /// resistance `r` (Ω). The same as [`PmsmElectrical::substep`] with no open leg. (The
    /// emulation solves connected periods whole, [`crate::period`]; sub-stepping with this
    /// is what it did before, and what the tests compare that with.)
    #[inline]
    pub fn substep_connected(
        &mut self,
        v: [f32; 2],
        emf: [f32; 2],
        r: f32,
        d: &Discretisation,
    ) -> SubstepOutcome {
        let start = self.current;
        let ss = [(v[0] - emf[0]) / r, (v[1] - emf[1]) / r];
        let dev = [start[0] - ss[0], start[1] - ss[1]];
        let end = [ss[0] + dev[0] * d.decay, ss[1] + dev[1] * d.decay];
        let mean = [
            ss[0] + dev[0] * d.mean_fraction,
            ss[1] + dev[1] * d.mean_fraction,
        ];
        self.current = end;
        let mean_square = (dot(start, start) + dot(start, end) + dot(end, end)) * (1.0 / 3.0);
        SubstepOutcome {
            duration: d.h,
            mean_current: mean,
            bus_energy: 1.5 * dot(v, mean) * d.h,
            copper_loss: 1.5 * r * mean_square * d.h,
            converted: 1.5 * dot(emf, mean) * d.h,
            cut_off: 0.0,
        }
    }

    /// For a sub-step with the switches off that went from `start` to the present current:
    /// the earliest fraction `0..1` of the sub-step at which a diode leg's current (linearly
    /// interpolated) would have reversed, with that phase's index; `None` if none did.
    pub fn diode_reversal(&self, legs: &[Leg; 3], start: [f32; 2]) -> Option<(f32, usize)> {
        let mut earliest: Option<(f32, usize)> = None;
        for (k, leg) in legs.iter().enumerate() {
            let (i0, i1) = (dot(PHASE_AXIS[k], start), dot(PHASE_AXIS[k], self.current));
            let reversed = match leg {
                Leg::LowDiode => i1 < 0.0,
                Leg::HighDiode => i1 > 0.0,
                _ => false,
            };
            if reversed {
                let span = i0 - i1;
                let f = if span != 0.0 {
                    (i0 / span).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                if earliest.is_none_or(|(g, _)| f < g) {
                    earliest = Some((f, k));
                }
            }
        }
        earliest
    }

    /// Opens the phases marked in `open` at once: one open phase loses its current, two or
    /// three stop all current. Returns the magnetic energy this drops, J.
    pub fn open_phases(&mut self, open: [bool; 3], inductance: f32) -> f32 {
        match open.iter().filter(|&&o| o).count() {
            0 => 0.0,
            1 => {
                let phase = open.iter().position(|&o| o).unwrap_or(0);
                self.cut_phase(phase, inductance)
            }
            _ => {
                let dropped = self.magnetic_energy(inductance);
                self.current = [0.0; 2];
                dropped
            }
        }
    }

    /// Sets phase `phase`'s current to zero (its diode stopped conducting); returns the
    /// magnetic energy this drops, J.
    pub fn cut_phase(&mut self, phase: usize, inductance: f32) -> f32 {
        let Some(&axis) = PHASE_AXIS.get(phase) else {
            return 0.0;
        };
        let along = dot(axis, self.current);
        self.current = scale(
            PERPENDICULAR[phase],
            dot(PERPENDICULAR[phase], self.current),
        );
        0.75 * inductance * along * along
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clarke_round_trips_balanced_quantities() {
        let abc = [1.0, -0.3, -0.7];
        let back = inverse_clarke(clarke(abc));
        for k in 0..3 {
            assert!((back[k] - abc[k]).abs() < 1e-6, "{back:?}");
        }
        // The common mode vanishes.
        assert_eq!(clarke([5.0, 5.0, 5.0]), [0.0, 0.0]);
    }

    #[test]
    fn park_round_trips() {
        let (s, c) = libm::sincosf(0.7);
        let dq = park(inverse_park([0.3, -1.2], s, c), s, c);
        assert!(
            (dq[0] - 0.3).abs() < 1e-6 && (dq[1] + 1.2).abs() < 1e-6,
            "{dq:?}"
        );
    }

    #[test]
    fn an_open_phase_carries_no_current() {
        let d = Discretisation::new(0.5, 0.3e-3, 10e-6);
        let mut m = PmsmElectrical::default();
        let legs = [Leg::Switched(24.0), Leg::Open, Leg::Switched(0.0)];
        for _ in 0..200 {
            m.substep(&legs, 24.0, [0.0; 2], 0.5, &d);
        }
        let i = m.phase_currents();
        assert!(i[1].abs() < 1e-5, "{i:?}");
        // a → c through 2R: 24 V / 1 Ω at steady state; 2 ms ≈ 3.3 τ.
        assert!(
            i[0] > 20.0 && i[0] < 24.0 && (i[0] + i[2]).abs() < 1e-4,
            "{i:?}"
        );
    }
}
