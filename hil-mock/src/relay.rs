//! A minimal bilateral-teleoperation relay speaking the board protocol: a stand-in for the
//! host's relay in the rig's own tests and benchmarks.
//!
//! [`Teleop`] is the protocol logic with no I/O: per board Hello → Configure (the robot
//! file's [`robot::Robot::board_configs`]) → wait for telemetry with joints; once every board
//! is there, Arm (leader boards `BilateralLeader`, follower boards `BilateralFollower`) and
//! from then on, each time every board has reported a newer tick (or [`Teleop::flush`] is
//! called after a timeout), one Command per board: each joint's command is the other arm's
//! (θ, ω, τ) of the same joint plus this arm's gravity torque at its own angles
//! ([`robot::Chain::gravity_torques`], locked joints at their lock position). It keeps the
//! host-side link counters of every board ([`HostCounters`]).
//!
//! [`teleoperate`] drives it over the rig's in-process ports on tokio. A relay does not
//! re-arm a board that reset: like the host, it reconnects and configures, and leaves it
//! Stopped.

use std::future::Future;
use std::time::Duration;

use protocol::{
    ArmMode, BoardConfig, Command, ConfigureResult, Decoder, Hello, JointCommand, LinkCounters,
    Telemetry, ToBoard, ToHost, MAX_FRAME, PROTOCOL_VERSION, SCHEMA_HASH,
};
use robot::{Chain, Robot};
use tokio::io::{AsyncReadExt, AsyncWriteExt, DuplexStream, WriteHalf};
use tokio::sync::mpsc;

use crate::rig::{RigCore, RigPort};
use crate::world::Arm;

/// What the host side saw on one board's link.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct HostCounters {
    /// The host decoder's counters (accepted frames, CRC / COBS / … rejects).
    pub decoder: LinkCounters,
    /// Telemetry frames received.
    pub telemetry: u64,
    /// Telemetry frames missing, from gaps in the board's tick.
    pub telemetry_lost: u64,
    /// Command frames sent.
    pub commands_sent: u64,
    /// Commands whose sequence number came back in telemetry.
    pub commands_echoed: u64,
    /// Largest round trip from a command to the telemetry echoing it, in board ticks
    /// (1 on a perfect link: computed from tick k, applied and echoed at tick k + 1).
    pub round_trip_max: u32,
    /// Sum of the round trips (for the mean), board ticks.
    pub round_trip_sum: u64,
    /// The board's tick went backwards or its telemetry lost its joints: it restarted.
    pub board_restarts: u32,
    /// The stream ended (read end of file).
    pub disconnects: u32,
    /// A replacement stream was plugged in.
    pub reconnects: u32,
    /// Configure answers that were not Accepted.
    pub configure_rejected: u32,
    /// The board decoder's counters, from its latest Diagnostics.
    pub board_decoder: LinkCounters,
    /// Arm requests sent again because the board still reported Stopped (a lost Arm).
    pub arms_resent: u32,
}

