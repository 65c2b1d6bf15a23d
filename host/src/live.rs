//! A live view of the pair in Foxglove, over the Foxglove WebSocket protocol (feature
//! `foxglove`).
//!
//! [`LiveView::start`] opens a Foxglove WebSocket server (127.0.0.1:8765 unless told
//! otherwise) with four JSON channels (JSON Schema'd):
//!
//! | topic | what |
//! |---|---|
//! | [`LEADER_TOPIC`] | leader θ (rad), ω (rad/s), τ (N·m) per joint, by name |
//! | [`FOLLOWER_TOPIC`] | follower θ, ω, τ per joint |
//! | [`COMMAND_TOPIC`] | follower commands θref, ωref, τref, τcomp per joint |
//! | [`STATUS_TOPIC`] | mode, fault and limit flags per board; coupling phase and α; live-view counters |
//!
//! The servo cycle only offers ticks ([`LiveView::offer`], [`LiveView::publish_pair`],
//! [`LiveView::publish_tick`]): at most `max_rate_hz` of them (100 Hz by default) are copied
//! into a bounded queue with a non-blocking `try_send` and dropped (counted) when it is full.
//! A thread of its own encodes them to JSON and hands them to the SDK, so neither the
//! encoding nor the SDK's locks ever run on the servo task.

use crate::bilateral::Bilateral;
use crate::coupling::{Coupling, Phase};
use crate::pair::PairLinks;
use crate::state::ArmState;
use foxglove::{Context, RawChannel, Schema, WebSocketServerHandle};
use protocol::{FaultCode, JointCommand, LimitFlags, Mode};
use serde::Serialize;
use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender, TrySendError};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Default address of the live view: loopback only, Foxglove's usual port.
pub const DEFAULT_ADDR: SocketAddr = SocketAddr::new(IpAddr::V4(Ipv4Addr::LOCALHOST), 8765);
/// Topic of the leader arm's state.
pub const LEADER_TOPIC: &str = "/hpm/leader/state";
/// Topic of the follower arm's state.
pub const FOLLOWER_TOPIC: &str = "/hpm/follower/state";
/// Topic of the follower's commands.
pub const COMMAND_TOPIC: &str = "/hpm/follower/command";
/// Topic of the boards' modes and faults and the coupling phase.
pub const STATUS_TOPIC: &str = "/hpm/status";

/// How a live view is set up.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LiveOptions {
    /// Address to listen on (port 0: any free port).
    pub addr: SocketAddr,
    /// Most ticks per second (wall clock) passed on to the viewer, Hz.
    pub max_rate_hz: f64,
    /// Frames that may wait for the encoder thread; more are dropped.
    pub queue: usize,
}

impl Default for LiveOptions {
    fn default() -> Self {
        Self {
            addr: DEFAULT_ADDR,
            max_rate_hz: 100.0,
            queue: 64,
        }
    }
}

/// Why the live view did not start.
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    /// The SDK refused (address in use, bad address, channel setup).
    #[error("Foxglove live view on {addr}: {source}")]
    Foxglove {
        /// The address asked for.
        addr: SocketAddr,
        /// What the SDK said.
        source: foxglove::FoxgloveError,
    },
    /// The encoder thread could not be spawned.
    #[error("Foxglove live view: starting its thread: {0}")]
    Thread(#[from] std::io::Error),
}

/// One tick as the viewer gets it: both arms' states and the follower's commands, in
/// active-joint order.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LiveFrame {
    /// Time since coupling (teleoperation) or episode start (recording), s.
    pub time_s: f64,
    /// Leader state.
    pub leader: ArmState,
    /// Follower state.
    pub follower: ArmState,
    /// Follower commands of the tick.
    pub follower_command: Vec<JointCommand>,
    /// Board modes and coupling phase, when known at this tick.
    pub status: Option<LiveStatus>,
}

impl LiveFrame {
    /// The latest tick of a live pair; `time_s` as in [`LiveFrame::time_s`].
    pub fn of_pair(pair: &Bilateral, time_s: f64) -> LiveFrame {
        LiveFrame {
            time_s,
            leader: pair.links.leader.clone(),
            follower: pair.links.follower.clone(),
            follower_command: pair.coupling.follower_cmd.clone(),
            status: Some(LiveStatus::of(&pair.links, &pair.coupling)),
        }
    }

