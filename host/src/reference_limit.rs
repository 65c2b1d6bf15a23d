//! Limits on a planner's virtual leader before it reaches the follower's bilateral law.
//!
//! A planner predicts the leader state once per model period (tens of servo ticks); off its
//! training data a prediction can jump far from the last one. Sent as it is, such a jump
//! is a step in the follower's position reference that the board answers with a full-torque
//! lunge and, past its tracking limit, a latched TrackingError. Here the virtual leader
//! follows the prediction at most `speed` rad/s per joint and stays inside the joint's
//! position and torque limits of the robot description; a prediction within those limits
//! passes unchanged (a slow, in-range motion is not altered).

use crate::state::{ArmLayout, ArmState};
use robot::Robot;

/// Share of the board's over-speed trip (`limits.velocity_max`) the virtual leader may move
/// at: the follower lags its reference, so the reference must stay clear of the trip.
pub const SPEED_SHARE_OF_TRIP: f32 = 0.5;

/// Distance the virtual leader keeps from each joint's position limits (the board's
/// JointLimit trip), rad: a follower led to the very limit overshoots it and latches a fault.
pub const POSITION_MARGIN: f32 = 0.05;

/// A planner's reference may move this many times faster than the demonstrations did.
pub const DEMONSTRATED_SPEED_MARGIN: f32 = 1.5;

/// Lowest speed limit the demonstrations can set, rad/s (a joint the operator hardly moved
/// must still be able to follow a small correction).
pub const MIN_REFERENCE_SPEED: f32 = 0.3;

/// Per-joint limits of the virtual leader (active joints, in the state's order).
#[derive(Debug, Clone, PartialEq)]
pub struct ReferenceLimit {
    /// Largest reference speed, rad/s.
    pub speed: Vec<f32>,
    /// Position range, rad (inside the trip range by [`POSITION_MARGIN`]).
    pub position: Vec<(f32, f32)>,
    /// Largest |reaction torque| passed on, N·m.
    pub torque: Vec<f32>,
    /// Servo period, s.
    pub dt: f32,
    /// Servo ticks in which some joint's reference was slowed by its speed limit.
    pub slowed_ticks: u64,
}

impl ReferenceLimit {
    /// The limits the robot description gives its active joints: speed
    /// [`SPEED_SHARE_OF_TRIP`] of each joint's over-speed trip, position
    /// [`POSITION_MARGIN`] inside its range.
    pub fn for_robot(robot: &Robot) -> ReferenceLimit {
        let layout = ArmLayout::of(robot);
        let limits = layout
            .active
            .iter()
            .map(|&i| &robot.joints[i].limits)
            .collect::<Vec<_>>();
        ReferenceLimit {
            speed: limits
                .iter()
                .map(|l| SPEED_SHARE_OF_TRIP * l.velocity_max as f32)
                .collect(),
            position: limits
                .iter()
                .map(|l| {
                    let (lo, hi) = (l.position_min as f32, l.position_max as f32);
                    let margin = POSITION_MARGIN.min(0.25 * (hi - lo));
                    (lo + margin, hi - margin)
                })
                .collect(),
            torque: limits.iter().map(|l| l.torque_max as f32).collect(),
            dt: 1.0 / robot.boards.servo_hz as f32,
            slowed_ticks: 0,
        }
    }

    /// Lowers each joint's speed limit to [`DEMONSTRATED_SPEED_MARGIN`] × the fastest speed
    /// the demonstrations show for it (`demonstrated`, rad/s, as a model stores it), but not
    /// below [`MIN_REFERENCE_SPEED`]: a planner need not move faster than the operator did,
    /// and a follower lagging a faster reference passes its tracking trip. An empty list (a
    /// model from before) or one of another length changes nothing.
    pub fn with_demonstrated_speed(mut self, demonstrated: &[f32]) -> ReferenceLimit {
        if demonstrated.len() == self.speed.len() {
            for (v, &d) in self.speed.iter_mut().zip(demonstrated) {
                if d.is_finite() {
                    *v = v.min((DEMONSTRATED_SPEED_MARGIN * d).max(MIN_REFERENCE_SPEED));
                }
            }
        }
        self
    }