impl HostCounters {
    /// Mean round trip, board ticks.
    pub fn round_trip_mean(&self) -> f64 {
        if self.commands_echoed == 0 {
            0.0
        } else {
            self.round_trip_sum as f64 / self.commands_echoed as f64
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    Hello,
    Configure,
    Ready,
    Armed,
}

struct RelayBoard {
    arm: Arm,
    id: u8,
    joints: Vec<usize>,
    config: Option<BoardConfig>,
    decoder: Box<Decoder<ToHost>>,
    seq: u32,
    phase: Phase,
    latest: Option<Telemetry>,
    fresh: bool,
    sent_at: std::collections::VecDeque<(u32, u32)>,
    armed_at: u32,
    last_sent: u32,
    counters: HostCounters,
}

impl RelayBoard {
    /// The latest telemetry was produced after the board received the last frame we sent.
    fn caught_up(&self) -> bool {
        self.latest
            .as_ref()
            .is_some_and(|t| t.last_host_seq == self.last_sent)
    }
}

/// The relay's protocol logic (see the module docs). A round ends, and every armed board is
/// sent its command, when each armed board's telemetry echoes the last frame sent to it.
pub struct Teleop {
    chain: Chain,
    boards: Vec<RelayBoard>,
    n_joints: usize,
    lock_positions: Vec<Option<f64>>,
    armed_once: bool,
    /// A round has been commanded since the session's Arms: telemetry from before the Arm
    /// tick (queued while the boards idled) no longer arrives, so a board still Stopped
    /// 50 ticks on really lost its Arm.
    commanded_since_arm: bool,
    buf: Vec<u8>,
}

impl Teleop {
    /// A relay for `robot`'s boards on both arms, in the order of `boards`
    /// (arm, board id, joints).
    pub fn new(robot: &Robot, boards: &[(Arm, u8, Vec<usize>)]) -> Teleop {
        let configs = robot.board_configs();
        Teleop {
            chain: Chain::from_robot(robot),
            n_joints: robot.joints.len(),
            lock_positions: robot
                .joints
                .iter()
                .map(|j| j.locked.then_some(j.lock_position))
                .collect(),
            boards: boards
                .iter()
                .map(|(arm, id, joints)| RelayBoard {
                    arm: *arm,
                    id: *id,
                    joints: joints.clone(),
                    config: configs
                        .iter()
                        .find(|(i, _)| i == id)
                        .map(|(_, c)| c.clone()),
                    decoder: Box::new(Decoder::new()),
                    seq: 1,
                    phase: Phase::Hello,
                    latest: None,
                    fresh: false,
                    sent_at: Default::default(),
                    armed_at: 0,
                    last_sent: 0,
                    counters: HostCounters::default(),
                })
                .collect(),
            armed_once: false,
            commanded_since_arm: false,
            buf: vec![0; MAX_FRAME],
        }
    }

    /// The host-side counters of every board, in construction order.
    pub fn counters(&self) -> Vec<(Arm, u8, HostCounters)> {
        self.boards
            .iter()
            .map(|b| {
                let mut c = b.counters;
                c.decoder = b.decoder.counters();
                (b.arm, b.id, c)
            })
            .collect()
    }

    /// Whether every board has been armed once (the session runs).
    pub fn session_started(&self) -> bool {
        self.armed_once
    }

    /// Command frames sent so far, all boards.
    pub fn commands_sent(&self) -> u64 {
        self.boards.iter().map(|b| b.counters.commands_sent).sum()
    }

    fn send(&mut self, i: usize, msg: &ToBoard, out: &mut dyn FnMut(usize, &[u8])) {
        let b = &mut self.boards[i];
        if let Ok(n) = protocol::encode(b.id, b.seq, msg, &mut self.buf) {
            if matches!(msg, ToBoard::Command(_)) {
                b.counters.commands_sent += 1;
                let tick = b.latest.as_ref().map_or(0, |t| t.tick);
                b.sent_at.push_back((b.seq, tick));
                if b.sent_at.len() > 256 {
                    b.sent_at.pop_front();
                }
            }
            b.last_sent = b.seq;
            b.seq = b.seq.wrapping_add(1);
            out(i, &self.buf[..n]);
        }
    }

    /// Opens every board's session (sends Hello); call once.
    pub fn start(&mut self, out: &mut dyn FnMut(usize, &[u8])) {
        for i in 0..self.boards.len() {
            self.hello(i, out);
        }
    }

    fn hello(&mut self, i: usize, out: &mut dyn FnMut(usize, &[u8])) {
        self.boards[i].phase = Phase::Hello;
        let hello = ToBoard::Hello(Hello {
            protocol_version: PROTOCOL_VERSION,
            schema_hash: SCHEMA_HASH,
        });
        self.send(i, &hello, out);
    }

    /// Resends what a board in the handshake has not answered (call every ~100 ms).
    pub fn retry(&mut self, out: &mut dyn FnMut(usize, &[u8])) {
        for i in 0..self.boards.len() {
            match self.boards[i].phase {
                Phase::Hello => self.hello(i, out),
                Phase::Configure => self.configure(i, out),
                _ => {}
            }
        }
    }

    fn configure(&mut self, i: usize, out: &mut dyn FnMut(usize, &[u8])) {
        self.boards[i].phase = Phase::Configure;
        // A board that timed out (link loss) only takes a configuration once Stopped.
        self.send(i, &ToBoard::Stop, out);
        if let Some(c) = self.boards[i].config.clone() {
            self.send(i, &ToBoard::Configure(c), out);
        }
    }

    /// The stream of board `i` ended.
    pub fn disconnected(&mut self, i: usize) {
        if let Some(b) = self.boards.get_mut(i) {
            b.counters.disconnects += 1;
            b.decoder.reset();
        }
    }

    /// A new stream of board `i` was plugged in: the handshake starts again.
    pub fn reconnected(&mut self, i: usize, out: &mut dyn FnMut(usize, &[u8])) {
        if let Some(b) = self.boards.get_mut(i) {
            b.counters.reconnects += 1;
            b.latest = None;
            b.fresh = false;
        }
        self.hello(i, out);
    }

    /// Bytes from board `i`; answers handshake steps and, when a round is complete, sends
    /// every board its command.
    pub fn receive(&mut self, i: usize, bytes: &[u8], out: &mut dyn FnMut(usize, &[u8])) {
        let mut frames = Vec::new();
        if let Some(b) = self.boards.get_mut(i) {
            b.decoder.feed_slice(bytes, |r| {
                if let Ok(f) = r {
                    frames.push(f.msg);
                }
            });
        }
        for msg in frames {
            self.handle(i, msg, out);
        }
        // A round is complete when every armed board has answered our last frame: causal,
        // so in lockstep each command is computed from the same ticks whatever the timing.
        let fresh = self.boards.get(i).is_some_and(|b| b.fresh);
        if self.armed_once
            && fresh
            && self
                .boards
                .iter()
                .all(|b| b.phase != Phase::Armed || b.caught_up())
        {
            self.flush(out);
        }
    }

    fn handle(&mut self, i: usize, msg: ToHost, out: &mut dyn FnMut(usize, &[u8])) {
        match msg {
            ToHost::HelloAck(_) if self.boards[i].phase == Phase::Hello => self.configure(i, out),
            ToHost::ConfigureResult(r) if self.boards[i].phase == Phase::Configure => {
                if r == ConfigureResult::Accepted {
                    self.boards[i].phase = Phase::Ready;
                } else {
                    self.boards[i].counters.configure_rejected += 1;
                }
            }
            ToHost::Telemetry(t) => self.telemetry(i, t, out),
            ToHost::Diagnostics(d) => self.boards[i].counters.board_decoder = d.link,
            _ => {}
        }
    }

    fn telemetry(&mut self, i: usize, t: Telemetry, out: &mut dyn FnMut(usize, &[u8])) {
        let b = &mut self.boards[i];
        b.counters.telemetry += 1;
        let restarted = match &b.latest {
            Some(prev) => t.tick < prev.tick || (!prev.joints.is_empty() && t.joints.is_empty()),
            None => false,
        };
        if let Some(prev) = &b.latest {
            if t.tick > prev.tick + 1 && !restarted {
                b.counters.telemetry_lost += u64::from(t.tick - prev.tick - 1);
            }
        }
        while let Some(&(seq, tick)) = b.sent_at.front() {
            if seq > t.last_host_seq {
                break;
            }
            b.sent_at.pop_front();
            if seq == t.last_host_seq {
                let rt = t.tick.saturating_sub(tick);
                b.counters.commands_echoed += 1;
                b.counters.round_trip_max = b.counters.round_trip_max.max(rt);
                b.counters.round_trip_sum += u64::from(rt);
            }
        }
        let has_joints = !t.joints.is_empty();
        // An Arm that never arrived: ask again (every 50 ticks at most).
        let lost_arm = self.commanded_since_arm
            && b.phase == Phase::Armed
            && t.mode == protocol::Mode::Stopped
            && t.tick >= b.armed_at.saturating_add(50);
        b.latest = Some(t);
        b.fresh = true;
        if restarted && b.phase == Phase::Armed {
            b.counters.board_restarts += 1;
            b.sent_at.clear();
            self.hello(i, out);
            return;
        }
        if lost_arm && !restarted {
            self.boards[i].counters.arms_resent += 1;
            self.arm(i, out);
        }
        if !self.armed_once && has_joints && self.boards.iter().all(|b| b.phase == Phase::Ready) {
            let all_have_joints = self
                .boards
                .iter()
                .all(|b| b.latest.as_ref().is_some_and(|t| !t.joints.is_empty()));
            if all_have_joints {
                for k in 0..self.boards.len() {
                    self.arm(k, out);
                }
                self.armed_once = true;
                self.commanded_since_arm = false;
            }
        }
    }

    fn arm(&mut self, i: usize, out: &mut dyn FnMut(usize, &[u8])) {
        let mode = match self.boards[i].arm {
            Arm::Leader => ArmMode::BilateralLeader,
            Arm::Follower => ArmMode::BilateralFollower,
        };
        self.send(i, &ToBoard::Arm(mode), out);
        let b = &mut self.boards[i];
        b.phase = Phase::Armed;
        b.armed_at = b.latest.as_ref().map_or(0, |t| t.tick);
    }

    /// Angles of one arm from the latest telemetry (locked joints at their lock position).
    fn arm_angles(&self, arm: Arm) -> Vec<f64> {
        let mut q: Vec<f64> = self
            .lock_positions
            .iter()
            .map(|l| l.unwrap_or(0.0))
            .collect();
        for b in self.boards.iter().filter(|b| b.arm == arm) {
            if let Some(t) = &b.latest {
                for (k, s) in t.joints.iter().enumerate() {
                    if let Some(&j) = b.joints.get(k) {
                        q[j] = f64::from(s.position);
                    }
                }
            }
        }
        q
    }

    /// Sends every armed board its command now, from the latest telemetry (call after a
    /// round timed out; [`Teleop::receive`] calls it when a round is complete).
    pub fn flush(&mut self, out: &mut dyn FnMut(usize, &[u8])) {
        if !self.armed_once {
            return;
        }
        let gravity = [
            self.chain.gravity_torques(&self.arm_angles(Arm::Leader)),
            self.chain.gravity_torques(&self.arm_angles(Arm::Follower)),
        ];
        let mut states = [vec![None; self.n_joints], vec![None; self.n_joints]];
        for b in &self.boards {
            let a = usize::from(b.arm == Arm::Follower);
            if let Some(t) = &b.latest {
                for (k, s) in t.joints.iter().enumerate() {
                    if let Some(&j) = b.joints.get(k) {
                        states[a][j] = Some(*s);
                    }
                }
            }
        }
        for i in 0..self.boards.len() {
            let b = &self.boards[i];
            if b.phase != Phase::Armed {
                continue;
            }
            let (me, other) = match b.arm {
                Arm::Leader => (0, 1),
                Arm::Follower => (1, 0),
            };
            let mut joints = protocol::Joints::new();
            for &j in &b.joints {
                let s = states[other][j].unwrap_or_default();
                let _ = joints.push(JointCommand {
                    position: s.position,
                    velocity: s.velocity,
                    torque: s.torque,
                    compensation_torque: gravity[me][j] as f32,
                });
            }
            self.send(i, &ToBoard::Command(Command { joints }), out);
        }
        self.commanded_since_arm = true;
        for b in &mut self.boards {
            b.fresh = false;
        }
    }
}

/// Drives `core` and a [`Teleop`] on this thread, bytes passed straight between them (the
/// lockstep rule with no transport and no clock), until the episode has run `seconds` (or
/// `max_ticks` ticks passed); calls `observe` after every tick. Returns the host-side
/// counters.
pub fn run_on_core(
    robot: &Robot,
    core: &mut RigCore,
    seconds: f64,
    max_ticks: u64,
    mut observe: impl FnMut(&RigCore),
) -> Vec<(Arm, u8, HostCounters)> {
    let specs: Vec<_> = core
        .slots()
        .iter()
        .map(|s| (s.arm, s.info.id, s.info.joints.clone()))
        .collect();
    let mut teleop = Teleop::new(robot, &specs);
    let mut to_boards: Vec<(usize, Vec<u8>)> = Vec::new();
    teleop.start(&mut |i, b| to_boards.push((i, b.to_vec())));
    let mut buf = vec![0u8; 4096];
    let first = core.tick();
    while !(core.episode_started() && core.episode_time() >= seconds - 0.5 * core.dt())
        && core.tick() - first < max_ticks
    {
        for (i, b) in to_boards.drain(..) {
            core.receive(i, &b);
        }
        core.step();
        observe(core);
        for i in 0..specs.len() {
            loop {
                let n = core.transmit(i, &mut buf);
                if n == 0 {
                    break;
                }
                teleop.receive(i, &buf[..n], &mut |k, b| to_boards.push((k, b.to_vec())));
            }
        }
        if core.tick().is_multiple_of(200) && !teleop.session_started() {
            teleop.retry(&mut |k, b| to_boards.push((k, b.to_vec())));
        }
    }
    teleop.counters()
}

/// Default longest wait (wall) for the rest of a round's telemetry before commanding anyway;
/// keep it below the rig's `lockstep_timeout`.
pub const ROUND_TIMEOUT: Duration = Duration::from_millis(500);
/// Handshake retry period.
const RETRY: Duration = Duration::from_millis(200);

enum Event {
    Bytes(usize, Vec<u8>),
    Closed(usize),
    Plugged(usize, DuplexStream),
}

fn spawn_reader(
    i: usize,
    mut read: tokio::io::ReadHalf<DuplexStream>,
    tx: mpsc::UnboundedSender<Event>,
) {
    tokio::spawn(async move {
        let mut buf = vec![0u8; 4096];
        loop {
            match read.read(&mut buf).await {
                Ok(0) | Err(_) => {
                    let _ = tx.send(Event::Closed(i));
                    break;
                }
                Ok(n) => {
                    if tx.send(Event::Bytes(i, buf[..n].to_vec())).is_err() {
                        break;
                    }
                }
            }
        }
    });
}

/// Runs [`Teleop`] over the rig's in-process `ports` until `until` completes; returns the
/// host-side counters of every board. Must run inside a tokio runtime.
pub async fn teleoperate(
    robot: &Robot,
    ports: Vec<RigPort>,
    until: impl Future<Output = ()>,
) -> Vec<(Arm, u8, HostCounters)> {
    teleoperate_with(robot, ports, until, ROUND_TIMEOUT).await
}

/// [`teleoperate`] with an explicit round timeout (wall): how long to wait for the rest of
/// a round's telemetry (lost to a link fault) before commanding from what is there.
pub async fn teleoperate_with(
    robot: &Robot,
    ports: Vec<RigPort>,
    until: impl Future<Output = ()>,
    round_timeout: Duration,
) -> Vec<(Arm, u8, HostCounters)> {
    let specs: Vec<(Arm, u8, Vec<usize>)> = ports
        .iter()
        .map(|p| (p.arm, p.board_id, p.joints.clone()))
        .collect();
    let mut teleop = Teleop::new(robot, &specs);
    let (tx, mut rx) = mpsc::unbounded_channel();
    let mut writers: Vec<Option<WriteHalf<DuplexStream>>> = Vec::new();
    for (i, port) in ports.into_iter().enumerate() {
        let (read, write) = tokio::io::split(port.stream);
        spawn_reader(i, read, tx.clone());
        writers.push(Some(write));
        let (tx, mut replugs) = (tx.clone(), port.replugs);
        tokio::spawn(async move {
            while let Some(s) = replugs.recv().await {
                if tx.send(Event::Plugged(i, s)).is_err() {
                    break;
                }
            }
        });
    }
    let mut outbox: Vec<(usize, Vec<u8>)> = Vec::new();
    teleop.start(&mut |i, b| outbox.push((i, b.to_vec())));
    tokio::pin!(until);
    let mut retry = tokio::time::interval(RETRY);
    let mut round_deadline: Option<tokio::time::Instant> = None;
    loop {
        for (i, bytes) in outbox.drain(..) {
            if let Some(w) = writers[i].as_mut() {
                if w.write_all(&bytes).await.is_err() {
                    writers[i] = None;
                }
            }
        }
        let deadline = round_deadline;
        tokio::select! {
            _ = &mut until => break,
            _ = retry.tick() => teleop.retry(&mut |i, b| outbox.push((i, b.to_vec()))),
            _ = async {
                match deadline {
                    Some(d) => tokio::time::sleep_until(d).await,
                    None => std::future::pending().await,
                }
            } => {
                teleop.flush(&mut |i, b| outbox.push((i, b.to_vec())));
                round_deadline = None;
            }
            ev = rx.recv() => match ev {
                None => break,
                Some(Event::Bytes(i, bytes)) => {
                    // Only commands close a round: an Arm sent again (a board still reported
                    // Stopped, e.g. from telemetry queued before it was armed) must not cancel
                    // the round's deadline, or a lockstep rig and this relay wait on each other.
                    let before = teleop.commands_sent();
                    teleop.receive(i, &bytes, &mut |i, b| outbox.push((i, b.to_vec())));
                    let flushed = teleop.commands_sent() > before;
                    if flushed {
                        round_deadline = None;
                    } else if round_deadline.is_none() && teleop.session_started() {
                        round_deadline = Some(tokio::time::Instant::now() + round_timeout);
                    }
                }
                Some(Event::Closed(i)) => {
                    writers[i] = None;
                    teleop.disconnected(i);
                }
                Some(Event::Plugged(i, stream)) => {
                    let (read, write) = tokio::io::split(stream);
                    writers[i] = Some(write);
                    spawn_reader(i, read, tx.clone());
                    teleop.reconnected(i, &mut |i, b| outbox.push((i, b.to_vec())));
                }
            }
        }
    }
    teleop.counters()
}