    /// A recorded tick (the dataset's flat layout: states `[θ × J, ω × J, τ × J]`, command
    /// `[θref × J, ωref × J, τref × J, τcomp × J]`), without status.
    pub fn of_tick(tick: &dataset::Tick<'_>) -> LiveFrame {
        let arm = |flat: &[f32]| {
            let j = flat.len() / 3;
            ArmState {
                theta: flat[..j].to_vec(),
                omega: flat[j..2 * j].to_vec(),
                tau: flat[2 * j..3 * j].to_vec(),
            }
        };
        let c = tick.command;
        let j = c.len() / 4;
        let follower_command = (0..j)
            .map(|k| JointCommand {
                position: c[k],
                velocity: c[j + k],
                torque: c[2 * j + k],
                compensation_torque: c[3 * j + k],
            })
            .collect();
        LiveFrame {
            time_s: tick.timestamp,
            leader: arm(tick.leader),
            follower: arm(tick.follower),
            follower_command,
            status: None,
        }
    }
}

/// What one board reports, for the status channel.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BoardLive {
    /// `leader` or `follower`.
    pub arm: &'static str,
    /// Board id.
    pub board: u8,
    /// Handshaken, configured and streaming.
    pub ready: bool,
    /// Latest mode, as the protocol names it (`None` before any telemetry).
    pub mode: Option<&'static str>,
    /// Latched fault class, as the protocol names it (`None` unless in Fault mode).
    pub fault: Option<&'static str>,
    /// Joint of the fault (255: board-level).
    pub fault_joint: Option<u8>,
    /// Active limit flags: `torque`, `voltage`, `position_command`, `timeout_torque`,
    /// `gain_ramp`.
    pub limits: Vec<&'static str>,
    /// Times the link was lost.
    pub losses: u32,
}

/// Boards and coupling, for the status channel.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LiveStatus {
    /// `align`, `ramp` or `coupled`.
    pub phase: &'static str,
    /// Coupling gain α, 0 … 1.
    pub alpha: f32,
    /// Every board, leader first, by id.
    pub boards: Vec<BoardLive>,
}

impl LiveStatus {
    /// The status of live links and their relay.
    pub fn of(links: &PairLinks, coupling: &Coupling) -> LiveStatus {
        let boards = links
            .boards()
            .iter()
            .map(|s| {
                let t = s.telemetry.as_ref();
                let faulted = t.filter(|t| t.mode == Mode::Fault);
                BoardLive {
                    arm: s.arm.name(),
                    board: s.board,
                    ready: s.ready,
                    mode: t.map(|t| mode_name(t.mode)),
                    fault: faulted.map(|t| fault_name(t.fault.code)),
                    fault_joint: faulted.map(|t| t.fault.joint),
                    limits: t.map(|t| limit_names(t.limits)).unwrap_or_default(),
                    losses: s.losses,
                }
            })
            .collect();
        LiveStatus {
            phase: match coupling.phase() {
                Phase::Align => "align",
                Phase::Ramp(_) => "ramp",
                Phase::Coupled => "coupled",
            },
            alpha: coupling.alpha(),
            boards,
        }
    }
}

// Names without formatting: the status is built on the servo task.
fn mode_name(mode: Mode) -> &'static str {
    match mode {
        Mode::Stopped => "Stopped",
        Mode::PositionHold => "PositionHold",
        Mode::Torque => "Torque",
        Mode::BilateralFollower => "BilateralFollower",
        Mode::BilateralLeader => "BilateralLeader",
        Mode::Timeout => "Timeout",
        Mode::Fault => "Fault",
        Mode::Homing => "Homing",
    }
}

fn fault_name(code: FaultCode) -> &'static str {
    match code {
        FaultCode::None => "None",
        FaultCode::OverCurrent => "OverCurrent",
        FaultCode::BusOverVoltage => "BusOverVoltage",
        FaultCode::BusUnderVoltage => "BusUnderVoltage",
        FaultCode::EncoderLoss => "EncoderLoss",
        FaultCode::OverSpeed => "OverSpeed",
        FaultCode::JointLimit => "JointLimit",
        FaultCode::TrackingError => "TrackingError",
        FaultCode::InterruptOverrun => "InterruptOverrun",
        FaultCode::NonFinite => "NonFinite",
        FaultCode::GateDriver => "GateDriver",
        FaultCode::OverTemperature => "OverTemperature",
    }
}

