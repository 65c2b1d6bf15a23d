//! Every message that crosses the link, in both directions.
//!
//! Units: angles in rad, angular velocities in rad/s, torques in N·m (at the joint, after the
//! gear), currents in A, voltages in V, resistances in Ω, inductances in H, times in the unit
//! their field name says. The frame header (see [`crate::frame`]) carries the protocol version,
//! the board id and a sequence number, so the messages themselves do not.

use heapless::Vec;
use postcard_schema::Schema;
use serde::{Deserialize, Serialize};

/// Largest number of joints one board drives. A B-G431B-ESC1 drives one; a bus board may drive
/// a whole arm. Changing it changes the schema hash.
pub const MAX_JOINTS: usize = 8;

/// Per-joint values, at most [`MAX_JOINTS`] of them, in the board's joint order.
pub type Joints<T> = Vec<T, MAX_JOINTS>;

/// Host → board.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Schema)]
pub enum ToBoard {
    /// Opens a session; the board answers [`ToHost::HelloAck`].
    Hello(Hello),
    /// Replaces the whole configuration; only accepted while Stopped. Answered by
    /// [`ToHost::ConfigureResult`].
    Configure(BoardConfig),
    /// Energises the joints in the given mode (from Stopped or from another energised mode).
    Arm(ArmMode),
    /// Power stage off; the only way out of Timeout and Fault.
    Stop,
    /// The streamed reference for every joint of the board. Its frame's sequence number is
    /// echoed back in [`Telemetry::last_host_seq`].
    Command(Command),
    /// Link check; answered by [`ToHost::Pong`] with the same nonce.
    Ping(u32),
    /// Aborts a running calibration (power stage off); answered by an `Aborted` report.
    /// (Kind 6, bodiless, like [`ToHost::Calibration`], whose body has ≥ 2 bytes.)
    AbortCalibration,
    /// Starts a calibration of every joint of the board (only while Stopped, after an accepted
    /// Configure); the board answers with [`ToHost::Calibration`] reports, one when each step
    /// starts and one with the result. [`ToBoard::Stop`] aborts it, as does
    /// [`ToBoard::AbortCalibration`].
    Calibrate(CalibrationRequest),
    /// Asks for the board's stored settings; answered by [`ToHost::Settings`].
    GetSettings,
    /// Replaces the board's stored settings (only while Stopped and not calibrating); the
    /// board validates them, writes them to its store and answers [`ToHost::Settings`]. Board
    /// id, baud and encoder settings take effect at the next boot, a calibration at the next
    /// Configure.
    SetSettings(BoardSettings),
    /// Finds the angle behind the gear of one joint by a hard-stop search (only while
    /// Stopped, after an accepted Configure): see [`HomingRequest`]. The board reports
    /// Mode::Homing while it runs and answers with [`ToHost::Homing`] reports, one when the
    /// search starts and one with its result, then Stops. [`ToBoard::Stop`] aborts it.
    Home(HomingRequest),
}

/// Board → host.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Schema)]
pub enum ToHost {
    /// Answer to [`ToBoard::Hello`]: who the board is and what it speaks.
    HelloAck(HelloAck),
    /// The fast stream: sent every servo tick (or every `telemetry_decimation` ticks).
    Telemetry(Telemetry),
    /// The slow stream: loop timing and link counters, every `diagnostics_decimation` ticks.
    Diagnostics(Diagnostics),
    /// Answer to [`ToBoard::Configure`].
    ConfigureResult(ConfigureResult),
    /// Answer to [`ToBoard::Ping`].
    Pong(Pong),
    /// Answer to [`ToBoard::GetSettings`] and [`ToBoard::SetSettings`]. (Kind 5 like
    /// [`ToBoard::Ping`], whose varint ends within a Settings body's first byte.)
    Settings(SettingsReport),
    /// Progress or result of a calibration ([`ToBoard::Calibrate`]). (Kind 6 like the
    /// bodiless [`ToBoard::AbortCalibration`]; a report has ≥ 2 bytes.)
    Calibration(CalibrationReport),
    /// Progress or result of a homing search ([`ToBoard::Home`]). (Kind 7 like
    /// [`ToBoard::Calibrate`], whose body is 4 bytes; no homing report is.)
    Homing(HomingReport),
}

