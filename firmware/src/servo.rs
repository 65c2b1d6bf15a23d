//! One joint's servo: state estimation (angle, velocity, DOB, RFOB) and the torque laws.
//!
//! Every tick [`JointServo::measure`] turns the current loop's feedback into the joint state
//! `(θ, ω, τ̂res)` and advances the observers (in every mode, so they are settled and
//! bumpless when the board arms); then [`JointServo::output`] computes the torque reference
//! for the mode's [`Law`], saturates it to `torque_max` and converts it to a q current.
//!
//! How the compensation torque `τcomp` (host-computed gravity / Coriolis, held between
//! commands) enters each law — see [`crate::observer`] for why nothing counts it twice:
//!
//! | law | torque reference |
//! |---|---|
//! | position hold | `Jn·[Kp(θhold − θ) − Kd·ω] + τcomp + τ̂d'` |
//! | torque | `τcmd + τcomp` |
//! | bilateral (both sides) | `(Jn/2)·[Kp(θo − θ) + Kd(ωo − ω)] − (Kf/2)(τ̂res + τo) + τcomp + τ̂d'` |
//! | timeout damping | `clip(τcomp − b·ω, ±min(cap, torque_max))` |
//! | off | 0, power stage off |
//!
//! `τcomp + τ̂d'` is the total disturbance `τ̂dis` of the textbook law.

use crate::bilateral::{bilateral_torque, hold_torque, Side, SideState};
use crate::current_loop::CurrentFeedback;
use crate::float::clip;
use crate::joint_units::JointUnits;
use crate::observer::{reaction_torque, DisturbanceObserver, Friction};
use crate::velocity::PseudoDifferentiator;
use protocol::{JointConfig, JointState};

/// Which torque law a joint runs this tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Law {
    /// No torque, power stage off.
    Off,
    /// Hold the angle stored by [`JointServo::start_hold`].
    Hold,
    /// Apply `torque` (N·m) plus the compensation torque.
    Torque {
        /// Commanded joint torque, N·m.
        torque: f32,
    },
    /// 4-channel bilateral law against the partner's state `other`.
    Bilateral {
        /// Which side this joint is.
        side: Side,
        /// The partner's (streamed) state.
        other: SideState,
    },
    /// Homing search ([`crate::homing`]): follow `target` (rad) moving at `velocity`
    /// (rad/s) with the PD gains, the torque clipped to `torque_limit` (N·m), without the
    /// disturbance observer.
    Homing {
        /// The search reference, rad.
        target: f32,
        /// Its speed, rad/s (the velocity feed-forward).
        velocity: f32,
        /// Largest torque, N·m (at most `torque_max`).
        torque_limit: f32,
    },
    /// Timeout: zero-velocity damping `damping` (N·m/(rad/s)) plus the held compensation,
    /// capped at `cap` N·m.
    Damping {
        /// Damping, N·m/(rad/s).
        damping: f32,
        /// Torque cap, N·m.
        cap: f32,
    },
}

/// What [`JointServo::output`] decided.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct JointOutput {
    /// Joint torque reference after saturation, N·m.
    pub torque: f32,
    /// q current reference, A.
    pub iq_ref: f32,
    /// Whether the power stage should drive.
    pub drive: bool,
    /// The reference was clipped to `torque_max`.
    pub torque_clipped: bool,
    /// Timeout damping hit its cap.
    pub timeout_clipped: bool,
    /// θref − θ for the laws that track a position (rad), else `None`.
    pub tracking_error: Option<f32>,
}

/// One joint's servo state. See the module documentation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointServo {
    config: JointConfig,
    units: JointUnits,
    velocity: PseudoDifferentiator,
    dob: DisturbanceObserver,
    state: SideState,
    residual: f32,
    current_q: f32,
    /// Compensation torque of the last output, N·m (the DOB's model knows it).
    compensation: f32,
    /// Whether the last output drove the power stage.
    drove: bool,
    hold_target: f32,
    position_valid: bool,
    /// Whole motor turns added to the current loop's count (found by homing), turns.
    turn_correction: i32,
}

impl JointServo {
    /// A servo for a joint configured with `config` (already validated).
    pub fn new(config: &JointConfig) -> Self {
        Self {
            config: *config,
            units: JointUnits::new(&config.motor),
            velocity: PseudoDifferentiator::new(),
            dob: DisturbanceObserver::new(),
            state: SideState::default(),
            residual: 0.0,
            current_q: 0.0,
            compensation: 0.0,
            drove: false,
            hold_target: 0.0,
            position_valid: false,
            turn_correction: 0,
        }
    }

    /// The same servo reading its motor's turn count with `turns` whole turns added (what
    /// homing found earlier; see [`JointServo::correct_turns`]).
    pub fn with_turn_correction(mut self, turns: i32) -> Self {
        self.turn_correction = turns;
        self
    }

    /// Whole motor turns added to the current loop's count.
    pub fn turn_correction(&self) -> i32 {
        self.turn_correction
    }

    /// Adds `turns` whole motor turns to the count from the next [`JointServo::measure`] on.
    /// The angle jumps by `turns · 2π / gear_ratio`, so the velocity filter and the
    /// observers restart.
    pub fn correct_turns(&mut self, turns: i32) {
        self.turn_correction = self.turn_correction.wrapping_add(turns);
        self.velocity.reset();
        self.dob.reset();
        self.residual = 0.0;
    }

