//! Homing: the joint angle behind the gear after power-up, by a hard-stop search.
//!
//! A motor-side incremental encoder gives the rotor angle within a turn (absolute once its
//! index has passed) and the current loop counts whole turns from power-up, so a geared
//! joint's angle is right only up to whole motor turns: `2π / gear_ratio` at the joint. The
//! search ([`HomingSearch`]: one joint at a time, stepped every servo tick by the controller
//! while the board is in Mode::Homing, its other joints holding) finds out which turn it is:
//!
//! 1. a reference moves from the joint's angle at `velocity` towards `direction`, never more
//!    than [`HomingSearch::lead`] ahead of the measured angle, and the joint follows it with
//!    the servo's PD gains, velocity feed-forward and a torque clipped to the request's
//!    `torque` (no disturbance observer, which would add the stop's reaction and push
//!    through it; [`crate::servo::Law::Homing`]);
//! 2. the joint has **stalled** once, for [`STALL_S`], the reference leads by at least half the
//!    lead (the PD output is at the torque clip) while the joint moves slower than
//!    [`STALL_SPEED_FRACTION`] of the search speed;
//! 3. at the stall the joint reads `θ`; the stop is known to be at `stop_position`, so the
//!    whole motor turns `k = round(direction_motor · (stop_position − θ) · gear / 2π)` are
//!    the count's error, and from then on the joint reads `θ + direction_motor · 2πk / gear`.
//!    If the remainder is more than [`AMBIGUITY_TURNS`] of a turn, the stop is too far from
//!    any reading of `stop_position` to tell the turn: the search fails with `Ambiguous`.
//!
//! The search fails with `NoStop` when the reference has travelled `travel_max` without a
//! stall. Joint-limit and tracking-error checks are off while homing (the angle is not known
//! yet, and the lead bounds the error); over-speed, over-current and every measurement check
//! stay on. The result needs a stop repeatable to a quarter of a motor turn, and a homing
//! torque at least twice the joint's friction (a joint that friction stops counts as
//! stalled).

use core::f32::consts::TAU;

use protocol::{HomingFailure, HomingJoint, HomingResult, JointConfig};

use crate::bilateral::SideState;
use crate::joint_units::JointUnits;
use crate::servo::Law;

/// How long the joint must stay stalled, s.
pub const STALL_S: f32 = 0.2;
/// Below this fraction of the search speed, a joint pushing at the torque clip has stalled.
pub const STALL_SPEED_FRACTION: f32 = 0.25;
/// Largest remainder, motor turns, between the stall and the nearest reading of
/// `stop_position` that still tells the turn.
pub const AMBIGUITY_TURNS: f32 = 0.25;
/// Shortest time the reference may lead the joint by, s of search travel.
pub const LEAD_MIN_S: f32 = 0.05;

/// Whether `request` is a search the joint configured with `config` can run: direction ±1,
/// velocity, torque and travel finite and positive, the torque within `torque_max` and a
/// finite stop angle.
pub fn request_is_valid(request: &HomingJoint, config: &JointConfig) -> bool {
    let positive = |x: f32| x.is_finite() && x > 0.0;
    matches!(request.direction, 1 | -1)
        && positive(request.velocity)
        && positive(request.torque)
        && request.torque <= config.limits.torque_max
        && positive(request.travel_max)
        && request.stop_position.is_finite()
}

/// What one tick of a search came to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum HomingProgress {
    /// Still searching: drive the joint with this law.
    Searching(Law),
    /// Finished: the turn correction to apply (`Ok`), or why it failed.
    Finished(Result<HomingResult, HomingFailure>),
}

/// One joint's hard-stop search. See the module documentation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HomingSearch {
    request: HomingJoint,
    /// The moving reference, rad (in the joint's present, uncorrected reading).
    target: f32,
    /// The reference's speed this tick, rad/s (0 while it waits for the joint).
    feedforward: f32,
    /// The reference's travel so far, rad (≥ 0).
    travelled: f32,
    /// Largest lead of the reference over the joint, rad.
    lead: f32,
    stalled_ticks: u32,
    stall_ticks: u32,
}

