//! Field-oriented control building blocks: Clarke/Park transforms, the d/q PI controller with
//! anti-windup, the voltage-circle limit and space-vector PWM.
//!
//! Conventions: amplitude-invariant Clarke transform (a phase current of amplitude I gives an
//! αβ vector of length I); the d axis is aligned with the rotor flux at electrical angle θ;
//! phase voltages are measured against the motor's star point; duties are the fraction of
//! the PWM period the high-side switch is on.

use crate::math::{clamp, max2, min2, rsqrt, sin_cos, INV_SQRT3, SQRT3_2};

/// A vector in the stationary two-axis frame (α along phase a), in the unit of what it holds
/// (A for currents, V for voltages).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AlphaBeta {
    /// α component.
    pub alpha: f32,
    /// β component (90° ahead of α).
    pub beta: f32,
}

/// A vector in the rotor frame, in the unit of what it holds (A or V).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Dq {
    /// Direct (flux) axis component.
    pub d: f32,
    /// Quadrature (torque) axis component.
    pub q: f32,
}

/// Clarke transform of three phase quantities `[a, b, c]` into αβ (amplitude-invariant).
///
/// Uses all three phases, so a common-mode offset (equal on every phase) cancels.
#[inline(always)]
pub fn clarke(phases: [f32; 3]) -> AlphaBeta {
    let [a, b, c] = phases;
    AlphaBeta {
        alpha: (2.0 / 3.0) * (a - 0.5 * (b + c)),
        beta: INV_SQRT3 * (b - c),
    }
}

/// Inverse Clarke transform: αβ into three balanced phase quantities `[a, b, c]`.
#[inline(always)]
pub fn inverse_clarke(v: AlphaBeta) -> [f32; 3] {
    let a = v.alpha;
    let half_alpha = -0.5 * v.alpha;
    let beta_part = SQRT3_2 * v.beta;
    [a, half_alpha + beta_part, half_alpha - beta_part]
}

/// Park transform: αβ into the rotor frame at the electrical angle whose sine and cosine
/// are given.
#[inline(always)]
pub fn park(v: AlphaBeta, sin: f32, cos: f32) -> Dq {
    Dq {
        d: v.alpha * cos + v.beta * sin,
        q: v.beta * cos - v.alpha * sin,
    }
}

/// Inverse Park transform: rotor frame into αβ at the electrical angle whose sine and cosine
/// are given.
#[inline(always)]
pub fn inverse_park(v: Dq, sin: f32, cos: f32) -> AlphaBeta {
    AlphaBeta {
        alpha: v.d * cos - v.q * sin,
        beta: v.d * sin + v.q * cos,
    }
}

/// The largest voltage vector length, V, the inverter can make from `bus_voltage` (V) with
/// space-vector modulation, scaled by `modulation` (≤ 1; below 1 leaves every low-side
/// switch a minimum on-time for shunt current sampling).
#[inline(always)]
pub fn voltage_circle_radius(bus_voltage: f32, modulation: f32) -> f32 {
    modulation * INV_SQRT3 * bus_voltage
}

/// Limits a d/q voltage vector to length `v_max` (V) by scaling it, keeping its direction.
/// Returns the limited vector and whether it had to be scaled.
#[inline(always)]
pub fn limit_to_circle(v: Dq, v_max: f32) -> (Dq, bool) {
    let length_sq = v.d * v.d + v.q * v.q;
    let max_sq = v_max * v_max;
    if length_sq > max_sq {
        let scale = v_max * rsqrt(length_sq);
        (
            Dq {
                d: v.d * scale,
                q: v.q * scale,
            },
            true,
        )
    } else {
        (v, false)
    }
}

/// Space-vector PWM (min–max zero-sequence injection) of an αβ voltage, V, for a bus whose
/// reciprocal `inv_bus_voltage` (1/V) is given. Returns the three duties in `0.0..=1.0`.
///
/// For |v| ≤ bus/√3 the phase-to-star-point voltages the inverter makes from these duties are
/// exactly the requested αβ vector; longer vectors are clipped (duties clamped).
#[inline(always)]
pub fn svpwm(v: AlphaBeta, inv_bus_voltage: f32) -> [f32; 3] {
    let [a, b, c] = inverse_clarke(v);
    let high = max2(a, max2(b, c));
    let low = min2(a, min2(b, c));
    let centre = 0.5 - 0.5 * (high + low) * inv_bus_voltage;
    [
        clamp(a * inv_bus_voltage + centre, 0.0, 1.0),
        clamp(b * inv_bus_voltage + centre, 0.0, 1.0),
        clamp(c * inv_bus_voltage + centre, 0.0, 1.0),
    ]
}