/// Handshake request. A board whose version or schema hash differs refuses to arm.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Schema)]
pub struct Hello {
    /// The host's [`crate::PROTOCOL_VERSION`].
    pub protocol_version: u8,
    /// The host's [`crate::SCHEMA_HASH`].
    pub schema_hash: u64,
}

/// Handshake answer.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Schema)]
pub struct HelloAck {
    /// The board's [`crate::PROTOCOL_VERSION`].
    pub protocol_version: u8,
    /// The board's [`crate::SCHEMA_HASH`].
    pub schema_hash: u64,
    /// The board's id, also in every frame header it sends.
    pub board_id: u8,
    /// How many joints this board drives.
    pub joint_count: u8,
    /// Firmware version as (major, minor, patch).
    pub firmware_version: [u8; 3],
    /// Current (FOC) loop rate, Hz.
    pub current_loop_hz: u32,
    /// Joint servo rate, Hz.
    pub servo_hz: u32,
    /// What the board found in its settings store at boot; a board whose stored settings
    /// were refused runs on its defaults and refuses to arm until new settings are set.
    pub settings: SettingsLoad,
}

/// The energised modes a host can ask for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Schema)]
pub enum ArmMode {
    /// Hold the position the joint had when armed (PD + disturbance observer).
    PositionHold,
    /// Apply the commanded torque plus the compensation torque.
    Torque,
    /// 4-channel bilateral law, follower side: the command is the leader's state.
    BilateralFollower,
    /// 4-channel bilateral law, leader side: the command is the follower's state.
    BilateralLeader,
}

/// What a board is doing, as reported in telemetry.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Schema)]
pub enum Mode {
    /// Power stage off, waiting for Configure / Arm.
    Stopped,
    /// See [`ArmMode::PositionHold`].
    PositionHold,
    /// See [`ArmMode::Torque`].
    Torque,
    /// See [`ArmMode::BilateralFollower`].
    BilateralFollower,
    /// See [`ArmMode::BilateralLeader`].
    BilateralLeader,
    /// Commands stopped arriving: damping with a torque cap, latched until Stop.
    Timeout,
    /// Power stage off after a fault, latched until Stop; see [`Telemetry::fault`].
    Fault,
    /// A homing search ([`ToBoard::Home`]) is running; the board Stops when it ends.
    Homing,
}

impl From<ArmMode> for Mode {
    /// The mode a board reports once armed with this request.
    fn from(arm: ArmMode) -> Mode {
        match arm {
            ArmMode::PositionHold => Mode::PositionHold,
            ArmMode::Torque => Mode::Torque,
            ArmMode::BilateralFollower => Mode::BilateralFollower,
            ArmMode::BilateralLeader => Mode::BilateralLeader,
        }
    }
}

/// Streamed reference for the board's joints.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Schema)]
pub struct Command {
    /// One entry per joint of the board, in order.
    pub joints: Joints<JointCommand>,
}

/// Reference for one joint.
///
/// In the bilateral modes this is the other side's state (the leader's for a follower, the
/// follower's for a leader); in Torque mode only `torque` is used; PositionHold ignores all but
/// `compensation_torque`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, Schema)]
pub struct JointCommand {
    /// Reference angle, rad.
    pub position: f32,
    /// Reference angular velocity, rad/s.
    pub velocity: f32,
    /// Reference torque, N·m (the other side's reaction torque in the bilateral modes).
    pub torque: f32,
    /// Whole-arm compensation (gravity, Coriolis) computed by the host, N·m; used by the
    /// control law and the reaction-force observer, held until the next command.
    pub compensation_torque: f32,
}

/// Whole-board configuration: board-level settings and one entry per joint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Schema)]
pub struct BoardConfig {
    /// Joint servo rate, Hz (the current loop rate is fixed by the board).
    pub servo_hz: u32,
    /// Send Telemetry every this many servo ticks (≥ 1).
    pub telemetry_decimation: u16,
    /// Send Diagnostics every this many servo ticks (≥ 1).
    pub diagnostics_decimation: u16,
    /// No valid Command for this long while energised → Timeout, ms.
    pub watchdog_timeout_ms: u16,
    /// What Timeout does.
    pub timeout_action: TimeoutAction,
    /// How the servo uses streamed references between host updates.
    pub reference: ReferenceMode,
    /// DC bus under-voltage fault threshold, V.
    pub bus_voltage_min: f32,
    /// DC bus over-voltage fault threshold, V.
    pub bus_voltage_max: f32,
    /// One entry per joint; its length must equal the board's joint count.
    pub joints: Joints<JointConfig>,
}