fn limit_names(flags: LimitFlags) -> Vec<&'static str> {
    [
        (LimitFlags::TORQUE, "torque"),
        (LimitFlags::VOLTAGE, "voltage"),
        (LimitFlags::POSITION_COMMAND, "position_command"),
        (LimitFlags::TIMEOUT_TORQUE, "timeout_torque"),
        (LimitFlags::GAIN_RAMP, "gain_ramp"),
    ]
    .into_iter()
    .filter(|(bit, _)| flags.contains(*bit))
    .map(|(_, name)| name)
    .collect()
}

/// What the live view has done so far.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct LiveCounts {
    /// Ticks offered by the servo cycle.
    pub offered: u64,
    /// Frames queued for the viewer (after decimation).
    pub queued: u64,
    /// Frames dropped because the queue was full.
    pub dropped: u64,
    /// Frames handed to the SDK (encoded; a viewer subscribed).
    pub published: u64,
}

#[derive(Default)]
struct Counters {
    offered: AtomicU64,
    queued: AtomicU64,
    dropped: AtomicU64,
    published: AtomicU64,
}

impl Counters {
    fn snapshot(&self) -> LiveCounts {
        LiveCounts {
            offered: self.offered.load(Ordering::Relaxed),
            queued: self.queued.load(Ordering::Relaxed),
            dropped: self.dropped.load(Ordering::Relaxed),
            published: self.published.load(Ordering::Relaxed),
        }
    }
}

/// A running live view: the Foxglove WebSocket server, its channels and the encoder thread.
pub struct LiveView {
    tx: Option<SyncSender<LiveFrame>>,
    worker: Option<JoinHandle<()>>,
    server: Option<WebSocketServerHandle>,
    addr: SocketAddr,
    interval: Duration,
    next_at: Option<Instant>,
    counters: Arc<Counters>,
    // Channels and server stay connected while the context lives.
    _context: Arc<Context>,
}

impl LiveView {
    /// Starts the server on `options.addr` (must run inside a tokio runtime) with channels
    /// naming the joints `joint_names` (active-joint order); logs the address.
    pub async fn start(options: LiveOptions, joint_names: Vec<String>) -> Result<Self, LiveError> {
        let fail = |source| LiveError::Foxglove {
            addr: options.addr,
            source,
        };
        let ctx = Context::new();
        let channels = Channels {
            leader: state_channel(&ctx, LEADER_TOPIC).map_err(fail)?,
            follower: state_channel(&ctx, FOLLOWER_TOPIC).map_err(fail)?,
            command: json_channel(&ctx, COMMAND_TOPIC, "hpm.JointCommands", COMMAND_SCHEMA)
                .map_err(fail)?,
            status: json_channel(&ctx, STATUS_TOPIC, "hpm.Status", STATUS_SCHEMA).map_err(fail)?,
        };
        let host = match options.addr.ip() {
            IpAddr::V4(ip) => ip.to_string(),
            IpAddr::V6(ip) => format!("[{ip}]"),
        };
        let server = ctx
            .websocket_server()
            .name("hpm")
            .bind(host, options.addr.port())
            .start()
            .await
            .map_err(fail)?;
        let addr = SocketAddr::new(options.addr.ip(), server.port());
        let (tx, rx) = sync_channel(options.queue.max(1));
        let counters = Arc::new(Counters::default());
        let worker = std::thread::Builder::new().name("hpm-live".into()).spawn({
            let counters = counters.clone();
            move || encode_loop(rx, channels, joint_names, counters)
        })?;
        if addr.ip().is_loopback() {
            tracing::info!("Foxglove live view on ws://{addr} (this machine only)");
        } else {
            tracing::warn!("Foxglove live view on ws://{addr}: reachable from the network");
        }
        let rate = if options.max_rate_hz > 0.0 {
            options.max_rate_hz
        } else {
            f64::INFINITY
        };
        Ok(LiveView {
            tx: Some(tx),
            worker: Some(worker),
            server: Some(server),
            addr,
            interval: Duration::from_secs_f64(1.0 / rate),
            next_at: None,
            counters,
            _context: ctx,
        })
    }