/// Duties (0..1) of a sinusoidal, not space-vector, voltage vector at electrical `angle` (rad)
/// whose amplitude `modulation` is a fraction of half the bus voltage: phase k gets
/// 0.5 + ½·modulation·cos(angle − k·2π/3). What the calibrations drive (a vector at a set
/// angle, |modulation| ≤ 1 keeps every duty in range); one [`sin_cos`], no libm call.
#[inline]
pub fn sine_duties(angle: f32, modulation: f32) -> [f32; 3] {
    let (sin, cos) = sin_cos(angle);
    let half = 0.5 * modulation;
    let [a, b, c] = inverse_clarke(AlphaBeta {
        alpha: cos,
        beta: sin,
    });
    [0.5 + half * a, 0.5 + half * b, 0.5 + half * c]
}

/// A discrete PI controller (forward-Euler integral) with conditional-integration
/// anti-windup, used for the d and q current axes. Error in A, output in V.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PiController {
    /// Proportional gain, V/A.
    kp: f32,
    /// Integral gain times the sample period, V/A per sample.
    ki_dt: f32,
    /// Integral state, V.
    integral: f32,
}

impl PiController {
    /// A controller with zero gains and zero state (outputs 0 until [`Self::set_gains`]).
    pub const fn new() -> Self {
        Self {
            kp: 0.0,
            ki_dt: 0.0,
            integral: 0.0,
        }
    }

    /// Sets the gains: `kp` (V/A), `ki` (V/(A·s)) and the sample period `dt` (s).
    /// Keeps the integral state.
    pub fn set_gains(&mut self, kp: f32, ki: f32, dt: f32) {
        self.kp = kp;
        self.ki_dt = ki * dt;
    }

    /// The unlimited output for `error` (A): proportional part plus the integral, V.
    #[inline(always)]
    pub fn output(&self, error: f32) -> f32 {
        self.kp * error + self.integral
    }

    /// Advances the integral after the output was applied.
    ///
    /// `error` is the error this period (A), `output` the unlimited output this period (V),
    /// `saturated` whether the output was limited this period, and `limit` (V, > 0) bounds
    /// the integral's magnitude. While saturated, the integral only moves when the error
    /// pulls the output back towards the inside (conditional integration): it cannot wind
    /// up, so the loop leaves saturation as soon as the error allows.
    #[inline(always)]
    pub fn integrate(&mut self, error: f32, output: f32, saturated: bool, limit: f32) {
        let pushes_outwards = (error > 0.0 && output > 0.0) || (error < 0.0 && output < 0.0);
        if !(saturated && pushes_outwards) {
            self.integral = clamp(self.integral + self.ki_dt * error, -limit, limit);
        }
    }

    /// The integral state, V.
    pub fn integral(&self) -> f32 {
        self.integral
    }

    /// Clears the integral (when the power stage is off, so it restarts from rest).
    #[inline(always)]
    pub fn reset(&mut self) {
        self.integral = 0.0;
    }
}