/// Behaviour of the latched Timeout mode.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Schema)]
pub struct TimeoutAction {
    /// Zero-velocity damping, N·m/(rad/s).
    pub damping: f32,
    /// Largest torque Timeout may apply, N·m.
    pub torque_limit: f32,
}

/// How streamed references are used between host updates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Schema)]
pub enum ReferenceMode {
    /// Use the latest command as it is until the next one.
    Hold,
    /// Extrapolate the position with the commanded velocity since the command arrived.
    Interpolate,
}

/// Everything one joint needs: control gains, plant model, limits, motor.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Schema)]
pub struct JointConfig {
    /// Servo gains and observer bandwidths.
    pub gains: ServoGains,
    /// Nominal joint dynamics for the observers and the control law.
    pub dynamics: JointDynamics,
    /// Safety limits.
    pub limits: JointLimits,
    /// Motor and current loop.
    pub motor: MotorConfig,
}

/// Joint servo gains (acceleration dimension, as in the bilateral control literature).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Schema)]
pub struct ServoGains {
    /// Position gain Kp, 1/s².
    pub kp: f32,
    /// Velocity gain Kd, 1/s.
    pub kd: f32,
    /// Force gain Kf, dimensionless.
    pub kf: f32,
    /// Disturbance / reaction-force observer cut-off, rad/s.
    pub observer_cutoff: f32,
    /// Pseudo-differentiation (velocity estimate) cut-off, rad/s.
    pub velocity_cutoff: f32,
}

/// Nominal joint dynamics.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Schema)]
pub struct JointDynamics {
    /// Nominal inertia Jn at the joint, kg·m².
    pub inertia: f32,
    /// Viscous friction D, N·m/(rad/s).
    pub viscous: f32,
    /// Coulomb friction, N·m.
    pub coulomb: f32,
}

/// How far the over-current trip sits above the current the torque saturation can ask for:
/// a configuration needs `torque_max ≤ gear_ratio · torque_constant · current_max /
/// CURRENT_TRIP_MARGIN`, i.e. the saturation current `torque_max / (gear_ratio ·
/// torque_constant)` at least 25 % below the trip `current_max`, so that the current loop's
/// overshoot and the PWM ripple on top of a saturated reference do not trip the board.
/// Checked by the board (`firmware::config`) and by the robot-file validator alike.
pub const CURRENT_TRIP_MARGIN: f32 = 1.25;

/// Joint safety limits.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Schema)]
pub struct JointLimits {
    /// Lowest allowed angle, rad.
    pub position_min: f32,
    /// Highest allowed angle, rad.
    pub position_max: f32,
    /// Over-speed fault threshold, rad/s.
    pub velocity_max: f32,
    /// Torque reference saturation, N·m; its current, `torque_max / (gear_ratio ·
    /// torque_constant)`, must stay [`CURRENT_TRIP_MARGIN`] below `current_max`.
    pub torque_max: f32,
    /// Over-current trip (each phase current, and the d/q current magnitude), A.
    pub current_max: f32,
    /// Tracking-error fault threshold |θref − θ| in position and bilateral modes, rad.
    pub tracking_error_max: f32,
}

/// Motor, gear and current-loop parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Schema)]
pub struct MotorConfig {
    /// Pole pairs.
    pub pole_pairs: u8,
    /// Phase resistance, Ω.
    pub resistance: f32,
    /// Phase (d = q) inductance, H.
    pub inductance: f32,
    /// Torque constant at the motor shaft, N·m/A (q-axis current).
    pub torque_constant: f32,
    /// Gear ratio (motor turns per joint turn, ≥ 1).
    pub gear_ratio: f32,
    /// +1 or −1: sign between the encoder's angle and the joint's.
    pub direction: i8,
    /// Electrical angle at encoder zero, rad (from calibration).
    pub encoder_offset: f32,
    /// Joint angle at encoder zero, rad.
    pub joint_offset: f32,
    /// Current-loop bandwidth, rad/s (PI gains follow from R and L).
    pub current_bandwidth: f32,
}

/// Answer to Configure.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Schema)]
pub enum ConfigureResult {
    /// Applied.
    Accepted,
    /// Not applied; the whole previous configuration stays.
    Rejected(ConfigRejection),
}