    /// One servo tick: moves `leader` towards `target` within the limits.
    pub fn step(&mut self, target: &ArmState, leader: &mut ArmState) {
        let mut slowed = false;
        for k in 0..leader.theta.len() {
            let (lo, hi) = self.position[k];
            let v = self.speed[k];
            let step = v * self.dt;
            let want = target.theta[k].clamp(lo, hi);
            let delta = want - leader.theta[k];
            slowed |= delta.abs() > step;
            leader.theta[k] += delta.clamp(-step, step);
            leader.omega[k] = target.omega[k].clamp(-v, v);
            let t = self.torque[k];
            leader.tau[k] = target.tau[k].clamp(-t, t);
        }
        self.slowed_ticks += u64::from(slowed);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn limit() -> ReferenceLimit {
        ReferenceLimit {
            speed: vec![2.0, 10.0],
            position: vec![(-1.0, 1.0), (-3.0, 3.0)],
            torque: vec![4.0, 4.0],
            dt: 1e-3,
            slowed_ticks: 0,
        }
    }

    fn state(theta: [f32; 2], omega: [f32; 2], tau: [f32; 2]) -> ArmState {
        ArmState {
            theta: theta.to_vec(),
            omega: omega.to_vec(),
            tau: tau.to_vec(),
        }
    }

    #[test]
    fn a_jump_is_followed_at_the_speed_limit() {
        let mut l = limit();
        let mut leader = state([0.0, 0.0], [0.0; 2], [0.0; 2]);
        let target = state([0.5, 0.005], [0.0; 2], [0.0; 2]);
        for _ in 0..100 {
            l.step(&target, &mut leader);
        }
        // Joint 0: 100 ticks at 2 rad/s = 0.2 rad of the 0.5 rad jump; joint 1 arrived.
        assert!((leader.theta[0] - 0.2).abs() < 1e-5, "{}", leader.theta[0]);
        assert_eq!(leader.theta[1], 0.005);
        assert_eq!(l.slowed_ticks, 100);
        for _ in 0..200 {
            l.step(&target, &mut leader);
        }
        assert!((leader.theta[0] - 0.5).abs() < 1e-5, "{}", leader.theta[0]);
        // 0.5 rad at 2 mrad per tick: slowed for the first 249 ticks, on target from 250.
        assert!((249..=250).contains(&l.slowed_ticks), "{}", l.slowed_ticks);
    }

    #[test]
    fn demonstrations_lower_the_speed_limit_within_bounds() {
        let l = limit().with_demonstrated_speed(&[1.0, 0.01]);
        assert_eq!(l.speed, vec![1.5, MIN_REFERENCE_SPEED]);
        let faster = limit().with_demonstrated_speed(&[5.0, 20.0]);
        assert_eq!(
            faster.speed,
            vec![2.0, 10.0],
            "never above the robot's own limit"
        );
        assert_eq!(limit().with_demonstrated_speed(&[]).speed, limit().speed);
    }

    #[test]
    fn in_limit_motion_passes_unchanged_and_limits_clamp() {
        let mut l = limit();
        let mut leader = state([0.1, -0.2], [0.0; 2], [0.0; 2]);
        let target = state([0.1005, -0.2], [1.5, -4.0], [3.0, -1.0]);
        l.step(&target, &mut leader);
        assert_eq!(leader, target);
        assert_eq!(l.slowed_ticks, 0);
        let wild = state([5.0, -0.2], [50.0, -40.0], [9.0, -9.0]);
        let mut leader = state([0.9995, -0.2], [0.0; 2], [0.0; 2]);
        l.step(&wild, &mut leader);
        assert_eq!(leader.theta, vec![1.0, -0.2]);
        assert_eq!(leader.omega, vec![2.0, -10.0]);
        assert_eq!(leader.tau, vec![4.0, -4.0]);
    }
}