impl Default for PiController {
    fn default() -> Self {
        Self::new()
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use crate::math::sin_cos;

    fn close(a: f32, b: f32, tol: f32) -> bool {
        (a - b).abs() <= tol
    }

    #[test]
    fn clarke_of_a_balanced_set_has_its_amplitude_and_angle() {
        for i in 0..64 {
            let theta = i as f32 * 0.1;
            let amp = 3.0;
            let (s, c) = sin_cos(theta);
            let (_, c2) = sin_cos(theta - 2.094_395_2);
            let (_, c3) = sin_cos(theta + 2.094_395_2);
            let ab = clarke([amp * c, amp * c2, amp * c3]);
            assert!(close(ab.alpha, amp * c, 1e-5) && close(ab.beta, amp * s, 1e-5));
        }
    }

    #[test]
    fn clarke_ignores_common_mode() {
        let ab = clarke([1.5, 1.5, 1.5]);
        assert!(close(ab.alpha, 0.0, 1e-6) && close(ab.beta, 0.0, 1e-6));
    }

    #[test]
    fn clarke_and_park_round_trips() {
        for i in 0..200 {
            let theta = i as f32 * 0.07 - 5.0;
            let (s, c) = sin_cos(theta);
            let v = AlphaBeta {
                alpha: 1.0 - i as f32 * 0.013,
                beta: -2.0 + i as f32 * 0.021,
            };
            let back = inverse_park(park(v, s, c), s, c);
            assert!(close(back.alpha, v.alpha, 1e-5) && close(back.beta, v.beta, 1e-5));
            let back = clarke(inverse_clarke(v));
            assert!(close(back.alpha, v.alpha, 1e-5) && close(back.beta, v.beta, 1e-5));
        }
    }

    #[test]
    fn park_of_a_vector_at_the_rotor_angle_is_pure_d() {
        let theta = 0.8_f32;
        let (s, c) = sin_cos(theta);
        let dq = park(
            AlphaBeta {
                alpha: 2.0 * c,
                beta: 2.0 * s,
            },
            s,
            c,
        );
        assert!(close(dq.d, 2.0, 1e-5) && close(dq.q, 0.0, 1e-5));
    }

    #[test]
    fn sine_duties_are_the_three_cosines_around_one_half() {
        for i in 0..100 {
            let angle = i as f32 * 0.37 - 20.0;
            let m = 0.01 * i as f32;
            let d = sine_duties(angle, m);
            let a = f64::from(angle);
            for (k, duty) in d.into_iter().enumerate() {
                let phase = a - k as f64 * 2.0 * core::f64::consts::PI / 3.0;
                let want = 0.5 + 0.5 * f64::from(m) * phase.cos();
                assert!(
                    (f64::from(duty) - want).abs() <= 1e-6,
                    "{angle} {m} {k}: {duty} {want}"
                );
            }
        }
        // Full modulation spans the whole duty range; zero gives 50 % on every phase.
        assert_eq!(sine_duties(0.0, 1.0)[0], 1.0);
        assert!(close(sine_duties(core::f32::consts::PI, 1.0)[0], 0.0, 1e-6));
        assert_eq!(sine_duties(1.3, 0.0), [0.5; 3]);
    }

    /// Phase-to-star voltages the inverter makes from `duties` on `bus` V, as αβ.
    fn alpha_beta_from_duties(duties: [f32; 3], bus: f32) -> AlphaBeta {
        clarke([duties[0] * bus, duties[1] * bus, duties[2] * bus])
    }

    #[test]
    fn svpwm_duties_are_in_range_and_make_the_requested_voltage() {
        let bus = 24.0_f32;
        let radius = voltage_circle_radius(bus, 1.0);
        let mut worst = 0.0_f32;
        for i in 0..360 {
            let (s, c) = sin_cos(i as f32 * core::f32::consts::TAU / 360.0);
            for fraction in [0.0, 0.1, 0.5, 0.9, 1.0] {
                let v = AlphaBeta {
                    alpha: fraction * radius * c,
                    beta: fraction * radius * s,
                };
                let duties = svpwm(v, 1.0 / bus);
                for d in duties {
                    assert!((0.0..=1.0).contains(&d), "duty {d} for {v:?}");
                }
                let made = alpha_beta_from_duties(duties, bus);
                worst = worst
                    .max((made.alpha - v.alpha).abs())
                    .max((made.beta - v.beta).abs());
            }
        }
        std::println!("svpwm worst αβ error inside the circle: {worst:.2e} V (bound 1e-4 V)");
        assert!(worst <= 1e-4, "{worst}");
    }

    #[test]
    fn svpwm_clamps_vectors_beyond_the_hexagon() {
        let duties = svpwm(
            AlphaBeta {
                alpha: 100.0,
                beta: -40.0,
            },
            1.0 / 24.0,
        );
        for d in duties {
            assert!((0.0..=1.0).contains(&d), "{d}");
        }
    }

    #[test]
    fn voltage_circle_keeps_short_vectors_and_scales_long_ones() {
        let (v, limited) = limit_to_circle(Dq { d: 3.0, q: 4.0 }, 6.0);
        assert!(!limited && v == Dq { d: 3.0, q: 4.0 });
        let (v, limited) = limit_to_circle(Dq { d: 30.0, q: 40.0 }, 10.0);
        assert!(limited);
        let length = (v.d * v.d + v.q * v.q).sqrt();
        assert!(close(length, 10.0, 1e-4), "{length}");
        assert!(length <= 10.0 * (1.0 + 1e-6), "{length}");
        assert!(close(v.d / v.q, 0.75, 1e-5), "direction kept");
    }

    #[test]
    fn pi_integrates_without_saturation() {
        let mut pi = PiController::new();
        pi.set_gains(2.0, 1000.0, 1e-3);
        for _ in 0..10 {
            let u = pi.output(0.5);
            pi.integrate(0.5, u, false, 100.0);
        }
        assert!(close(pi.integral(), 5.0, 1e-5), "{}", pi.integral());
        assert!(close(pi.output(0.5), 6.0, 1e-5));
    }

    #[test]
    fn pi_anti_windup_leaves_saturation_at_once() {
        let limit = 5.0;
        let mut pi = PiController::new();
        pi.set_gains(2.0, 1000.0, 1e-3);
        // A long stretch of large positive error with the output saturated.
        for _ in 0..1000 {
            let u = pi.output(10.0);
            pi.integrate(10.0, u, u > limit, limit);
        }
        // Without anti-windup the integral would be 10 000 V; it stopped where the output
        // first saturated.
        assert!(pi.integral() <= limit, "integral {}", pi.integral());
        // The error reverses: the output must leave positive saturation within one period.
        let u = pi.output(-1.0);
        std::println!(
            "integral after 1000 saturated periods: {} V; output after reversal: {u} V",
            pi.integral()
        );
        assert!(u < limit, "still saturated: {u}");
    }

    #[test]
    fn pi_integral_is_bounded_by_its_limit() {
        let mut pi = PiController::new();
        pi.set_gains(0.0, 1000.0, 1e-3);
        for _ in 0..100 {
            pi.integrate(1.0, 0.0, false, 3.0);
        }
        assert_eq!(pi.integral(), 3.0);
        pi.reset();
        assert_eq!(pi.integral(), 0.0);
    }
}