impl HomingSearch {
    /// A search for `request` (valid, see [`request_is_valid`]) on a joint configured with
    /// `config`, now at angle `position` (rad), stepped at `servo_hz`.
    pub fn new(request: &HomingJoint, config: &JointConfig, position: f32, servo_hz: u32) -> Self {
        // The lead where the PD output reaches the torque clip, twice over, so that a stalled
        // joint pushes with the whole homing torque; at least LEAD_MIN_S of travel.
        let stiffness = config.dynamics.inertia * config.gains.kp;
        let saturating = if stiffness > 0.0 {
            request.torque / stiffness
        } else {
            0.0
        };
        let lead = (2.0 * saturating).max(LEAD_MIN_S * request.velocity);
        let servo_hz = servo_hz.max(1) as f32;
        Self {
            request: *request,
            target: position,
            feedforward: 0.0,
            travelled: 0.0,
            lead,
            stalled_ticks: 0,
            stall_ticks: (STALL_S * servo_hz) as u32,
        }
    }

    /// Largest lead of the reference over the joint's angle, rad.
    pub fn lead(&self) -> f32 {
        self.lead
    }

    /// One servo tick with the joint's estimated `state` (angle in the uncorrected reading)
    /// and its unit conversions `units`; `dt` is the servo period, s.
    pub fn step(&mut self, state: &SideState, units: &JointUnits, dt: f32) -> HomingProgress {
        let dir = f32::from(self.request.direction);
        let speed = self.request.velocity;
        // How far the reference leads, along the search direction.
        let lead_now = dir * (self.target - state.position);
        let stalled =
            lead_now >= 0.5 * self.lead && state.velocity.abs() < STALL_SPEED_FRACTION * speed;
        self.stalled_ticks = if stalled { self.stalled_ticks + 1 } else { 0 };
        if self.stalled_ticks >= self.stall_ticks {
            return HomingProgress::Finished(self.result(state.position, units));
        }
        if self.travelled >= self.request.travel_max {
            return HomingProgress::Finished(Err(HomingFailure::NoStop));
        }
        // Advance, but never more than `lead` ahead of the joint; the feed-forward speed
        // only while the reference moves freely.
        let step = (speed * dt).min(self.lead - lead_now).max(0.0);
        self.target += dir * step;
        self.travelled += step;
        self.feedforward = if step > 0.0 { dir * speed } else { 0.0 };
        HomingProgress::Searching(self.law())
    }

    /// The law that drives the joint after the last [`HomingSearch::step`].
    pub fn law(&self) -> Law {
        Law::Homing {
            target: self.target,
            velocity: self.feedforward,
            torque_limit: self.request.torque,
        }
    }