/// Why a configuration was refused: which joint, which field, what was wrong.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Schema)]
pub struct ConfigRejection {
    /// Joint index, or 255 for a board-level field.
    pub joint: u8,
    /// The offending field.
    pub field: ConfigField,
    /// What was wrong with it.
    pub reason: RejectReason,
}

/// A field of [`BoardConfig`] / [`JointConfig`], named in rejections.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Schema)]
#[allow(missing_docs)]
pub enum ConfigField {
    JointCount,
    ServoHz,
    TelemetryDecimation,
    DiagnosticsDecimation,
    WatchdogTimeoutMs,
    TimeoutDamping,
    TimeoutTorqueLimit,
    BusVoltageMin,
    BusVoltageMax,
    Kp,
    Kd,
    Kf,
    ObserverCutoff,
    VelocityCutoff,
    Inertia,
    Viscous,
    Coulomb,
    PositionMin,
    PositionMax,
    VelocityMax,
    TorqueMax,
    CurrentMax,
    TrackingErrorMax,
    PolePairs,
    Resistance,
    Inductance,
    TorqueConstant,
    GearRatio,
    Direction,
    EncoderOffset,
    JointOffset,
    CurrentBandwidth,
    /// Configure arrived while energised.
    Mode,
}

/// What was wrong with a configuration field.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Schema)]
pub enum RejectReason {
    /// NaN or infinite.
    NotFinite,
    /// Outside the range the firmware accepts.
    OutOfRange,
    /// Contradicts another field (e.g. min ≥ max).
    Inconsistent,
    /// Configure is only accepted while Stopped.
    NotStopped,
}

/// The fast telemetry stream.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Schema)]
pub struct Telemetry {
    /// Servo ticks since boot (the board's own clock).
    pub tick: u32,
    /// Sequence number of the last valid host frame received.
    pub last_host_seq: u32,
    /// Current mode.
    pub mode: Mode,
    /// Latched fault (None unless `mode` is Fault).
    pub fault: Fault,
    /// Non-latching limit-active flags, see [`LimitFlags`].
    pub limits: LimitFlags,
    /// One entry per joint.
    pub joints: Joints<JointState>,
}

/// Measured state of one joint.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, Schema)]
pub struct JointState {
    /// Joint angle, rad.
    pub position: f32,
    /// Joint angular velocity (pseudo-differentiated), rad/s.
    pub velocity: f32,
    /// Reaction torque estimated by the reaction-force observer, N·m.
    pub torque: f32,
    /// Measured q-axis current, A.
    pub current_q: f32,
}

/// A latched fault: its class and the joint it came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Schema)]
pub struct Fault {
    /// What went wrong.
    pub code: FaultCode,
    /// Which joint (255 for a board-level fault).
    pub joint: u8,
}

impl Fault {
    /// No fault.
    pub const NONE: Fault = Fault {
        code: FaultCode::None,
        joint: 255,
    };
}

/// Fault classes. Each one latches Fault mode with the power stage off.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Schema)]
pub enum FaultCode {
    /// No fault.
    None,
    /// Phase current above `current_max`.
    OverCurrent,
    /// DC bus above `bus_voltage_max`.
    BusOverVoltage,
    /// DC bus below `bus_voltage_min`.
    BusUnderVoltage,
    /// Encoder stopped answering or answered garbage.
    EncoderLoss,
    /// |ω| above `velocity_max`.
    OverSpeed,
    /// Angle outside [`position_min`, `position_max`].
    JointLimit,
    /// |θref − θ| above `tracking_error_max`.
    TrackingError,
    /// A control interrupt did not finish before the next one.
    InterruptOverrun,
    /// A NaN or infinity in a command, a measurement or a computed value.
    NonFinite,
    /// The gate driver reported a fault.
    GateDriver,
    /// The board's power stage is too hot (its temperature sensor above the board's limit).
    OverTemperature,
}

/// Non-latching limit-active flags (bit set = limit active this tick, on any joint).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, Schema)]
pub struct LimitFlags(pub u16);

