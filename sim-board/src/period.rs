//! One whole PWM period of the windings with every phase connected, solved exactly.
//!
//! Driving or braking with all three phases connected, the averaged terminal voltages hold
//! over the period, and the rotor turns at a constant electrical speed ω (the emulation holds
//! the joint speed over a step). In complex αβ notation (`z = iα + j·iβ`) the winding obeys
//!
//! `L·dz/dt = v − R·z − e(t)`, with back-EMF `e(t) = j·ω·λ·e^(jθ(t))`, `θ(t) = θ0 + ω·t`,
//!
//! a linear ODE with constant and rotating forcing whose solution is, with `a = R/L`,
//!
//! `z(t) = A + P·e^(jθ(t)) + D·e^(−a·t)`, `A = v/R`, `P = −j·ω·λ/(R + j·ω·L)`,
//! `D = z(0) − A − P·e^(jθ0)`.
//!
//! `P` is the steady dq current the back-EMF alone drives through the shorted winding. The
//! end current, the mean αβ and dq currents and the mean of `|z|²` over the period follow in
//! closed form from a few constants of (h, R, L, λ, ω) ([`ConnectedPeriod`]), so one period
//! costs one evaluation instead of several held-back-EMF sub-steps, and is exact for any
//! speed (the sub-steps' error grows with (ω·h)²). The torque is `1.5·p·λ·mean(iq)`, the
//! converted power `1.5·ω·λ·iq` (= `1.5·e·i`), the bus power `1.5·v·i`, the copper loss
//! `1.5·R·|z|²` (amplitude-invariant Clarke: instantaneous power is `1.5` times the αβ dot
//! product).

use crate::pmsm::PmsmElectrical;

/// A complex number `re + j·im` as `[re, im]`.
type Complex = [f32; 2];

#[inline(always)]
fn mul(a: Complex, b: Complex) -> Complex {
    [a[0] * b[0] - a[1] * b[1], a[0] * b[1] + a[1] * b[0]]
}

#[inline(always)]
fn conj(a: Complex) -> Complex {
    [a[0], -a[1]]
}

#[inline(always)]
fn add(a: Complex, b: Complex) -> Complex {
    [a[0] + b[0], a[1] + b[1]]
}

#[inline(always)]
fn sub(a: Complex, b: Complex) -> Complex {
    [a[0] - b[0], a[1] - b[1]]
}

#[inline(always)]
fn scale(a: Complex, s: f32) -> Complex {
    [a[0] * s, a[1] * s]
}

/// `Re(a·conj(b))`, the αβ dot product.
#[inline(always)]
fn dot(a: Complex, b: Complex) -> f32 {
    a[0] * b[0] + a[1] * b[1]
}

/// `sin(x)/x`, with its series where the division loses precision.
fn sinc(x: f64) -> f64 {
    if x.abs() < 1e-4 {
        1.0 - x * x / 6.0
    } else {
        libm::sin(x) / x
    }
}

/// `(1 − e^(−y))/y` for `y ≥ 0`, with its series near 0.
fn mean_of_decay(y: f64) -> f64 {
    if y < 1e-8 {
        1.0 - 0.5 * y
    } else {
        -libm::expm1(-y) / y
    }
}

/// Constants of the exact solution over one period of length `h` with every phase
/// connected, for one winding (R, L, λ) and one electrical speed ω (see the module docs).
/// Computed in f64 and stored in f32; [`ConnectedPeriod::step`] is about 60 f32 operations.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ConnectedPeriod {
    /// Period length h, s.
    pub h: f32,
    /// Electrical speed ω, rad/s.
    pub omega: f32,
    /// Winding resistance R, Ω.
    resistance: f32,
    /// Permanent-magnet flux linkage λ, V·s/rad.
    flux_linkage: f32,
    /// 1/R, S.
    conductance: f32,
    /// `e^(−a·h)`.
    decay: f32,
    /// `(1 − e^(−a·h))/(a·h)`: the mean of `e^(−a·t)` over the period.
    mean_decay: f32,
    /// `(1 − e^(−2a·h))/(2a·h)`: the mean of `e^(−2a·t)`.
    mean_decay_squared: f32,
    /// `e^(jωh)`: the rotation over the period.
    rotation: Complex,
    /// Mean of `e^(jωt)` over the period.
    mean_rotation: Complex,
    /// Mean of `e^(−(a + jω)·t)` over the period.
    mean_decaying_counter_rotation: Complex,
    /// `P = −jωλ/(R + jωL)`, A.
    emf_current: Complex,
}