    /// The address the server listens on (the port resolved when 0 was asked for).
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    /// Viewers connected now.
    pub fn clients(&self) -> usize {
        self.server.as_ref().map_or(0, |s| s.client_count())
    }

    /// Counters so far.
    pub fn counts(&self) -> LiveCounts {
        self.counters.snapshot()
    }

    /// Offers one servo tick: when one is due (at most `max_rate_hz` per second), builds
    /// its frame with `build` and queues it without waiting (dropped and counted when the
    /// queue is full). Returns whether a frame was queued.
    pub fn offer(&mut self, build: impl FnOnce() -> LiveFrame) -> bool {
        self.counters.offered.fetch_add(1, Ordering::Relaxed);
        let now = Instant::now();
        if self.next_at.is_some_and(|t| now < t) {
            return false;
        }
        self.next_at = now.checked_add(self.interval);
        self.send(build())
    }

    /// Queues a frame now, bypassing the rate limit (status changes between runs); dropped
    /// and counted when the queue is full. Returns whether it was queued.
    pub fn send(&self, frame: LiveFrame) -> bool {
        let Some(tx) = &self.tx else { return false };
        match tx.try_send(frame) {
            Ok(()) => {
                self.counters.queued.fetch_add(1, Ordering::Relaxed);
                true
            }
            Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => {
                self.counters.dropped.fetch_add(1, Ordering::Relaxed);
                false
            }
        }
    }

    /// [`LiveView::offer`] for a live pair after its cycle.
    pub fn publish_pair(&mut self, pair: &Bilateral, time_s: f64) -> bool {
        self.offer(|| LiveFrame::of_pair(pair, time_s))
    }

    /// A per-cycle hook for [`Bilateral::engage_observed`]: offers every cycle of the safe
    /// start like [`LiveView::publish_pair`] (rate-limited, never waits), so a client sees the
    /// boards arm, the follower align and the coupling gain ramp in (status `phase` `align`,
    /// then `ramp` with α rising, then `coupled`). Cycle `k` (from 1) is stamped
    /// `start_s + k · period_s`, s.
    pub fn engage_hook(&mut self, start_s: f64, period_s: f64) -> impl FnMut(&Bilateral) + '_ {
        let mut k = 0u64;
        move |pair| {
            k += 1;
            self.publish_pair(pair, start_s + k as f64 * period_s);
        }
    }

    /// [`LiveView::offer`] for a recorded tick (states and commands, no status).
    pub fn publish_tick(&mut self, tick: &dataset::Tick<'_>) -> bool {
        self.offer(|| LiveFrame::of_tick(tick))
    }

    /// Sends the pair's status now (boards and coupling, no states), bypassing the rate
    /// limit: before and after a run, when the servo cycle is not offering ticks.
    pub fn send_status(&self, pair: &Bilateral, time_s: f64) -> bool {
        self.send(LiveFrame {
            time_s,
            status: Some(LiveStatus::of(&pair.links, &pair.coupling)),
            ..LiveFrame::default()
        })
    }

    /// Publishes what is queued, then stops the server and lets its clients go; returns
    /// the final counters.
    pub async fn close(mut self) -> LiveCounts {
        self.tx = None;
        if let Some(w) = self.worker.take() {
            let _ = tokio::task::spawn_blocking(move || w.join()).await;
        }
        if let Some(s) = self.server.take() {
            s.stop().wait().await;
        }
        self.counts()
    }
}

impl Drop for LiveView {
    fn drop(&mut self) {
        // The encoder thread ends when the queue's sender is gone; it is not joined here
        // (a Drop inside the runtime must not wait). The server's client tasks are aborted.
        self.tx = None;
        if let Some(s) = self.server.take() {
            drop(s.stop());
        }
    }
}

struct Channels {
    leader: Arc<RawChannel>,
    follower: Arc<RawChannel>,
    command: Arc<RawChannel>,
    status: Arc<RawChannel>,
}

fn json_channel(
    ctx: &Arc<Context>,
    topic: &str,
    schema_name: &str,
    schema: &'static str,
) -> Result<Arc<RawChannel>, foxglove::FoxgloveError> {
    ctx.channel_builder(topic)
        .message_encoding("json")
        .schema(Schema::new(schema_name, "jsonschema", schema.as_bytes()))
        .build_raw()
}