impl LimitFlags {
    /// The torque reference was clipped to `torque_max`.
    pub const TORQUE: u16 = 1 << 0;
    /// The current loop's voltage vector hit the voltage circle.
    pub const VOLTAGE: u16 = 1 << 1;
    /// A command asked for a position outside the joint limits (clamped).
    pub const POSITION_COMMAND: u16 = 1 << 2;
    /// Timeout damping hit its torque cap.
    pub const TIMEOUT_TORQUE: u16 = 1 << 3;
    /// The gains are still ramping in after Arm.
    pub const GAIN_RAMP: u16 = 1 << 4;

    /// Whether `flag` is set.
    pub fn contains(self, flag: u16) -> bool {
        self.0 & flag != 0
    }
}

/// The slow telemetry stream.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, Schema)]
pub struct Diagnostics {
    /// Servo ticks since boot.
    pub tick: u32,
    /// Loop timing in CPU cycles.
    pub timing: LoopTiming,
    /// What the board's decoder accepted and rejected.
    pub link: LinkCounters,
    /// Measured DC bus voltage, V.
    pub bus_voltage: f32,
    /// Power-stage temperature, °C; `None` when the board has no sensor or the sensor reads
    /// at a rail (open or shorted).
    pub board_temperature: Option<f32>,
}

/// Cycle counts of the control loops (0 where the hardware has no cycle counter, e.g. QEMU).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, Schema)]
pub struct LoopTiming {
    /// Last current-loop interrupt, cycles.
    pub current_cycles_last: u32,
    /// Longest current-loop interrupt since boot, cycles.
    pub current_cycles_max: u32,
    /// Last servo step, cycles.
    pub servo_cycles_last: u32,
    /// Longest servo step since boot, cycles.
    pub servo_cycles_max: u32,
    /// Current-loop interrupts that overran their period.
    pub overruns: u32,
}

/// Frame counters of a decoder, one per outcome. Also reported by the board in Diagnostics.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, Schema)]
pub struct LinkCounters {
    /// Frames accepted.
    pub ok: u32,
    /// Frames whose COBS encoding was invalid.
    pub cobs: u32,
    /// Frames whose CRC-32 did not match.
    pub crc: u32,
    /// Frames longer than the decoder's buffer.
    pub oversize: u32,
    /// Frames from another protocol version.
    pub version: u32,
    /// Frames whose message kind this build does not know.
    pub unknown_kind: u32,
    /// Frames whose body did not decode as the kind it claimed.
    pub malformed: u32,
}

/// Answer to Ping.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Schema)]
pub struct Pong {
    /// The nonce of the Ping.
    pub nonce: u32,
    /// Servo ticks since boot when the Ping was handled.
    pub tick: u32,
}

/// Start of a calibration.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Schema)]
pub struct CalibrationRequest {
    /// Test current driven through the windings while measuring, A (> 0, at most the
    /// configured `current_max`); the voltage is chosen from the configured resistance.
    pub current: f32,
}

/// One calibration report: which joint and how far it got.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Schema)]
pub struct CalibrationReport {
    /// Joint index on the board (255: the whole board, e.g. for a refused start).
    pub joint: u8,
    /// Where the calibration is.
    pub status: CalibrationStatus,
}

/// The state of a calibration.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Schema)]
pub enum CalibrationStatus {
    /// This step has started.
    Running(CalibrationStep),
    /// Finished; the result is stored in the board's settings.
    Done(CalibrationResult),
    /// Ended without a result; the power stage is off.
    Failed(CalibrationFailure),
    /// Aborted by Stop or AbortCalibration; the power stage is off.
    Aborted,
}

/// The steps of a calibration, in order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Schema)]
pub enum CalibrationStep {
    /// Power stage off: the current-sense zero of each phase is averaged.
    CurrentOffsets,
    /// A fixed voltage vector at electrical angle 0: the rotor locks, the current settles.
    Resistance,
    /// The vector turns one electrical turn forward: encoder direction and offset.
    Encoder,
    /// A voltage step along the locked d axis: the current's rise time gives L.
    Inductance,
    /// Before the others, only on a board whose incremental encoder has not seen its index
    /// since power-on (no absolute angle yet): the vector turns forward until it has, at
    /// most 1.5 mechanical turns.
    IndexSearch,
}