    /// The configuration this servo runs with.
    pub fn config(&self) -> &JointConfig {
        &self.config
    }

    /// The unit conversions of this joint.
    pub fn units(&self) -> &JointUnits {
        &self.units
    }

    /// Updates the joint state from this tick's feedback; `dt` is the servo period, s. On an encoder error the state is
    /// kept and the estimators restart when the encoder answers again.
    pub fn measure(&mut self, fb: &CurrentFeedback, dt: f32) {
        self.current_q = fb.iq;
        let Ok(rotor) = fb.rotor else {
            self.position_valid = false;
            self.velocity.reset();
            self.dob.reset();
            return;
        };
        let g = &self.config.gains;
        let d = &self.config.dynamics;
        let turns = rotor.turns.wrapping_add(self.turn_correction);
        let theta = self.units.joint_angle(turns, rotor.angle);
        if !theta.is_finite() {
            self.position_valid = false;
            self.velocity.reset();
            self.dob.reset();
            return;
        }
        let omega = self.velocity.step(theta, g.velocity_cutoff, dt);
        // The DOB's model input: the torque the motor applied over the last period, from
        // the measured q current — a voltage-saturated drive delivers less than its
        // reference, and that shortfall is not an outside force — minus the compensation
        // the model already knows about.
        let applied = if self.drove {
            self.units.iq_to_torque(fb.iq)
        } else {
            0.0
        };
        let mut model_input = applied - self.compensation;
        if !model_input.is_finite() {
            model_input = 0.0;
            self.dob.reset();
        }
        self.residual = self
            .dob
            .step(model_input, omega, d.inertia, g.observer_cutoff, dt);
        let friction = Friction {
            viscous: d.viscous,
            coulomb: d.coulomb,
        };
        self.state = SideState {
            position: theta,
            velocity: omega,
            torque: reaction_torque(self.residual, omega, &friction),
        };
        self.position_valid = true;
    }

    /// Whether the last feedback had a valid angle.
    pub fn position_valid(&self) -> bool {
        self.position_valid
    }

    /// The estimated state: angle (rad), velocity (rad/s), reaction torque (N·m).
    pub fn state(&self) -> SideState {
        self.state
    }

    /// The DOB's residual disturbance `τ̂d'` (beyond the compensation torque), N·m.
    pub fn residual_disturbance(&self) -> f32 {
        self.residual
    }

    /// The state as reported in telemetry.
    pub fn telemetry(&self) -> JointState {
        JointState {
            position: self.state.position,
            velocity: self.state.velocity,
            torque: self.state.torque,
            current_q: self.current_q,
        }
    }

    /// Stores the present angle as the position-hold target.
    pub fn start_hold(&mut self) {
        self.hold_target = self.state.position;
    }

    /// The position-hold target, rad.
    pub fn hold_target(&self) -> f32 {
        self.hold_target
    }

    /// Clamps a commanded angle (rad) into the joint limits; returns it and whether it was
    /// clamped.
    pub fn clamp_position(&self, position: f32) -> (f32, bool) {
        let l = &self.config.limits;
        if position < l.position_min {
            (l.position_min, true)
        } else if position > l.position_max {
            (l.position_max, true)
        } else {
            (position, false)
        }
    }

    /// The torque and current reference for `law` with compensation torque `compensation`
    /// (N·m). Also remembers what the DOB must know next tick.
    pub fn output(&mut self, law: Law, compensation: f32) -> JointOutput {
        let jn = self.config.dynamics.inertia;
        let gains = &self.config.gains;
        let own = self.state;
        let disturbance = compensation + self.residual;
        let mut out = JointOutput {
            drive: true,
            ..JointOutput::default()
        };
        let raw = match law {
            Law::Off => {
                out.drive = false;
                0.0
            }
            Law::Hold => {
                out.tracking_error = Some(self.hold_target - own.position);
                hold_torque(gains, jn, self.hold_target, &own) + disturbance
            }
            Law::Torque { torque } => torque + compensation,
            Law::Bilateral { side, other } => {
                out.tracking_error = Some(other.position - own.position);
                bilateral_torque(side, gains, jn, &own, &other) + disturbance
            }
            Law::Homing {
                target,
                velocity,
                torque_limit,
            } => {
                let pd = gains.kp * (target - own.position) + gains.kd * (velocity - own.velocity);
                let limit = torque_limit.min(self.config.limits.torque_max);
                clip(jn * pd + compensation, limit).0
            }
            Law::Damping { damping, cap } => {
                let cap = if cap < self.config.limits.torque_max {
                    cap
                } else {
                    self.config.limits.torque_max
                };
                let (t, clipped) = clip(compensation - damping * own.velocity, cap);
                out.timeout_clipped = clipped;
                t
            }
        };
        let (torque, clipped) = clip(raw, self.config.limits.torque_max);
        out.torque = torque;
        out.torque_clipped = clipped;
        out.iq_ref = self.units.torque_to_iq(torque);
        self.drove = out.drive;
        self.compensation = if compensation.is_finite() {
            compensation
        } else {
            // A non-finite value faults the board; keep the observer usable after Stop.
            self.dob.reset();
            0.0
        };
        if !out.drive {
            out.iq_ref = 0.0;
        }
        out
    }
}
