//! The robot description file, as data.
//!
//! One TOML file describes one arm: its joints in chain order (base → tip), each with
//! kinematics, the inertial of the link it moves, the nominal control parameters, limits,
//! motor, emulated-plant friction and its board/port, plus board-level settings, the serial
//! link's baud rate and the gripper geometry. The rig, the firmware configuration (through
//! [`Robot::board_configs`](crate::Robot::board_configs)) and the host all read the same file.
//!
//! Units: m, rad, kg, kg·m², N·m, N·m/(rad/s), A, V, Ω, H, Hz, rad/s, ms, bit/s as the field
//! says.
//!
//! A joint with `locked = true` stays in the file (it is part of the kinematic chain and
//! keeps its gains so it can be unlocked by editing one line), but it has no board: the rig
//! holds it rigidly at `lock_position`, the host leaves it out of the learning state, and
//! [`Robot::board_configs`](crate::Robot::board_configs) skips it.

use serde::Deserialize;

/// A whole robot description (one arm; the leader and follower are two copies of it).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Robot {
    /// Short name, e.g. `crane-x7`.
    pub name: String,
    /// Free text for people.
    #[serde(default)]
    pub description: String,
    /// Settings shared by every board of the arm.
    pub boards: BoardSettings,
    /// The serial link to the boards; absent: [`LinkSettings::default`].
    #[serde(default)]
    pub link: LinkSettings,
    /// Gripper geometry (fingers, pads, tool point); absent for an arm without a gripper.
    #[serde(default)]
    pub gripper: Option<Gripper>,
    /// Joints in chain order: `joints[i]`'s parent link is `joints[i-1]`'s link (the base for
    /// `joints[0]`).
    pub joints: Vec<Joint>,
    /// Where this description came from (file path or a label); set by the loader.
    #[serde(skip)]
    pub source: String,
}

/// Board-level settings ([`protocol::BoardConfig`] minus the joints).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoardSettings {
    /// Joint servo rate, Hz.
    pub servo_hz: u32,
    /// Send telemetry every this many servo ticks.
    #[serde(default = "one")]
    pub telemetry_decimation: u16,
    /// Send diagnostics every this many servo ticks.
    pub diagnostics_decimation: u16,
    /// Watchdog timeout while energised, ms.
    pub watchdog_timeout_ms: u16,
    /// What the latched Timeout mode does.
    pub timeout_action: TimeoutSettings,
    /// How streamed references are used between host updates.
    #[serde(default)]
    pub reference: Reference,
    /// Nominal DC bus (supply) voltage, V; what the emulated rig feeds its inverters.
    pub bus_voltage: f64,
    /// Under-voltage fault threshold, V.
    pub bus_voltage_min: f64,
    /// Over-voltage fault threshold, V.
    pub bus_voltage_max: f64,
}

fn one() -> u16 {
    1
}

/// The serial link between the host and every board of the arm (`[link]` in the file).
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LinkSettings {
    /// UART baud rate, bit/s (8N1: 10 bits on the line per byte). It must be the rate the
    /// boards' firmware runs its UART at; the host opens serial devices at it unless
    /// `hpm --baud` overrides it. Ptys, TCP (QEMU) and the in-process rig ignore it.
    /// Absent: [`LinkSettings::DEFAULT_BAUD`].
    pub baud: u32,
    /// Port of every board whose joints name none (`{arm}` becomes `leader` or
    /// `follower`; `"rig"`: the in-process emulated rig). Absent: such a board has no port,
    /// and the host refuses to reach it on hardware (it needs `--leader-ports` /
    /// `--follower-ports`, or `hpm --rig` for the emulated rig).
    pub port: Option<String>,
    /// Servo cycles in a row a board may send no telemetry (while the other boards run on)
    /// before the host counts it lost and stops both arms. At least 2 telemetry periods
    /// (`2 × boards.telemetry_decimation`), at most 1 s of cycles (`boards.servo_hz`).
    /// Absent: [`LinkSettings::DEFAULT_MISSED_MS`] of cycles ([`Robot::missed_cycles_limit`]).
    pub missed_cycles_limit: Option<u32>,
}

impl LinkSettings {
    /// The link rate every board boots with until another is stored in its settings
    /// (`DEFAULT_BAUD` in `firmware/src/settings.rs`; a test checks they agree), bit/s.
    pub const DEFAULT_BAUD: u32 = 2_000_000;