fn state_channel(
    ctx: &Arc<Context>,
    topic: &str,
) -> Result<Arc<RawChannel>, foxglove::FoxgloveError> {
    json_channel(ctx, topic, "hpm.ArmState", STATE_SCHEMA)
}

const STATE_SCHEMA: &str = r#"{
  "title": "hpm.ArmState",
  "description": "One arm's state at one servo tick, per active joint.",
  "type": "object",
  "properties": {
    "time_s": {"type": "number", "description": "time since coupling or episode start, s"},
    "joints": {"type": "array", "items": {"type": "object", "properties": {
      "name": {"type": "string"},
      "theta": {"type": "number", "description": "angle, rad"},
      "omega": {"type": "number", "description": "angular velocity, rad/s"},
      "tau": {"type": "number", "description": "reaction torque estimate, N·m"}
    }}}
  }
}"#;

const COMMAND_SCHEMA: &str = r#"{
  "title": "hpm.JointCommands",
  "description": "The follower's commands at one servo tick, per active joint.",
  "type": "object",
  "properties": {
    "time_s": {"type": "number", "description": "time since coupling or episode start, s"},
    "joints": {"type": "array", "items": {"type": "object", "properties": {
      "name": {"type": "string"},
      "theta": {"type": "number", "description": "position reference, rad"},
      "omega": {"type": "number", "description": "velocity reference, rad/s"},
      "tau": {"type": "number", "description": "force reference, N·m"},
      "tau_comp": {"type": "number", "description": "gravity compensation torque, N·m"}
    }}}
  }
}"#;

const STATUS_SCHEMA: &str = r#"{
  "title": "hpm.Status",
  "description": "Boards' modes and faults, the coupling phase, and the live view's counters.",
  "type": "object",
  "properties": {
    "time_s": {"type": "number", "description": "time since coupling or episode start, s"},
    "phase": {"type": "string", "enum": ["align", "ramp", "coupled"]},
    "alpha": {"type": "number", "description": "coupling gain, 0..1"},
    "boards": {"type": "array", "items": {"type": "object", "properties": {
      "arm": {"type": "string"}, "board": {"type": "integer"}, "ready": {"type": "boolean"},
      "mode": {"type": ["string", "null"]}, "fault": {"type": ["string", "null"]},
      "fault_joint": {"type": ["integer", "null"]},
      "limits": {"type": "array", "items": {"type": "string"}},
      "losses": {"type": "integer"}
    }}},
    "live": {"type": "object", "properties": {
      "offered": {"type": "integer"}, "queued": {"type": "integer"},
      "dropped": {"type": "integer"}, "published": {"type": "integer"}
    }}
  }
}"#;

#[derive(Serialize)]
struct JointStateMsg<'a> {
    name: &'a str,
    theta: f32,
    omega: f32,
    tau: f32,
}

#[derive(Serialize)]
struct StateMsg<'a> {
    time_s: f64,
    joints: Vec<JointStateMsg<'a>>,
}

#[derive(Serialize)]
struct JointCommandMsg<'a> {
    name: &'a str,
    theta: f32,
    omega: f32,
    tau: f32,
    tau_comp: f32,
}

#[derive(Serialize)]
struct CommandMsg<'a> {
    time_s: f64,
    joints: Vec<JointCommandMsg<'a>>,
}

#[derive(Serialize)]
struct LiveCountsMsg {
    offered: u64,
    queued: u64,
    dropped: u64,
    published: u64,
}

#[derive(Serialize)]
struct StatusMsg<'a> {
    time_s: f64,
    #[serde(flatten)]
    status: &'a LiveStatus,
    live: LiveCountsMsg,
}

fn state_msg<'a>(names: &'a [String], s: &ArmState, time_s: f64) -> StateMsg<'a> {
    let joints = (0..s.theta.len().min(s.omega.len()).min(s.tau.len()))
        .map(|k| JointStateMsg {
            name: names.get(k).map_or("", String::as_str),
            theta: s.theta[k],
            omega: s.omega[k],
            tau: s.tau[k],
        })
        .collect();
    StateMsg { time_s, joints }
}

