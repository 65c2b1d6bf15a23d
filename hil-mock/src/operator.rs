//! The scripted operator: a person's hand on the leader arm.
//!
//! The hand is an impedance on the leader's tool point: a spring–damper pulls it toward a
//! target that moves through the task's waypoints along minimum-jerk segments, a rotational
//! spring keeps the gripper pointing down, and the grip is a spring toward the commanded
//! gripper angle with a torque cap. The output is the torque the hand applies to each leader
//! joint (`Jᵀ·wrench`); the leader's motor torques act against the same joints, so forces
//! reflected from the follower push the hand off its path — the operator "feels" them.
//!
//! The script's clock starts when the boards are armed, and the hand holds the start pose for
//! [`WAIT_FOR_HOST_S`] before the task's own start delay: a person at the leader waits for the
//! host's safe start to end (and so its recording to begin), so a demonstration starts at rest
//! — where every execution of a learned model starts — instead of mid-reach.
//!
//! Human-like variability (seeded): a start delay, each segment's duration, each waypoint's
//! placement (waypoints at the same x, y share one offset, so a descent stays straight), a
//! sideways bow of each segment, and the grip strength and hand stiffness.

use nalgebra::{Point3, Vector3};
use robot::chain::Frames;
use robot::{Chain, Robot};

use crate::task::{GripperCommand, Hand, Task};
use crate::world::rng::SeededRng;

/// How long the hand holds the start pose after the boards are armed, s: the host's safe start
/// (alignment, immediate from the common start pose, then its 0.5 s coupling ramp) with 0.2 s
/// to spare. Measured before: with the task's start delay alone (0–0.3 s) every recorded
/// right-to-left demonstration began with the follower already moving at 0.15–0.5 rad/s.
pub const WAIT_FOR_HOST_S: f64 = 0.7;

/// One minimum-jerk segment of the hand's target.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Segment {
    /// Start time, s.
    pub start: f64,
    /// End time, s.
    pub end: f64,
    /// Tool-point target at the start, m.
    pub from: Vector3<f64>,
    /// Tool-point target at the end, m.
    pub to: Vector3<f64>,
    /// Peak sideways deviation in the middle of the segment, m.
    pub bow: Vector3<f64>,
    /// Gripper angle target at the start, rad.
    pub grip_from: f64,
    /// Gripper angle target at the end, rad.
    pub grip_to: f64,
}

/// The operator's target at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HandTarget {
    /// Tool-point position, m.
    pub position: Vector3<f64>,
    /// Gripper angle, rad.
    pub gripper: f64,
}

/// A scripted operator for one episode.
#[derive(Debug, Clone)]
pub struct Operator {
    chain: Chain,
    frames: Frames,
    base_link: usize,
    gripper_joint: usize,
    tool_point: Vector3<f64>,
    hand: Hand,
    segments: Vec<Segment>,
    torques: Vec<f64>,
}

fn min_jerk(s: f64) -> f64 {
    let s = s.clamp(0.0, 1.0);
    s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)
}

impl Operator {
    /// The operator of `task` on `robot` (which must have a gripper), its variability drawn
    /// from `seed`. Returns `None` for a robot without a gripper.
    pub fn new(robot: &Robot, task: &Task, seed: u64) -> Option<Operator> {
        let spec = robot.gripper.as_ref()?;
        let gripper_joint = robot.gripper_joint()?;
        let chain = Chain::from_robot(robot);
        let mut rng = SeededRng::new(seed, 0x09e7_a70e);
        let v = task.operator.variability;
        let mut hand = task.operator.hand;
        let strength = rng.uniform(1.0 - v.grip, 1.0 + v.grip);
        hand.grip_torque_max *= strength;
        let stiffness = rng.uniform(1.0 - v.grip, 1.0 + v.grip);
        hand.stiffness *= stiffness;
        hand.damping *= stiffness.sqrt();

        let angle = |c: GripperCommand| match c {
            GripperCommand::Open => spec.open_position,
            GripperCommand::Close => spec.closed_position,
        };
        let mut segments = Vec::with_capacity(task.operator.waypoints.len());
        let mut t = WAIT_FOR_HOST_S + rng.uniform(0.0, v.start_delay);
        let mut from = Vector3::from(task.operator.start);
        let mut grip_from = spec.open_position;
        let mut prev_time = 0.0;
        let mut prev_xy: Option<[f64; 2]> = None;
        let mut offset = Vector3::zeros();
        for w in &task.operator.waypoints {
            let xy = [w.position[0], w.position[1]];
            let same_place = prev_xy.is_some_and(|p| (p[0] - xy[0]).hypot(p[1] - xy[1]) < 1e-3);
            if !same_place {
                offset = Vector3::new(rng.normal() * v.position, rng.normal() * v.position, 0.0);
            }
            prev_xy = Some(xy);
            let to = Vector3::from(w.position) + offset;
            let duration = (w.time - prev_time) * rng.uniform(1.0 - v.timing, 1.0 + v.timing);
            let dir = to - from;
            let horizontal = Vector3::new(dir.x, dir.y, 0.0);
            let side = if horizontal.norm() > 1e-6 {
                Vector3::new(-horizontal.y, horizontal.x, 0.0).normalize()
            } else {
                Vector3::zeros()
            };
            let bow = side * (rng.normal() * v.path);
            let grip_to = angle(w.gripper);
            segments.push(Segment {
                start: t,
                end: t + duration,
                from,
                to,
                bow,
                grip_from,
                grip_to,
            });
            t += duration;
            from = to;
            grip_from = grip_to;
            prev_time = w.time;
        }
        let n = chain.len();
        Some(Operator {
            frames: Frames::new(n),
            chain,
            base_link: gripper_joint.saturating_sub(1),
            gripper_joint,
            tool_point: Vector3::from(spec.tool_point),
            hand,
            segments,
            torques: vec![0.0; n],
        })
    }