    /// Default [`LinkSettings::missed_cycles_limit`] as time, ms: 20 servo cycles at 1 kHz.
    pub const DEFAULT_MISSED_MS: u32 = 20;

    /// The default [`LinkSettings::missed_cycles_limit`] at `servo_hz` with telemetry every
    /// `telemetry_decimation` cycles: [`LinkSettings::DEFAULT_MISSED_MS`] of servo cycles
    /// (rounded up), but at least two telemetry periods.
    pub fn default_missed_cycles(servo_hz: u32, telemetry_decimation: u16) -> u32 {
        let cycles = (u64::from(servo_hz) * u64::from(Self::DEFAULT_MISSED_MS)).div_ceil(1000);
        let floor = 2 * u64::from(telemetry_decimation.max(1));
        cycles.max(floor).min(u64::from(u32::MAX)) as u32
    }
}

impl Default for LinkSettings {
    fn default() -> Self {
        LinkSettings {
            baud: LinkSettings::DEFAULT_BAUD,
            port: None,
            missed_cycles_limit: None,
        }
    }
}

/// Latched Timeout behaviour.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TimeoutSettings {
    /// Zero-velocity damping, N·m/(rad/s).
    pub damping: f64,
    /// Largest torque Timeout may apply, N·m.
    pub torque_limit: f64,
}

/// [`protocol::ReferenceMode`] as written in the file (`"hold"` or `"interpolate"`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Reference {
    /// Use the latest command as it is.
    #[default]
    Hold,
    /// Extrapolate the position with the commanded velocity.
    Interpolate,
}

/// One joint and the link it moves.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Joint {
    /// Unique name.
    pub name: String,
    /// Mechanically locked: no board, held at `lock_position` (see the module docs).
    #[serde(default)]
    pub locked: bool,
    /// Angle a locked joint is held at, rad.
    #[serde(default)]
    pub lock_position: f64,
    /// Resting angle used as the start of IK and as the power-on pose, rad.
    #[serde(default)]
    pub home: f64,
    /// Board id (1..=254) that drives this joint; default: one board per active joint,
    /// numbered 1, 2, … in chain order.
    #[serde(default)]
    pub board: Option<u8>,
    /// Serial port of that board: a device path (`/dev/ttyACM0`, may contain `{arm}`, which
    /// becomes `leader` or `follower`) or `rig` for the in-process emulated rig. Absent:
    /// `[link] port`, else none (the host then needs the port from its command line).
    #[serde(default)]
    pub port: Option<String>,
    /// Where the joint sits and how it turns.
    pub kinematics: Kinematics,
    /// Inertial of the link this joint moves (the child link).
    pub link: Link,
    /// Nominal parameters of the joint controller.
    pub control: Control,
    /// Safety limits.
    pub limits: Limits,
    /// Motor, gear and current loop.
    pub motor: Motor,
    /// The emulated plant's true joint friction (the rig's physics; the controller's model is
    /// in `control`).
    pub plant: Plant,
    /// How `hpm home` finds the joint's angle behind its gear by a hard-stop search; absent:
    /// the joint is not homed (an absolute encoder, or a pose known at power-up).
    #[serde(default)]
    pub homing: Option<Homing>,
}

/// A joint's hard-stop search (see `protocol::HomingRequest`).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Homing {
    /// Which way the joint moves to its stop: +1 (increasing angle) or −1.
    pub direction: i8,
    /// Search speed, rad/s.
    pub velocity: f64,
    /// Largest torque the search applies, N·m (≤ `limits.torque_max`, and at least twice
    /// the joint's friction and gravity load there, or friction stops it early).
    pub torque: f64,
    /// Joint angle at the hard stop while pushing with `torque`, rad (measured once: the
    /// reading `hpm home` prints after homing a joint whose angle was right at power-up).
    pub stop_position: f64,
    /// Longest search travel, rad; default: the whole range (`position_max − position_min`)
    /// plus 0.2 rad.
    #[serde(default)]
    pub travel_max: Option<f64>,
}

impl Homing {
    /// The travel limit, rad, for a joint with `limits`.
    pub fn travel(&self, limits: &Limits) -> f64 {
        self.travel_max
            .unwrap_or(limits.position_max - limits.position_min + 0.2)
    }
}

/// Joint placement: a fixed transform from the parent link frame, then a rotation about
/// `axis` by the joint angle.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Kinematics {
    /// Joint origin in the parent link frame, m.
    pub origin_xyz: [f64; 3],
    /// Joint origin orientation (roll, pitch, yaw about fixed x, y, z as in URDF), rad.
    #[serde(default)]
    pub origin_rpy: [f64; 3],
    /// Rotation axis in the joint frame (normalised when loaded; must not be zero).
    pub axis: [f64; 3],
}