/// What one exactly solved period did, for torque and energy bookkeeping.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PeriodOutcome {
    /// Length of the period, s.
    pub duration: f32,
    /// Mean `[id, iq]` over the period in the rotor's (turning) dq frame, A.
    pub mean_dq: [f32; 2],
    /// Energy drawn from the bus, J (negative = returned).
    pub bus_energy: f32,
    /// Energy dissipated in the winding resistance, J.
    pub copper_loss: f32,
    /// Energy converted to mechanical work on the rotor, J (= 1.5·∫ e·i dt).
    pub converted: f32,
}

impl ConnectedPeriod {
    /// The constants for resistance `r` (Ω), inductance `l` (H), flux linkage `lambda`
    /// (V·s/rad), period `h` (s) and electrical speed `omega` (rad/s); `r`, `l`, `h` > 0.
    pub fn new(r: f32, l: f32, lambda: f32, h: f32, omega: f32) -> Self {
        let (r64, l64, lambda64, h64, w) = (
            f64::from(r),
            f64::from(l),
            f64::from(lambda),
            f64::from(h),
            f64::from(omega),
        );
        let y = r64 * h64 / l64;
        let decay = libm::exp(-y);
        let expm = -libm::expm1(-y); // 1 − e^(−y), without cancellation
                                     // Half the turn over the period: every rotation term from one sincos, no cancellation.
        let x = w * h64;
        let (sh, ch) = libm::sincos(0.5 * x);
        let one_minus_cos = 2.0 * sh * sh;
        let sin_full = 2.0 * sh * ch;
        let half_sinc = sinc(0.5 * x);
        // mean e^(jωt) = sinc(x/2)·e^(jx/2)
        let mean_rotation = [(half_sinc * ch) as f32, (half_sinc * sh) as f32];
        // mean e^(−(a+jω)t) = (1 − e^(−y)·e^(−jx)) / (y + jx)
        let numerator = (expm + decay * one_minus_cos, decay * sin_full);
        let den = y * y + x * x;
        let g = (
            (numerator.0 * y + numerator.1 * x) / den,
            (numerator.1 * y - numerator.0 * x) / den,
        );
        let z = r64 * r64 + w * w * l64 * l64;
        Self {
            h,
            omega,
            resistance: r,
            flux_linkage: lambda,
            conductance: (1.0 / r64) as f32,
            decay: decay as f32,
            mean_decay: mean_of_decay(y) as f32,
            mean_decay_squared: mean_of_decay(2.0 * y) as f32,
            rotation: [(1.0 - one_minus_cos) as f32, sin_full as f32],
            mean_rotation,
            mean_decaying_counter_rotation: [g.0 as f32, g.1 as f32],
            emf_current: [
                (-w * w * l64 * lambda64 / z) as f32,
                (-w * lambda64 * r64 / z) as f32,
            ],
        }
    }