/// What a calibration measured on one joint.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Schema)]
pub struct CalibrationResult {
    /// Current-sense zero of phases a, b, c with the power stage off, A.
    pub current_offsets: [f32; 3],
    /// Electrical angle at encoder zero (after `encoder_direction` is applied), rad in
    /// `0..TAU` (`MotorConfig::encoder_offset`).
    pub encoder_offset: f32,
    /// +1 if the encoder counts the way the field turns, −1 if it counts against it.
    pub encoder_direction: i8,
    /// Phase resistance, Ω.
    pub resistance: f32,
    /// Phase inductance, H.
    pub inductance: f32,
}

/// Why a calibration failed.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Schema)]
pub enum CalibrationFailure {
    /// Calibrate arrived while energised, or while another calibration ran.
    NotStopped,
    /// No Configure accepted yet (pole pairs, resistance and current limit unknown).
    NotConfigured,
    /// The requested test current is not finite, ≤ 0 or above `current_max`.
    BadCurrent,
    /// A current-sense offset above the plausible range (the value, A).
    OffsetTooLarge(f32),
    /// The current did not rise with the applied voltage (open winding, stage off); the
    /// measured current, A.
    NoCurrent(f32),
    /// The rotor did not follow the field (blocked, or too little current).
    NoMotion,
    /// The sweep implies another number of pole pairs (the measured value).
    PolePairMismatch(f32),
    /// The current rose too fast to measure its time constant at the loop rate.
    InductanceUnmeasurable,
    /// The encoder failed during the calibration.
    EncoderFailed,
    /// A phase current above `current_max`, the gate driver or a non-finite value stopped it.
    Fault(FaultCode),
    /// The result could not be written to the settings store.
    StoreFailed,
    /// This board cannot run the calibration (an emulated board without a current loop, or
    /// a board whose firmware does not implement it).
    Unsupported,
}

/// A homing search for one joint of the board (the others hold where they are meanwhile).
///
/// A motor-side incremental encoder counts motor turns from power-up, so after power-up a
/// joint's angle is right only up to whole motor turns (2π / gear ratio at the joint). The
/// search drives the joint at `velocity` towards `direction` with at most `torque` until it
/// stalls against its hard stop, whose angle `stop_position` is known; the whole motor turns
/// that bring the stalled reading closest to `stop_position` are added to the joint's turn
/// count from then on (until the next power-up; they survive Configure). The angle within a
/// turn comes from the encoder (its index), so the result is as exact as the encoder,
/// provided the stop is repeatable to within a quarter of a motor turn. A host homes a
/// board's joints one after the other.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Schema)]
pub struct HomingRequest {
    /// Joint index on the board.
    pub joint: u8,
    /// How it finds its stop.
    pub search: HomingJoint,
}

/// How one joint finds its hard stop.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Schema)]
pub struct HomingJoint {
    /// Which way the joint moves to its stop: +1 (increasing angle) or −1.
    pub direction: i8,
    /// Search speed at the joint, rad/s (> 0).
    pub velocity: f32,
    /// Largest joint torque the search applies, N·m (> 0, at most `torque_max`); the joint
    /// has stalled when it pushes with this torque and does not move.
    pub torque: f32,
    /// The joint angle at the hard stop, rad (what the joint reads there once its turns are
    /// counted right; measured once per robot, see docs/flashing.md).
    pub stop_position: f32,
    /// Longest travel of the search, rad (> 0); no stall within it fails with `NoStop`.
    pub travel_max: f32,
}

/// One homing report: which joint and how far its search got.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Schema)]
pub struct HomingReport {
    /// Joint index on the board (255: the whole board, e.g. for a refused request).
    pub joint: u8,
    /// Where the search is.
    pub status: HomingStatus,
}

/// Where one joint's homing search is.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Schema)]
pub enum HomingStatus {
    /// The joint is moving towards its stop.
    Searching,
    /// The stop was found and the joint's turn count corrected.
    Done(HomingResult),
    /// The search failed; the joint's turn count is unchanged.
    Failed(HomingFailure),
    /// Stop ended the search; the joint's turn count is unchanged.
    Aborted,
}

/// What a finished homing search found.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Schema)]
pub struct HomingResult {
    /// Whole motor turns added to the joint's turn count (0: it was already right).
    pub turn_correction: i32,
    /// The corrected reading at the stall minus `stop_position`, rad: how far the stop was
    /// from where it was expected (compliance, or a `stop_position` to measure again).
    pub stop_error: f32,
}