/// Inertial and collision geometry of a link, in the link frame.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Link {
    /// Mass, kg.
    pub mass: f64,
    /// Centre of mass, m.
    pub com: [f64; 3],
    /// Principal moments about the centre of mass along the link axes, kg·m².
    pub inertia: [f64; 3],
    /// Spheres that collide with the table (the follower only), in the link frame.
    #[serde(default)]
    pub collision: Vec<Sphere>,
}

/// A collision sphere.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sphere {
    /// Centre in the link frame, m.
    pub center: [f64; 3],
    /// Radius, m.
    pub radius: f64,
}

/// Nominal controller parameters (the bilateral-control table of FACTS.md).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Control {
    /// Nominal inertia Jn, kg·m².
    pub inertia: f64,
    /// Nominal viscous friction D, N·m/(rad/s).
    pub viscous: f64,
    /// Nominal Coulomb friction, N·m.
    pub coulomb: f64,
    /// Position gain Kp, 1/s².
    pub kp: f64,
    /// Velocity gain Kd, 1/s.
    pub kd: f64,
    /// Force gain Kf.
    pub kf: f64,
    /// Disturbance/reaction-force observer cut-off g, rad/s.
    pub observer_cutoff: f64,
    /// Pseudo-differentiation cut-off, rad/s.
    pub velocity_cutoff: f64,
}

/// Joint limits.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Limits {
    /// Lowest angle, rad.
    pub position_min: f64,
    /// Highest angle, rad.
    pub position_max: f64,
    /// Over-speed threshold, rad/s.
    pub velocity_max: f64,
    /// Torque saturation, N·m.
    pub torque_max: f64,
    /// Over-current threshold, A.
    pub current_max: f64,
    /// Tracking-error threshold, rad.
    pub tracking_error_max: f64,
}

/// Motor, gear and current loop.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Motor {
    /// Pole pairs.
    pub pole_pairs: u8,
    /// Phase resistance, Ω.
    pub resistance: f64,
    /// Phase inductance, H.
    pub inductance: f64,
    /// Torque constant at the motor shaft, N·m/A.
    pub torque_constant: f64,
    /// Motor turns per joint turn.
    pub gear_ratio: f64,
    /// +1 or −1.
    pub direction: i8,
    /// Electrical angle at encoder zero, rad.
    #[serde(default)]
    pub encoder_offset: f64,
    /// Joint angle at encoder zero, rad.
    #[serde(default)]
    pub joint_offset: f64,
    /// Current-loop bandwidth, rad/s.
    pub current_bandwidth: f64,
    /// Rotor inertia at the motor shaft, kg·m²; the joint sees `rotor_inertia·gear_ratio²`.
    pub rotor_inertia: f64,
}

impl Motor {
    /// Rotor inertia reflected to the joint (the "armature"), kg·m².
    pub fn reflected_inertia(&self) -> f64 {
        self.rotor_inertia * self.gear_ratio * self.gear_ratio
    }
}

/// The emulated plant's true joint friction, at the joint.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Plant {
    /// Viscous friction, N·m/(rad/s).
    pub viscous: f64,
    /// Coulomb friction, N·m.
    pub coulomb: f64,
}

/// Gripper geometry: two fingers that turn about parallel axes, finger B mirroring finger A
/// across the gripper base's y–z plane. The gripper joint (finger A) is the last joint of the
/// chain; its parent link is the gripper base. Positive gripper angle opens.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Gripper {
    /// Name of the gripper joint (must be the last joint).
    pub joint: String,
    /// Finger pivot → pad centre, m.
    pub finger_length: f64,
    /// Pad surface inward of the pivot line (pad thickness), m: with the pivots at x = ±p the
    /// gap between the pads is `2·(p − pad_inset + finger_length·sin θ)`.
    pub pad_inset: f64,
    /// Pad half extent across the closing direction (gripper-base y), m.
    pub pad_half_width: f64,
    /// Pad half extent along the finger, m.
    pub pad_half_length: f64,
    /// The point the operator steers and the grasp centre, in the gripper-base frame, m.
    pub tool_point: [f64; 3],
    /// Gripper angle when open, rad.
    pub open_position: f64,
    /// Gripper angle when fully closed on nothing, rad.
    pub closed_position: f64,
}