/// The encoder thread: frames → JSON → SDK, until the sender is gone.
fn encode_loop(rx: Receiver<LiveFrame>, ch: Channels, names: Vec<String>, counters: Arc<Counters>) {
    let mut buf = Vec::with_capacity(1024);
    let mut log = |channel: &RawChannel, msg: &dyn ErasedJson| -> bool {
        // Nobody subscribed: skip the encoding.
        if !channel.has_sinks() {
            return false;
        }
        buf.clear();
        if let Err(e) = msg.write_json(&mut buf) {
            tracing::warn!(
                "live view: a {} message did not encode: {e}",
                channel.topic()
            );
            return false;
        }
        channel.log(&buf);
        true
    };
    while let Ok(f) = rx.recv() {
        let mut any = false;
        if !f.leader.theta.is_empty() {
            any |= log(&ch.leader, &state_msg(&names, &f.leader, f.time_s));
        }
        if !f.follower.theta.is_empty() {
            any |= log(&ch.follower, &state_msg(&names, &f.follower, f.time_s));
        }
        if !f.follower_command.is_empty() {
            let joints = f
                .follower_command
                .iter()
                .enumerate()
                .map(|(k, c)| JointCommandMsg {
                    name: names.get(k).map_or("", String::as_str),
                    theta: c.position,
                    omega: c.velocity,
                    tau: c.torque,
                    tau_comp: c.compensation_torque,
                })
                .collect();
            any |= log(
                &ch.command,
                &CommandMsg {
                    time_s: f.time_s,
                    joints,
                },
            );
        }
        if let Some(status) = &f.status {
            let c = counters.snapshot();
            any |= log(
                &ch.status,
                &StatusMsg {
                    time_s: f.time_s,
                    status,
                    live: LiveCountsMsg {
                        offered: c.offered,
                        queued: c.queued,
                        dropped: c.dropped,
                        published: c.published,
                    },
                },
            );
        }
        if any {
            counters.published.fetch_add(1, Ordering::Relaxed);
        }
    }
}

/// JSON encoding behind one object-safe call, so one closure logs every message type.
trait ErasedJson {
    fn write_json(&self, out: &mut Vec<u8>) -> serde_json::Result<()>;
}

impl<T: Serialize> ErasedJson for T {
    fn write_json(&self, out: &mut Vec<u8>) -> serde_json::Result<()> {
        serde_json::to_writer(out, self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_recorded_tick_splits_into_states_and_commands() {
        let follower = [0.1, 0.2, 1.0, 2.0, -1.0, -2.0];
        let leader = [0.3, 0.4, 3.0, 4.0, -3.0, -4.0];
        let command = [0.5, 0.6, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0];
        let tick = dataset::Tick {
            timestamp: 0.25,
            follower: &follower,
            leader: &leader,
            command: &command,
        };
        let f = LiveFrame::of_tick(&tick);
        assert_eq!(f.time_s, 0.25);
        assert_eq!(f.follower.theta, [0.1, 0.2]);
        assert_eq!(f.follower.omega, [1.0, 2.0]);
        assert_eq!(f.leader.tau, [-3.0, -4.0]);
        assert_eq!(f.follower_command.len(), 2);
        assert_eq!(f.follower_command[1].position, 0.6);
        assert_eq!(f.follower_command[1].velocity, 6.0);
        assert_eq!(f.follower_command[0].torque, 7.0);
        assert_eq!(f.follower_command[1].compensation_torque, 10.0);
    }

    #[test]
    fn modes_and_faults_are_named_as_the_protocol_names_them() {
        for m in [
            Mode::Stopped,
            Mode::BilateralLeader,
            Mode::Fault,
            Mode::Timeout,
        ] {
            assert_eq!(mode_name(m), format!("{m:?}"));
        }
        for f in [
            FaultCode::OverSpeed,
            FaultCode::GateDriver,
            FaultCode::NonFinite,
            FaultCode::OverTemperature,
        ] {
            assert_eq!(fault_name(f), format!("{f:?}"));
        }
    }

    #[test]
    fn limit_flags_are_named() {
        let flags = LimitFlags(LimitFlags::TORQUE | LimitFlags::GAIN_RAMP);
        assert_eq!(limit_names(flags), ["torque", "gain_ramp"]);
        assert!(limit_names(LimitFlags(0)).is_empty());
    }
}