    /// The turn correction for a stall at reading `position`, rad.
    fn result(&self, position: f32, units: &JointUnits) -> Result<HomingResult, HomingFailure> {
        // Motor turns from the reading to the stop (the joint moves `direction_motor / gear`
        // rad per rad of rotor).
        let turns =
            units.direction * (self.request.stop_position - position) * units.gear_ratio / TAU;
        let whole = libm::roundf(turns);
        let remainder = (turns - whole).abs();
        if remainder > AMBIGUITY_TURNS {
            return Err(HomingFailure::Ambiguous {
                turns: remainder,
                reading: position,
            });
        }
        let corrected = position + units.direction * TAU * whole / units.gear_ratio;
        Ok(HomingResult {
            turn_correction: whole as i32,
            stop_error: corrected - self.request.stop_position,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::{
        HomingFailure, JointConfig, JointDynamics, JointLimits, MotorConfig, ServoGains,
    };

    /// A 50:1 joint whose motor counts against the joint.
    fn config() -> JointConfig {
        JointConfig {
            gains: ServoGains {
                kp: 256.0,
                kd: 40.0,
                kf: 0.7,
                observer_cutoff: 15.0,
                velocity_cutoff: 200.0,
            },
            dynamics: JointDynamics {
                inertia: 0.012,
                viscous: 0.05,
                coulomb: 0.1,
            },
            limits: JointLimits {
                position_min: -2.5,
                position_max: 2.5,
                velocity_max: 6.0,
                torque_max: 4.0,
                current_max: 8.0,
                tracking_error_max: 0.5,
            },
            motor: MotorConfig {
                pole_pairs: 7,
                resistance: 0.6,
                inductance: 4e-4,
                torque_constant: 0.02,
                gear_ratio: 50.0,
                direction: -1,
                encoder_offset: 0.0,
                joint_offset: 0.0,
                current_bandwidth: 2000.0,
            },
        }
    }

    fn request() -> HomingJoint {
        HomingJoint {
            direction: -1,
            velocity: 0.2,
            torque: 1.0,
            stop_position: -1.5,
            travel_max: 3.0,
        }
    }

    fn at(position: f32, velocity: f32) -> SideState {
        SideState {
            position,
            velocity,
            torque: 0.0,
        }
    }

    #[test]
    fn requests_are_checked() {
        let c = config();
        assert!(request_is_valid(&request(), &c));
        let bad = [
            HomingJoint {
                direction: 0,
                ..request()
            },
            HomingJoint {
                velocity: -0.1,
                ..request()
            },
            HomingJoint {
                velocity: f32::NAN,
                ..request()
            },
            HomingJoint {
                torque: 0.0,
                ..request()
            },
            HomingJoint {
                torque: c.limits.torque_max * 1.01,
                ..request()
            },
            HomingJoint {
                travel_max: f32::INFINITY,
                ..request()
            },
            HomingJoint {
                stop_position: f32::NAN,
                ..request()
            },
        ];
        for r in bad {
            assert!(!request_is_valid(&r, &c), "{r:?} accepted");
        }
    }

    /// A joint that follows the reference until it meets a stop at `stop`, read with the
    /// count `k` turns off.
    #[test]
    fn a_stall_gives_the_whole_turns_of_the_count_error() {
        let c = config();
        let units = JointUnits::new(&c.motor);
        let turn = TAU / c.motor.gear_ratio;
        for k in [-7, -1, 0, 3] {
            // True stop −1.5 rad (+ 0.3 motor turn of compliance slack), read k turns off:
            // reading = true − direction · k · turn.
            let slack = 0.3 * turn * 0.5;
            let offset = -units.direction * k as f32 * turn;
            let stop_reading = -1.5 - slack + offset;
            let mut search = HomingSearch::new(&request(), &c, stop_reading + 1.0, 1000);
            let mut theta = stop_reading + 1.0;
            let mut result = None;
            for _ in 0..20_000 {
                let v = if theta > stop_reading { -0.2 } else { 0.0 };
                match search.step(&at(theta, v), &units, 1e-3) {
                    HomingProgress::Searching(Law::Homing { target, .. }) => {
                        theta = target.max(stop_reading);
                    }
                    HomingProgress::Searching(law) => panic!("law {law:?}"),
                    HomingProgress::Finished(r) => {
                        result = Some(r);
                        break;
                    }
                }
            }
            let r = result.expect("finished").expect("found");
            assert_eq!(r.turn_correction, k, "k {k}");
            assert!((r.stop_error + slack).abs() < 1e-4, "k {k}: {r:?}");
        }
    }

    #[test]
    fn no_stall_within_the_travel_fails_and_half_a_turn_is_ambiguous() {
        let c = config();
        let units = JointUnits::new(&c.motor);
        let mut search = HomingSearch::new(&request(), &c, 0.0, 1000);
        let mut theta = 0.0;
        let mut ticks = 0;
        let end = loop {
            ticks += 1;
            match search.step(&at(theta, -0.2), &units, 1e-3) {
                HomingProgress::Searching(Law::Homing { target, .. }) => theta = target,
                HomingProgress::Searching(law) => panic!("law {law:?}"),
                HomingProgress::Finished(r) => break r,
            }
        };
        assert_eq!(end, Err(HomingFailure::NoStop));
        // 3 rad at 0.2 rad/s: 15 s of ticks.
        assert!((15_000..15_010).contains(&ticks), "{ticks} ticks");

        let turn = TAU / c.motor.gear_ratio;
        let search = HomingSearch::new(&request(), &c, 0.0, 1000);
        match search.result(-1.5 + 0.45 * turn, &units) {
            Err(HomingFailure::Ambiguous { turns, reading }) => {
                assert!((turns - 0.45).abs() < 1e-3);
                assert!((reading - (-1.5 + 0.45 * turn)).abs() < 1e-6);
            }
            other => panic!("{other:?}"),
        }
    }
}
