//! Disturbance observer (DOB) and reaction-force observer (RFOB) for one joint.
//!
//! Plant model (acceleration dimension): `Jn·θ̈ = τref − τcomp − τd'`, where `τref` is the
//! torque the motor applies (from the measured q current, [`crate::servo`]), `τcomp` the host's whole-arm compensation torque (gravity,
//! Coriolis) streamed with every command, and `τd'` everything else (friction, load, model
//! error, the environment's reaction). Because `τcomp` is a known input of the model, the DOB
//! observes only `τd'`:
//!
//! `τ̂d' = g/(s+g)·(τref − τcomp + g·Jn·ω) − g·Jn·ω`, forward Euler:
//! `y += Ts·g·(τref − τcomp + g·Jn·ω − y)`, `τ̂d' = y − g·Jn·ω`.
//!
//! The total disturbance of the textbook law is `τ̂dis = τcomp + τ̂d'`, so the control law
//! `τref = law + τ̂dis` feeds the compensation forward at once and the observer only removes
//! what the host's model missed: the compensation is never counted twice. The RFOB removes
//! the configured friction from the residual:
//!
//! `τ̂res = τ̂dis − D·ω − Coulomb·sign~(ω) − τcomp = τ̂d' − D·ω − Coulomb·sign~(ω)`.
//!
//! `τ̂res` is the torque the joint exerts on its environment: an external torque `τext`
//! pushing the joint in +θ gives `τ̂res ≈ −τext` (so `τl + τf = 0` is action = reaction).

use crate::float::smooth_sign;

/// Velocity band, rad/s, over which the Coulomb friction model goes from −1 to +1 of its
/// value (a continuous stand-in for `sign(ω)`).
pub const COULOMB_VELOCITY_BAND: f32 = 0.02;

/// Disturbance-observer state for one joint.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DisturbanceObserver {
    y: f32,
    started: bool,
}

impl DisturbanceObserver {
    /// An observer that has seen no input yet.
    pub const fn new() -> Self {
        Self {
            y: 0.0,
            started: false,
        }
    }

    /// Forgets the history.
    pub fn reset(&mut self) {
        *self = Self::new();
    }

    /// One forward-Euler step. `model_input` = `τref − τcomp` that acted over the last
    /// period (N·m), `velocity` the joint velocity (rad/s), `inertia` = Jn (kg·m²), `cutoff`
    /// = g (rad/s), `dt` = Ts (s). Returns `τ̂d'`, N·m (the disturbance beyond `τcomp`).
    pub fn step(
        &mut self,
        model_input: f32,
        velocity: f32,
        inertia: f32,
        cutoff: f32,
        dt: f32,
    ) -> f32 {
        let momentum = cutoff * inertia * velocity;
        if !self.started {
            // Start as if the joint had been at this velocity with no disturbance: zero.
            self.y = momentum;
            self.started = true;
        }
        self.y += dt * cutoff * (model_input + momentum - self.y);
        self.y - momentum
    }
}

/// Friction model of a joint, from its configured dynamics.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Friction {
    /// Viscous friction D, N·m/(rad/s).
    pub viscous: f32,
    /// Coulomb friction, N·m.
    pub coulomb: f32,
}

impl Friction {
    /// Friction torque, N·m, opposing motion at velocity `velocity` (rad/s).
    pub fn torque(&self, velocity: f32) -> f32 {
        self.viscous * velocity + self.coulomb * smooth_sign(velocity, COULOMB_VELOCITY_BAND)
    }
}

/// Reaction-force observer: `τ̂res = τ̂d' − friction(ω)`, N·m, from the DOB output
/// `residual_disturbance` = `τ̂d'` (which already excludes `τcomp`).
pub fn reaction_torque(residual_disturbance: f32, velocity: f32, friction: &Friction) -> f32 {
    residual_disturbance - friction.torque(velocity)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Rigid joint, J = Jn, with a constant load and the DOB input being the motor torque.
    #[test]
    fn estimates_a_constant_load_on_a_free_joint() {
        let (jn, g, dt) = (0.05f32, 20.0f32, 1e-3f32);
        let load = 0.8f32; // τd'
        let (mut w, mut est) = (0.0f32, 0.0f32);
        let mut dob = DisturbanceObserver::new();
        let tau = 0.3f32;
        for _ in 0..1000 {
            est = dob.step(tau, w, jn, g, dt);
            w += dt * (tau - load) / jn;
        }
        // Forward Euler lags the momentum by one step: while the joint accelerates at `a`
        // the estimate is off by Jn·a·g·Ts (here 0.01 N·m).
        let accel = (tau - load) / jn;
        let bound = (jn * accel * g * dt).abs() + 1e-3;
        assert!((est - load).abs() <= bound, "est {est}, bound {bound}");
    }

    #[test]
    fn reaction_removes_friction() {
        let f = Friction {
            viscous: 0.1,
            coulomb: 0.2,
        };
        let r = reaction_torque(1.0, 2.0, &f);
        assert!((r - 0.6).abs() < 1e-6);
    }
}