/// Why a homing search failed.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Schema)]
pub enum HomingFailure {
    /// Home arrived while energised or calibrating.
    NotStopped,
    /// No Configure accepted yet.
    NotConfigured,
    /// A joint the board does not have, a direction other than ±1, a velocity, torque or
    /// travel that is not finite and positive (or a torque above `torque_max`), or a
    /// non-finite `stop_position`.
    BadRequest,
    /// The joint travelled `travel_max` without stalling.
    NoStop,
    /// The stall was about half a motor turn from any reading of `stop_position` (0.25 to
    /// 0.5 turns): which turn it is cannot be told.
    Ambiguous {
        /// The distance, motor turns.
        turns: f32,
        /// The joint's reading at the stall, rad (with the count as it was: what
        /// `stop_position` is, when the count was known right).
        reading: f32,
    },
    /// A fault stopped the search (the board latched it).
    Fault(Fault),
}

/// The board id every board accepts in a frame header besides its own: a host that does not
/// know which board is on a port (a port probe) says Hello to it.
pub const BROADCAST_BOARD_ID: u8 = 0xFF;

/// The board's own settings, kept in its store (flash on a real board) across power cycles.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Schema)]
pub struct BoardSettings {
    /// The id in every frame header the board sends and accepts (not 255, the broadcast id).
    pub board_id: u8,
    /// UART baud rate of the link, bit/s (8N1).
    pub baud: u32,
    /// One entry per joint; its length must equal the board's joint count.
    pub joints: Joints<JointSettings>,
}

/// One joint's stored settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Schema)]
pub struct JointSettings {
    /// Encoder counts per mechanical revolution (x4 quadrature counts for an ABZ encoder;
    /// ignored by boards with an absolute encoder).
    pub encoder_counts: u32,
    /// +1: the encoder's angle is used as read; −1: it is reversed before use.
    pub encoder_direction: i8,
    /// The latest calibration's result, used at the next Configure in place of the
    /// configuration's `encoder_offset`, `resistance` and `inductance`; `None`: the
    /// configuration's values are used.
    pub calibration: Option<CalibrationResult>,
}

/// What a board found in its settings store at boot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Schema)]
pub enum SettingsLoad {
    /// Valid stored settings, in use.
    Stored,
    /// The store was empty (erased): the board runs on its documented defaults.
    NeverConfigured,
    /// The store held something invalid: the board runs on its defaults and refuses to arm
    /// until new settings are set.
    Refused(SettingsFault),
}

/// Why stored settings were refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Schema)]
pub enum SettingsFault {
    /// The block does not start with the settings magic number.
    BadMagic,
    /// The block was written by another settings format version (the version found).
    WrongVersion(u16),
    /// The stored length does not fit the block (the length found, bytes).
    BadLength(u16),
    /// The CRC-32 over the block does not match.
    BadCrc,
    /// The block's CRC matched but its body does not decode.
    Malformed,
    /// The block decodes but a field is invalid.
    Invalid(SettingsRejection),
    /// The store could not be read.
    ReadFailed,
}

/// Why settings were refused: which joint, which field, what was wrong.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Schema)]
pub struct SettingsRejection {
    /// Joint index, or 255 for a board-level field.
    pub joint: u8,
    /// The offending field.
    pub field: SettingsField,
    /// What was wrong with it.
    pub reason: RejectReason,
}

/// A field of [`BoardSettings`] / [`JointSettings`], named in rejections.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Schema)]
#[allow(missing_docs)]
pub enum SettingsField {
    BoardId,
    Baud,
    JointCount,
    EncoderCounts,
    EncoderDirection,
    CurrentOffsets,
    EncoderOffset,
    Resistance,
    Inductance,
    /// SetSettings arrived while energised or calibrating.
    Mode,
}

/// Answer to GetSettings / SetSettings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Schema)]
pub struct SettingsReport {
    /// What the board found in its store at boot.
    pub loaded: SettingsLoad,
    /// What became of the request this answers.
    pub outcome: SettingsOutcome,
    /// The settings the board holds now: stored ones, or its defaults.
    pub settings: BoardSettings,
}

/// What became of a settings request.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Schema)]
pub enum SettingsOutcome {
    /// GetSettings: nothing changed.
    Read,
    /// SetSettings: validated and written to the store.
    Written,
    /// SetSettings refused; the previous settings stay.
    Rejected(SettingsRejection),
    /// SetSettings valid but the store failed to write; the previous settings stay.
    StoreFailed,
}