    /// The planned segments.
    pub fn segments(&self) -> &[Segment] {
        &self.segments
    }

    /// The hand's parameters after variability.
    pub fn hand(&self) -> &Hand {
        &self.hand
    }

    /// When the last segment ends, s.
    pub fn end_time(&self) -> f64 {
        self.segments.last().map_or(0.0, |s| s.end)
    }

    /// The hand's target at time `t`, s.
    pub fn target(&self, t: f64) -> HandTarget {
        let seg = self
            .segments
            .iter()
            .find(|s| t < s.end)
            .or(self.segments.last());
        let Some(seg) = seg else {
            return HandTarget {
                position: Vector3::zeros(),
                gripper: 0.0,
            };
        };
        let span = (seg.end - seg.start).max(1e-9);
        let s = ((t - seg.start) / span).clamp(0.0, 1.0);
        let sigma = min_jerk(s);
        HandTarget {
            position: seg.from
                + (seg.to - seg.from) * sigma
                + seg.bow * (std::f64::consts::PI * s).sin(),
            gripper: seg.grip_from + (seg.grip_to - seg.grip_from) * sigma,
        }
    }

    /// The torques (N·m) the hand applies to each leader joint at time `t` given the leader's
    /// joint angles `q` (rad) and velocities `qd` (rad/s), indexed like the robot's joints.
    pub fn hand_torques(&mut self, t: f64, q: &[f64], qd: &[f64]) -> &[f64] {
        let target = self.target(t);
        self.chain.forward(q, &mut self.frames);
        let pose = self.frames.link[self.base_link];
        let x = pose.transform_point(&Point3::from(self.tool_point)).coords;
        let jac = self.chain.jacobian(&self.frames, self.base_link, &x);
        let mut v = Vector3::zeros();
        let mut w = Vector3::zeros();
        for (j, rate) in qd.iter().enumerate().take(self.base_link + 1) {
            v += jac.fixed_view::<3, 1>(0, j) * *rate;
            w += jac.fixed_view::<3, 1>(3, j) * *rate;
        }
        let h = &self.hand;
        let force = (target.position - x) * h.stiffness - v * h.damping;
        let down = -Vector3::z();
        let axis = pose.rotation * Vector3::z();
        let moment = axis.cross(&down) * h.rotational_stiffness - w * h.rotational_damping;
        self.torques.iter_mut().for_each(|t| *t = 0.0);
        for j in 0..=self.base_link {
            self.torques[j] = jac.fixed_view::<3, 1>(0, j).dot(&force)
                + jac.fixed_view::<3, 1>(3, j).dot(&moment);
        }
        let g = self.gripper_joint;
        let grip = h.grip_stiffness * (target.gripper - q[g]) - h.grip_damping * qd[g];
        self.torques[g] = grip.clamp(-h.grip_torque_max, h.grip_torque_max);
        for (i, j) in self.chain.joints.iter().enumerate() {
            if j.locked.is_some() {
                self.torques[i] = 0.0;
            }
        }
        &self.torques
    }
}
