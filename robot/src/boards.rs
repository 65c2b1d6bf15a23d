//! The joint → board → port mapping and the [`protocol::BoardConfig`] each board is sent.

use protocol::{
    BoardConfig, HomingJoint, HomingRequest, JointConfig, JointDynamics, JointLimits, MotorConfig,
    ReferenceMode, ServoGains, TimeoutAction,
};

use crate::description::{Joint, Reference, Robot};

/// Port name meaning "the in-process emulated rig".
pub const RIG_PORT: &str = "rig";

/// What `hpm home` sends for one joint: its board and the request.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointHoming {
    /// Index into [`Robot::joints`].
    pub joint: usize,
    /// Board id.
    pub board: u8,
    /// The Home request (the joint's index on its board and its search).
    pub request: HomingRequest,
}

/// One board of the arm: which joints it drives, in the board's joint order.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BoardInfo {
    /// Board id (frame header).
    pub id: u8,
    /// Port as written (may contain `{arm}`; see [`BoardInfo::port_for`]): the joints' own
    /// `port`, else `[link] port`; `None` when the file gives neither.
    pub port: Option<String>,
    /// Indices into [`Robot::joints`], in the board's joint order.
    pub joints: Vec<usize>,
}

impl BoardInfo {
    /// The port of this board on the given arm (`"leader"` or `"follower"`): `{arm}` in the
    /// port name is replaced by the arm's name; `None` when the file gives no port.
    pub fn port_for(&self, arm: &str) -> Option<String> {
        self.port.as_ref().map(|p| p.replace("{arm}", arm))
    }

    /// Whether the file puts the board on the in-process emulated rig (port `"rig"`).
    pub fn is_rig(&self) -> bool {
        self.port.as_deref() == Some(RIG_PORT)
    }

    /// The field that gives (or would give) this board's port: `joints[i].port` of its
    /// first joint.
    pub fn port_field(&self) -> String {
        format!("joints[{}].port", self.joints.first().copied().unwrap_or(0))
    }
}

impl Robot {
    /// The homing search of every joint with a `homing` section, board by board in chain
    /// order (a board's joints one after the other, as its firmware homes them).
    pub fn homing_requests(&self) -> Vec<JointHoming> {
        let mut out = Vec::new();
        for board in self.boards() {
            for (on_board, &i) in board.joints.iter().enumerate() {
                let j = &self.joints[i];
                let Some(h) = &j.homing else {
                    continue;
                };
                out.push(JointHoming {
                    joint: i,
                    board: board.id,
                    request: HomingRequest {
                        joint: on_board as u8,
                        search: HomingJoint {
                            direction: h.direction,
                            velocity: h.velocity as f32,
                            torque: h.torque as f32,
                            stop_position: h.stop_position as f32,
                            travel_max: h.travel(&j.limits) as f32,
                        },
                    },
                });
            }
        }
        out
    }

    /// Board id and port of every joint, in chain order (id `None` for a locked joint; port
    /// the joint's own, else `[link] port`, else `None`). Unset ids default to one board per
    /// active joint, numbered 1, 2, … in chain order.
    pub fn joint_boards(&self) -> Vec<(Option<u8>, Option<String>)> {
        let mut next_default: u8 = 0;
        self.joints
            .iter()
            .map(|j| {
                if j.locked {
                    return (None, None);
                }
                next_default = next_default.saturating_add(1);
                let id = j.board.unwrap_or(next_default);
                let port = j.port.clone().or_else(|| self.link.port.clone());
                (Some(id), port)
            })
            .collect()
    }

    /// The boards of the arm, ordered by id.
    pub fn boards(&self) -> Vec<BoardInfo> {
        let mut boards: Vec<BoardInfo> = Vec::new();
        for (i, (id, port)) in self.joint_boards().into_iter().enumerate() {
            let Some(id) = id else { continue };
            match boards.iter_mut().find(|b| b.id == id) {
                Some(b) => b.joints.push(i),
                None => boards.push(BoardInfo {
                    id,
                    port,
                    joints: vec![i],
                }),
            }
        }
        boards.sort_by_key(|b| b.id);
        boards
    }

    /// The configuration each board is sent, ordered by board id. Values are the file's,
    /// narrowed to f32; the firmware validates them again.
    pub fn board_configs(&self) -> Vec<(u8, BoardConfig)> {
        self.boards()
            .into_iter()
            .map(|b| {
                let mut joints = protocol::Joints::new();
                for &i in &b.joints {
                    // Validation guarantees at most MAX_JOINTS joints per board.
                    if joints.push(joint_config(&self.joints[i])).is_err() {
                        break;
                    }
                }
                (b.id, self.board_config(joints))
            })
            .collect()
    }

    /// [`LinkSettings::missed_cycles_limit`](crate::LinkSettings::missed_cycles_limit) as
    /// given, else its default for this file's servo rate and telemetry decimation, servo
    /// cycles.
    pub fn missed_cycles_limit(&self) -> u32 {
        self.link.missed_cycles_limit.unwrap_or_else(|| {
            crate::LinkSettings::default_missed_cycles(
                self.boards.servo_hz,
                self.boards.telemetry_decimation,
            )
        })
    }

    fn board_config(&self, joints: protocol::Joints<JointConfig>) -> BoardConfig {
        let s = &self.boards;
        BoardConfig {
            servo_hz: s.servo_hz,
            telemetry_decimation: s.telemetry_decimation,
            diagnostics_decimation: s.diagnostics_decimation,
            watchdog_timeout_ms: s.watchdog_timeout_ms,
            timeout_action: TimeoutAction {
                damping: s.timeout_action.damping as f32,
                torque_limit: s.timeout_action.torque_limit as f32,
            },
            reference: match s.reference {
                Reference::Hold => ReferenceMode::Hold,
                Reference::Interpolate => ReferenceMode::Interpolate,
            },
            bus_voltage_min: s.bus_voltage_min as f32,
            bus_voltage_max: s.bus_voltage_max as f32,
            joints,
        }
    }
}

/// One joint's [`JointConfig`] from its description.
pub fn joint_config(j: &Joint) -> JointConfig {
    let (c, l, m) = (&j.control, &j.limits, &j.motor);
    JointConfig {
        gains: ServoGains {
            kp: c.kp as f32,
            kd: c.kd as f32,
            kf: c.kf as f32,
            observer_cutoff: c.observer_cutoff as f32,
            velocity_cutoff: c.velocity_cutoff as f32,
        },
        dynamics: JointDynamics {
            inertia: c.inertia as f32,
            viscous: c.viscous as f32,
            coulomb: c.coulomb as f32,
        },
        limits: JointLimits {
            position_min: l.position_min as f32,
            position_max: l.position_max as f32,
            velocity_max: l.velocity_max as f32,
            torque_max: l.torque_max as f32,
            current_max: l.current_max as f32,
            tracking_error_max: l.tracking_error_max as f32,
        },
        motor: MotorConfig {
            pole_pairs: m.pole_pairs,
            resistance: m.resistance as f32,
            inductance: m.inductance as f32,
            torque_constant: m.torque_constant as f32,
            gear_ratio: m.gear_ratio as f32,
            direction: m.direction,
            encoder_offset: m.encoder_offset as f32,
            joint_offset: m.joint_offset as f32,
            current_bandwidth: m.current_bandwidth as f32,
        },
    }
}
