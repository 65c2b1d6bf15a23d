//! One robot state per tick: every board's telemetry assembled into per-arm vectors in the
//! robot's active-joint order, and the commands split back per board.

use protocol::{Command, JointCommand, JointState, Joints};
use robot::Robot;

/// Where each active joint of an arm lives: board and index on that board.
#[derive(Debug, Clone, PartialEq)]
pub struct ArmLayout {
    /// Robot joint indices of the active joints, in order (the state's order).
    pub active: Vec<usize>,
    /// Active joint names, same order.
    pub names: Vec<String>,
    /// Per board (ordered by id): its id and, per board joint, the active-joint index.
    pub boards: Vec<(u8, Vec<usize>)>,
    /// Full-chain joint count (locked joints included).
    pub chain_len: usize,
    /// Locked joints: (robot joint index, angle, rad).
    pub locked: Vec<(usize, f64)>,
}

impl ArmLayout {
    /// The layout the robot description gives.
    pub fn of(robot: &Robot) -> ArmLayout {
        let active = robot.active_joints();
        let names = active
            .iter()
            .map(|&i| robot.joints[i].name.clone())
            .collect();
        let boards = robot
            .boards()
            .into_iter()
            .map(|b| {
                let idx = b
                    .joints
                    .iter()
                    .filter_map(|j| active.iter().position(|a| a == j))
                    .collect();
                (b.id, idx)
            })
            .collect();
        let locked = robot
            .joints
            .iter()
            .enumerate()
            .filter(|(_, j)| j.locked)
            .map(|(i, j)| (i, j.lock_position))
            .collect();
        ArmLayout {
            active,
            names,
            boards,
            chain_len: robot.joints.len(),
            locked,
        }
    }

    /// Active joint count J.
    pub fn joints(&self) -> usize {
        self.active.len()
    }

    /// Position of board `id` in [`ArmLayout::boards`].
    pub fn board_slot(&self, id: u8) -> Option<usize> {
        self.boards.iter().position(|(b, _)| *b == id)
    }

    /// Full-chain angles (locked joints at their lock angle) from active-joint angles, rad.
    pub fn chain_angles(&self, theta: &[f32], out: &mut Vec<f64>) {
        out.clear();
        out.resize(self.chain_len, 0.0);
        for (k, &i) in self.active.iter().enumerate() {
            out[i] = f64::from(theta.get(k).copied().unwrap_or(0.0));
        }
        for &(i, q) in &self.locked {
            out[i] = q;
        }
    }

    /// The command frame of board slot `slot` from per-active-joint commands.
    pub fn board_command(&self, slot: usize, joints: &[JointCommand]) -> Command {
        let mut v = Joints::new();
        if let Some((_, idx)) = self.boards.get(slot) {
            for &k in idx {
                let _ = v.push(joints.get(k).copied().unwrap_or_default());
            }
        }
        Command { joints: v }
    }
}

/// One arm's state at one tick, per active joint: θ (rad), ω (rad/s), τ (N·m, reaction
/// torque estimate).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ArmState {
    /// Angles, rad.
    pub theta: Vec<f32>,
    /// Angular velocities, rad/s.
    pub omega: Vec<f32>,
    /// Reaction torques, N·m.
    pub tau: Vec<f32>,
}

impl ArmState {
    /// A zero state of `j` joints.
    pub fn zeros(j: usize) -> ArmState {
        ArmState {
            theta: vec![0.0; j],
            omega: vec![0.0; j],
            tau: vec![0.0; j],
        }
    }

    /// Writes board joints' telemetry into the active-joint slots `idx`.
    pub fn set_board(&mut self, idx: &[usize], joints: &[JointState]) {
        for (&k, s) in idx.iter().zip(joints) {
            if k < self.theta.len() {
                self.theta[k] = s.position;
                self.omega[k] = s.velocity;
                self.tau[k] = s.torque;
            }
        }
    }

    /// `[θ × J, ω × J, τ × J]`, the dataset's state layout.
    pub fn write_flat(&self, out: &mut Vec<f32>) {
        out.clear();
        out.extend_from_slice(&self.theta);
        out.extend_from_slice(&self.omega);
        out.extend_from_slice(&self.tau);
    }

    /// Sets every channel to `from + a·(to − from)` (`a` = 0 gives `from`, 1 gives `to`).
    pub fn set_between(&mut self, from: &ArmState, to: &ArmState, a: f32) {
        let pairs = [
            (&mut self.theta, &from.theta, &to.theta),
            (&mut self.omega, &from.omega, &to.omega),
            (&mut self.tau, &from.tau, &to.tau),
        ];
        for (out, from, to) in pairs {
            for ((o, f), t) in out.iter_mut().zip(from).zip(to) {
                *o = f + a * (t - f);
            }
        }
    }
}
