//! The robot description and robot-generic arm math.
//!
//! - [`Robot`]: the description file (TOML) — joints, kinematics, inertials, gains, limits,
//!   motors, plant friction, gripper geometry, the joint → board → port mapping and the
//!   link's baud rate ([`LinkSettings`]) — loaded with [`Robot::load`] and validated with
//!   errors naming file, field and value.
//! - [`Robot::board_configs`]: the [`protocol::BoardConfig`] each board is sent.
//! - [`Chain`]: serial-chain kinematics and dynamics built from a [`Robot`]: forward
//!   kinematics, Jacobians, mass matrix, recursive Newton–Euler (gravity, Coriolis), and a
//!   damped-least-squares IK. The host uses it for gravity compensation, the rig for physics.
#![deny(missing_docs)]

pub mod boards;
pub mod chain;
pub mod description;
pub mod dynamics;
pub mod error;
pub mod ik;
mod validate;

pub use boards::{BoardInfo, RIG_PORT};
pub use chain::{Body, Chain, ChainJoint};
pub use description::{Gripper, Homing, Joint, LinkSettings, Robot};
pub use error::RobotError;
pub use validate::MAX_ROBOT_JOINTS;

use std::path::Path;

/// Standard gravity, m/s².
pub const GRAVITY: f64 = 9.80665;

impl Robot {
    /// Reads, parses and validates a robot description file.
    pub fn load(path: impl AsRef<Path>) -> Result<Robot, RobotError> {
        let path = path.as_ref();
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| RobotError::Io {
            file: file.clone(),
            source,
        })?;
        Robot::from_toml_str(&text, &file)
    }

    /// Parses and validates a description from text; `source` names it in errors.
    pub fn from_toml_str(text: &str, source: &str) -> Result<Robot, RobotError> {
        let mut robot: Robot = toml::from_str(text).map_err(|e| RobotError::Parse {
            file: source.to_string(),
            message: e.to_string(),
        })?;
        robot.source = source.to_string();
        validate::validate(&robot)?;
        Ok(robot)
    }

    /// Indices of the joints that move (not locked), in chain order.
    pub fn active_joints(&self) -> Vec<usize> {
        (0..self.joints.len())
            .filter(|&i| !self.joints[i].locked)
            .collect()
    }

    /// Index of a joint by name.
    pub fn joint_index(&self, name: &str) -> Option<usize> {
        self.joints.iter().position(|j| j.name == name)
    }

    /// Index of the gripper joint, if the robot has a gripper.
    pub fn gripper_joint(&self) -> Option<usize> {
        self.gripper
            .as_ref()
            .and_then(|g| self.joint_index(&g.joint))
    }

    /// Home pose: `home` for active joints, `lock_position` for locked ones, rad.
    pub fn home_positions(&self) -> Vec<f64> {
        self.joints
            .iter()
            .map(|j| if j.locked { j.lock_position } else { j.home })
            .collect()
    }
}