    /// Advances `winding` over one period with terminal voltages whose Clarke transform is
    /// `v` (αβ, V) and the rotor's electrical angle at the start of the period given as
    /// `(sin θ0, cos θ0)`.
    #[inline]
    pub fn step(
        &self,
        winding: &mut PmsmElectrical,
        v: [f32; 2],
        (s0, c0): (f32, f32),
    ) -> PeriodOutcome {
        let start = winding.current;
        let turn = [c0, s0]; // e^(jθ0)
        let a = scale(v, self.conductance);
        let p_turned = mul(self.emf_current, turn);
        let d = sub(sub(start, a), p_turned);
        let end = add(add(a, mul(p_turned, self.rotation)), scale(d, self.decay));
        winding.current = end;

        let mean_ab = add(
            add(a, mul(p_turned, self.mean_rotation)),
            scale(d, self.mean_decay),
        );
        // z·e^(−jθ(t)) = A·e^(−jθ0)·e^(−jωt) + P + D·e^(−jθ0)·e^(−(a+jω)t)
        let mean_dq = add(
            mul(
                conj(turn),
                add(
                    mul(a, conj(self.mean_rotation)),
                    mul(d, self.mean_decaying_counter_rotation),
                ),
            ),
            self.emf_current,
        );
        // mean |A + B(t) + C(t)|², B = P·e^(jθ(t)) (constant modulus), C = D·e^(−at)
        let cross_ab = dot(mul(a, conj(self.mean_rotation)), p_turned);
        let cross_bc = dot(mul(p_turned, conj(self.mean_decaying_counter_rotation)), d);
        let mean_square = dot(a, a)
            + dot(self.emf_current, self.emf_current)
            + dot(d, d) * self.mean_decay_squared
            + 2.0 * (cross_ab + dot(a, d) * self.mean_decay + cross_bc);
        let h = self.h;
        PeriodOutcome {
            duration: h,
            mean_dq,
            bus_energy: 1.5 * dot(v, mean_ab) * h,
            copper_loss: 1.5 * self.resistance * mean_square.max(0.0) * h,
            converted: 1.5 * self.omega * self.flux_linkage * mean_dq[1] * h,
        }
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use crate::pmsm::{clarke, park, Discretisation};

    /// What the sim-board used before the exact period: `n` f32 sub-steps
    /// ([`PmsmElectrical::substep_connected`]) with the back-EMF held at each sub-step's
    /// midpoint angle. Returns the end current, the mean dq current and the energies
    /// (bus, copper, converted), J.
    fn substepped(
        start: [f32; 2],
        v: [f32; 2],
        (r, l, lambda): (f32, f32, f32),
        h: f32,
        omega: f32,
        theta0: f64,
        n: u32,
    ) -> ([f64; 2], [f64; 2], [f64; 3]) {
        let d = Discretisation::new(r, l, h / n as f32);
        let mut m = PmsmElectrical { current: start };
        let mut dq = [0.0f64; 2];
        let mut energy = [0.0f64; 3];
        for k in 0..n {
            let theta = theta0 + f64::from(omega) * f64::from(h) * (k as f64 + 0.5) / n as f64;
            let (s, c) = (libm::sin(theta) as f32, libm::cos(theta) as f32);
            let emf = [-omega * lambda * s, omega * lambda * c];
            let out = m.substep_connected(v, emf, r, &d);
            let mean = park(out.mean_current, s, c);
            dq[0] += f64::from(mean[0]) / n as f64;
            dq[1] += f64::from(mean[1]) / n as f64;
            energy[0] += f64::from(out.bus_energy);
            energy[1] += f64::from(out.copper_loss);
            energy[2] += f64::from(out.converted);
        }
        (m.current.map(f64::from), dq, energy)
    }

    /// The reference: the same midpoint-held sub-stepping in f64 with `n` sub-steps, each
    /// sub-step's means (current, dq current, |i|²) by Simpson's rule on 2 intervals
    /// evaluated from the sub-step's exact exponential solution.
    fn reference(
        start: [f32; 2],
        v: [f32; 2],
        (r, l, lambda): (f32, f32, f32),
        h: f32,
        omega: f32,
        theta0: f64,
        n: u32,
    ) -> ([f64; 2], [f64; 2], [f64; 3]) {
        let (r, l, lambda, w) = (
            f64::from(r),
            f64::from(l),
            f64::from(lambda),
            f64::from(omega),
        );
        let v = v.map(f64::from);
        let step = f64::from(h) / f64::from(n);
        let mut i = start.map(f64::from);
        let mut dq = [0.0f64; 2];
        let mut energy = [0.0f64; 3];
        for k in 0..n {
            let t0 = step * f64::from(k);
            let mid = theta0 + w * (t0 + 0.5 * step);
            let emf = [-w * lambda * libm::sin(mid), w * lambda * libm::cos(mid)];
            let ss = [(v[0] - emf[0]) / r, (v[1] - emf[1]) / r];
            let at = |t: f64| {
                let decay = libm::exp(-r * t / l);
                [
                    ss[0] + (i[0] - ss[0]) * decay,
                    ss[1] + (i[1] - ss[1]) * decay,
                ]
            };
            let weights = [(0.0, 1.0 / 6.0), (0.5, 4.0 / 6.0), (1.0, 1.0 / 6.0)];
            for (fraction, weight) in weights {
                let t = fraction * step;
                let cur = at(t);
                let theta = theta0 + w * (t0 + t);
                let (s, c) = (libm::sin(theta), libm::cos(theta));
                let e = [-w * lambda * s, w * lambda * c];
                let iq = -s * cur[0] + c * cur[1];
                let id = c * cur[0] + s * cur[1];
                dq[0] += weight * id / f64::from(n);
                dq[1] += weight * iq / f64::from(n);
                energy[0] += 1.5 * weight * step * (v[0] * cur[0] + v[1] * cur[1]);
                energy[1] += 1.5 * weight * step * r * (cur[0] * cur[0] + cur[1] * cur[1]);
                energy[2] += 1.5 * weight * step * (e[0] * cur[0] + e[1] * cur[1]);
            }
            i = at(step);
        }
        (i, dq, energy)
    }

    #[test]
    fn matches_a_fine_substepping_at_every_speed() {
        let (r, l, lambda) = (0.5f32, 0.3e-3f32, 1.0e-3f32);
        let h = 50e-6f32;
        let start = [1.3f32, -0.7];
        let v = clarke([14.0, 11.5, 10.5]);
        let theta0 = 0.9f64;
        for omega in [0.0f32, 30.0, 1400.0, 7000.0, -20_000.0] {
            let period = ConnectedPeriod::new(r, l, lambda, h, omega);
            let mut exact = PmsmElectrical { current: start };
            let out = period.step(
                &mut exact,
                v,
                (libm::sin(theta0) as f32, libm::cos(theta0) as f32),
            );
            let (fine, fine_dq, fine_e) =
                reference(start, v, (r, l, lambda), h, omega, theta0, 256);
            let (four, four_dq, _) = substepped(start, v, (r, l, lambda), h, omega, theta0, 4);
            let err = |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).abs().max((a[1] - b[1]).abs());
            let exact_err = err(exact.current.map(f64::from), fine);
            let four_err = err(four, fine);
            let dq_err = (f64::from(out.mean_dq[1]) - fine_dq[1]).abs();
            let four_dq_err = (four_dq[1] - fine_dq[1]).abs();
            std::println!(
                "ω {omega:8.0}: end current error exact {exact_err:.2e} A, 4 sub-steps {four_err:.2e} A; \
                 mean iq error exact {dq_err:.2e} A, 4 sub-steps {four_dq_err:.2e} A (bound 5e-6 each)"
            );
            assert!(
                exact_err < 5e-6,
                "end current {:?} vs {fine:?}",
                exact.current
            );
            assert!(
                dq_err < 5e-6,
                "mean iq {} vs {}",
                out.mean_dq[1],
                fine_dq[1]
            );
            assert!(exact_err <= four_err + 2e-6 && dq_err <= four_dq_err + 2e-6);
            // Converted energy relative to the bus energy: it is 0 at standstill.
            let rel = |a: f32, b: f64| (f64::from(a) - b).abs() / b.abs().max(1e-9);
            let (bus, copper, converted) = (
                rel(out.bus_energy, fine_e[0]),
                rel(out.copper_loss, fine_e[1]),
                (f64::from(out.converted) - fine_e[2]).abs() / fine_e[0].abs(),
            );
            std::println!(
                "           energies vs 256 sub-steps: bus {bus:.1e}, copper {copper:.1e}, converted {converted:.1e} (relative, bound 5e-5)"
            );
            assert!(bus < 5e-5 && copper < 5e-5 && converted < 5e-5);
        }
    }
}
