//! One tokio task per board: connect, handshake, configure, then stream — commands down from
//! a channel, telemetry up into a shared event channel — and reconnect after a reset or a
//! lost transport without ever re-arming by itself.
//!
//! A board reset shows as its tick going backwards or its telemetry carrying no joints
//! (unconfigured); a pulled cable as end of file or an I/O error. Either way the task
//! reports [`BoardEvent::Lost`], drops every request queued meanwhile, reopens the
//! [`Connector`] (or reuses the transport after a reset), handshakes and configures again,
//! and reports [`BoardEvent::Ready`]: the board is then Stopped, and only a new
//! [`BoardRequest::Arm`] energises it.
//!
//! As found: before sending anything but Hello, every session reads the board's first
//! telemetry and reports its mode and latched fault ([`Found`], in [`BoardEvent::Ready`]);
//! a board found in any mode but Stopped is logged as found before it is Stopped. Only an
//! observe-only session ([`BoardSpec::leave_as_found`], `hpm status`) leaves a board it
//! finds in another mode (Timeout or Fault latched by an earlier host, or energised by
//! another one) exactly as found at first contact: no Stop, no Configure, no Command, and no
//! Stop at shutdown, so it changes nothing. A reconnect after a loss always Stops and
//! configures the board, whatever the session. A board left as found is taken over by the
//! first Arm or Stop: Stop and the configuration, then what was asked.

use super::{BoardSession, BoxIo, Connector, LinkError, LinkStats};
use crate::pair::{LinkClock, LOCKSTEP_BACKSTOP};
use protocol::{
    ArmMode, BoardConfig, Command, Diagnostics, Fault, FaultCode, Frame, HelloAck, Mode, Telemetry,
    ToBoard, ToHost,
};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::sync::mpsc;
use tracing::{debug, info, warn};

/// Which arm of the bilateral pair.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum ArmSide {
    /// Moved by the operator (or, at run time, by the planner's reference).
    Leader,
    /// Touches the world.
    Follower,
}

impl ArmSide {
    /// `"leader"` or `"follower"` (as in port names' `{arm}`).
    pub fn name(self) -> &'static str {
        match self {
            ArmSide::Leader => "leader",
            ArmSide::Follower => "follower",
        }
    }
}

impl std::fmt::Display for ArmSide {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// What a board task needs to know about its board.
#[derive(Debug, Clone)]
pub struct BoardSpec {
    /// Which arm it belongs to.
    pub arm: ArmSide,
    /// Board id (frame header), from the robot description.
    pub board_id: u8,
    /// Configuration sent after every handshake.
    pub config: BoardConfig,
    /// How long to wait for an answer (HelloAck, ConfigureResult).
    pub reply_timeout: Duration,
    /// How long to wait for a transport to open.
    pub connect_timeout: Duration,
    /// Telemetry silence after which the transport counts as lost.
    pub silence_timeout: Duration,
    /// Give up after this many failed connection attempts in a row (0 = never).
    pub max_attempts: u32,
    /// The clock the board runs on (says what a silence means).
    pub clock: LinkClock,
    /// Telemetry frames received by every board task of the session together: on a lockstep
    /// rig, the rig's time as the host sees it run (a board silent while the others' frames
    /// keep coming is lost; every board silent is a rig waiting for the host).
    pub progress: Arc<AtomicU64>,
    /// Lockstep: frames of the other boards after this board's last one that make it lost
    /// (`silence_timeout` of rig time).
    pub silence_frames: u64,
    /// Observe-only session: at first contact, a board found in a mode other than Stopped
    /// (with its configuration) is left as found. Reconnects Stop it regardless.
    pub leave_as_found: bool,
}

/// How often a silent lockstep board task looks at the others' progress (wall).
const LOCKSTEP_POLL: Duration = Duration::from_millis(50);

/// A board's mode and latched fault as a session found them, before sending it anything
/// but Hello.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Found {
    /// Mode in the board's first telemetry.
    pub mode: Mode,
    /// Latched fault in it.
    pub fault: Fault,
}

impl std::fmt::Display for Found {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:?}", self.mode)?;
        if self.fault.code != FaultCode::None {
            write!(
                f,
                " (fault {:?} on joint {})",
                self.fault.code, self.fault.joint
            )?;
        }
        Ok(())
    }
}

/// What the control loop asks a board task to do.
#[derive(Debug, Clone)]
pub enum BoardRequest {
    /// Stream this reference.
    Command(Command),
    /// Energise in this mode.
    Arm(ArmMode),
    /// Power stage off.
    Stop,
    /// Send Stop, then end the task.
    Shutdown,
}

/// What a board task reports.
#[derive(Debug, Clone)]
pub enum BoardEvent {
    /// Handshaken (first time or after a reconnect): the board is Stopped and configured,
    /// or, in an observe-only session's first contact, left as found until the first Arm or
    /// Stop.
    Ready {
        /// Board.
        arm: ArmSide,
        /// Board id.
        board: u8,
        /// What it said in the handshake.
        info: HelloAck,
        /// Whether this follows a loss (reset or transport).
        reconnect: bool,
        /// Its mode and latched fault before this session sent it anything but Hello
        /// (`None`: no telemetry came within the reply timeout).
        found: Option<Found>,
        /// Whether it was left as found (not Stopped, not configured).
        left_as_found: bool,
    },
    /// A telemetry frame, with its arrival time.
    Telemetry {
        /// Board.
        arm: ArmSide,
        /// Board id.
        board: u8,
        /// The frame.
        telemetry: Telemetry,
        /// When it was decoded.
        at: Instant,
    },
    /// A diagnostics frame.
    Diagnostics {
        /// Board.
        arm: ArmSide,
        /// Board id.
        board: u8,
        /// The frame.
        diagnostics: Diagnostics,
    },
    /// The board reset or its transport was lost; the task is reconnecting.
    Lost {
        /// Board.
        arm: ArmSide,
        /// Board id.
        board: u8,
        /// What was seen.
        reason: String,
    },
    /// The task gave up (refused handshake, rejected configuration, too many attempts).
    Failed {
        /// Board.
        arm: ArmSide,
        /// Board id.
        board: u8,
        /// Why.
        error: Arc<LinkError>,
    },
}

/// The control loop's handle on one board task.
#[derive(Debug, Clone)]
pub struct BoardHandle {
    /// Which arm.
    pub arm: ArmSide,
    /// Board id.
    pub board_id: u8,
    /// Requests to the task.
    pub requests: mpsc::Sender<BoardRequest>,
    /// Its link statistics, updated by the task.
    pub stats: Arc<Mutex<LinkStats>>,
}

impl BoardHandle {
    /// Queues a request; false if the task has ended.
    pub fn request(&self, req: BoardRequest) -> bool {
        self.requests.try_send(req).is_ok()
    }

    /// A copy of the link statistics.
    pub fn stats(&self) -> LinkStats {
        self.stats.lock().map(|s| s.clone()).unwrap_or_default()
    }
}

/// Starts the task of one board.
pub fn spawn_board(
    spec: BoardSpec,
    connector: Connector,
    events: mpsc::Sender<BoardEvent>,
) -> BoardHandle {
    let (tx, rx) = mpsc::channel(256);
    let stats = Arc::new(Mutex::new(LinkStats::default()));
    let handle = BoardHandle {
        arm: spec.arm,
        board_id: spec.board_id,
        requests: tx,
        stats: stats.clone(),
    };
    tokio::spawn(run(spec, connector, rx, events, stats));
    handle
}

/// Why streaming ended.
enum End {
    /// The board reset; the transport is still good.
    Reset(BoxIo, String),
    /// The transport is gone.
    Lost(String),
    /// Shutdown requested or the control loop is gone.
    Shutdown,
}

async fn run(
    spec: BoardSpec,
    mut connector: Connector,
    mut requests: mpsc::Receiver<BoardRequest>,
    events: mpsc::Sender<BoardEvent>,
    stats: Arc<Mutex<LinkStats>>,
) {
    let (arm, board) = (spec.arm, spec.board_id);
    let mut reuse: Option<BoxIo> = None;
    let mut reconnect = false;
    let mut failures = 0u32;
    loop {
        if events.is_closed() {
            // The host side is gone (links shut down): nobody to reconnect for.
            return;
        }
        let io = match reuse.take() {
            Some(io) => io,
            None => match connector.connect(spec.connect_timeout).await {
                Ok(io) => io,
                Err(_) if events.is_closed() => return,
                Err(e) => {
                    failures += 1;
                    warn!(%arm, board, "cannot open {}: {e}", connector.describe());
                    if spec.max_attempts != 0 && failures >= spec.max_attempts {
                        let _ = events
                            .send(BoardEvent::Failed {
                                arm,
                                board,
                                error: Arc::new(e.into()),
                            })
                            .await;
                        return;
                    }
                    tokio::time::sleep(Duration::from_millis(100)).await;
                    continue;
                }
            },
        };
        let opened = match open_session(io, &spec, !reconnect).await {
            Ok(s) => s,
            Err(e) if is_fatal(&e) => {
                let _ = events
                    .send(BoardEvent::Failed {
                        arm,
                        board,
                        error: Arc::new(e),
                    })
                    .await;
                return;
            }
            Err(e) => {
                failures += 1;
                warn!(%arm, board, "handshake failed: {e}");
                if spec.max_attempts != 0 && failures >= spec.max_attempts {
                    let _ = events
                        .send(BoardEvent::Failed {
                            arm,
                            board,
                            error: Arc::new(e),
                        })
                        .await;
                    return;
                }
                continue;
            }
        };
        let (session, found, as_found) = opened;
        failures = 0;
        // Whatever was asked while the board was away is stale: an Arm in particular must
        // come again, after Ready.
        while requests.try_recv().is_ok() {}
        let info = *session.info();
        if reconnect {
            info!(%arm, board, "board link re-established; board Stopped, waiting for an explicit Arm");
        }
        if events
            .send(BoardEvent::Ready {
                arm,
                board,
                info,
                reconnect,
                found,
                left_as_found: as_found.is_some(),
            })
            .await
            .is_err()
        {
            return;
        }
        match stream(session, as_found, &spec, &mut requests, &events, &stats).await {
            End::Shutdown => return,
            End::Reset(io, reason) => {
                warn!(%arm, board, "board reset: {reason}");
                reuse = Some(io);
                lost(&events, &stats, arm, board, reason).await;
            }
            End::Lost(reason) => {
                warn!(%arm, board, "board link lost: {reason}");
                lost(&events, &stats, arm, board, reason).await;
            }
        }
        reconnect = true;
    }
}

async fn lost(
    events: &mpsc::Sender<BoardEvent>,
    stats: &Mutex<LinkStats>,
    arm: ArmSide,
    board: u8,
    reason: String,
) {
    if let Ok(mut s) = stats.lock() {
        s.board_restarted();
    }
    let _ = events.send(BoardEvent::Lost { arm, board, reason }).await;
}

/// Whether a link silent since `since` (wall) is lost, and why, on its clock. Real time: a
/// silence of `silence_timeout`. Lockstep: the other boards sent `silence_frames` frames
/// since this board's last one (rig time ran on without it), or — the backstop — nothing at
/// all came for [`LOCKSTEP_BACKSTOP`] of wall time while the stream stayed open.
fn silence_verdict(spec: &BoardSpec, since: Instant, progress_seen: u64) -> Option<String> {
    let silent = since.elapsed();
    match spec.clock {
        LinkClock::RealTime => (silent >= spec.silence_timeout)
            .then(|| format!("no frame for {:?}", spec.silence_timeout)),
        LinkClock::Lockstep => {
            let others = spec
                .progress
                .load(Ordering::Relaxed)
                .saturating_sub(progress_seen);
            if others >= spec.silence_frames {
                Some(format!(
                    "no frame while the other boards sent {others} (the rig ran on {:?} of its \
                     time without this board)",
                    spec.silence_timeout
                ))
            } else if silent >= LOCKSTEP_BACKSTOP {
                Some(format!(
                    "no frame from any board for {LOCKSTEP_BACKSTOP:?} of wall time while the \
                     lockstep rig's stream stayed open: the rig is alive but not ticking (hung)"
                ))
            } else {
                None
            }
        }
    }
}

/// Whether a session error means "do not retry": the board must not be talked to.
fn is_fatal(e: &LinkError) -> bool {
    matches!(
        e,
        LinkError::VersionMismatch { .. }
            | LinkError::SchemaMismatch { .. }
            | LinkError::WrongBoard { .. }
            | LinkError::ConfigRejected { .. }
    )
}

/// Handshakes and reads the board's first telemetry: what was found (mode and fault), and,
/// if the board is left as found, that again. A board is left as found only at the
/// `first_contact` of an observe-only session ([`BoardSpec::leave_as_found`]) and only if it
/// streams its configuration in a mode other than Stopped; otherwise it is Stopped (after
/// saying what it was found in, if not Stopped) and configured.
async fn open_session(
    io: BoxIo,
    spec: &BoardSpec,
    first_contact: bool,
) -> Result<(BoardSession<BoxIo>, Option<Found>, Option<Found>), LinkError> {
    let (arm, board) = (spec.arm, spec.board_id);
    let mut session = BoardSession::connect(io, board, spec.reply_timeout).await?;
    let found = match session.next_telemetry(spec.reply_timeout).await? {
        Some(t) => {
            let found = Found {
                mode: t.mode,
                fault: t.fault,
            };
            // An unconfigured board streams no joints: whatever its mode, configure it.
            let live = found.mode != Mode::Stopped && !t.joints.is_empty();
            if live && spec.leave_as_found && first_contact {
                warn!(%arm, board, "found in {found}; left as found (this session only observes)");
                return Ok((session, Some(found), Some(found)));
            }
            if found.mode == Mode::Stopped {
                info!(%arm, board, "found in {found}");
                stop_and_configure(&mut session, spec).await?;
            } else {
                take_over(&mut session, spec, found).await?;
            }
            Some(found)
        }
        None => {
            info!(%arm, board, "no telemetry within {:?} of the handshake", spec.reply_timeout);
            stop_and_configure(&mut session, spec).await?;
            None
        }
    };
    Ok((session, found, None))
}

/// Takes over a board found in `found` (not Stopped): says what it was, then Stops and
/// configures it.
async fn take_over(
    session: &mut BoardSession<BoxIo>,
    spec: &BoardSpec,
    found: Found,
) -> Result<(), LinkError> {
    warn!(arm = %spec.arm, board = spec.board_id, "found in {found}; sending Stop and the configuration");
    stop_and_configure(session, spec).await
}

/// Stop, then the configuration (a board left energised must be Stopped before Configure).
async fn stop_and_configure(
    session: &mut BoardSession<BoxIo>,
    spec: &BoardSpec,
) -> Result<(), LinkError> {
    session.stop().await?;
    session.configure(&spec.config).await
}

/// Streams until the board resets, the link is lost or the task is shut down. `as_found`:
/// the board was left as found (not Stopped, not configured) and is taken over at the first
/// Arm or Stop; until then commands are not sent and shutdown sends no Stop.
async fn stream(
    mut session: BoardSession<BoxIo>,
    mut as_found: Option<Found>,
    spec: &BoardSpec,
    requests: &mut mpsc::Receiver<BoardRequest>,
    events: &mpsc::Sender<BoardEvent>,
    stats: &Mutex<LinkStats>,
) -> End {
    let (arm, board) = (spec.arm, spec.board_id);
    let decimation = u32::from(spec.config.telemetry_decimation.max(1));
    let mut last_tick: Option<u32> = None;
    let poll = match spec.clock {
        LinkClock::RealTime => spec.silence_timeout,
        LinkClock::Lockstep => LOCKSTEP_POLL,
    };
    let mut silent_since = Instant::now();
    let mut progress_seen = spec.progress.load(Ordering::Relaxed);
    // The silence is judged from the last frame (or the last look), not from the last event:
    // requests (the host's commands, every cycle) must not keep a silent board alive.
    let mut look_at = tokio::time::Instant::now() + poll;
    loop {
        tokio::select! {
            frame = tokio::time::timeout_at(look_at, session.link().recv()) => {
                let frame = match frame {
                    Err(_) => match silence_verdict(spec, silent_since, progress_seen) {
                        Some(reason) => return End::Lost(reason),
                        None => {
                            look_at = tokio::time::Instant::now() + poll;
                            continue;
                        }
                    },
                    Ok(Err(LinkError::Closed)) => return End::Lost("transport closed".into()),
                    Ok(Err(e)) => return End::Lost(e.to_string()),
                    Ok(Ok(f)) => f,
                };
                let at = Instant::now();
                silent_since = at;
                look_at = tokio::time::Instant::now() + poll;
                let counters = session.link().counters();
                let Frame { msg, .. } = frame;
                match msg {
                    ToHost::Telemetry(t) => {
                        let went_back = last_tick.is_some_and(|p| {
                            let d = t.tick.wrapping_sub(p);
                            d == 0 || d > u32::MAX / 2
                        });
                        if went_back || t.joints.is_empty() {
                            let reason = if went_back {
                                format!("tick went back from {} to {}", last_tick.unwrap_or(0), t.tick)
                            } else {
                                "telemetry without joints: the board lost its configuration".into()
                            };
                            return End::Reset(session.into_inner(), reason);
                        }
                        last_tick = Some(t.tick);
                        progress_seen = spec.progress.fetch_add(1, Ordering::Relaxed) + 1;
                        if let Ok(mut s) = stats.lock() {
                            s.telemetry(t.tick, t.last_host_seq, decimation, at);
                            s.host_rejects = counters;
                        }
                        if events.send(BoardEvent::Telemetry { arm, board, telemetry: t, at }).await.is_err() {
                            return End::Shutdown;
                        }
                    }
                    ToHost::Diagnostics(d) => {
                        if let Ok(mut s) = stats.lock() {
                            s.board_counters = Some(d.link);
                        }
                        let _ = events.try_send(BoardEvent::Diagnostics { arm, board, diagnostics: d });
                    }
                    ToHost::HelloAck(a) if session.is_late_hello_ack(&a) => {
                        debug!(%arm, board, "late HelloAck to a Hello sent again: ignored");
                    }
                    ToHost::HelloAck(_) => {
                        // Nobody asked: another host or a confused board. Treat as a reset.
                        return End::Reset(session.into_inner(), "unsolicited HelloAck".into());
                    }
                    other => debug!(%arm, board, "ignored {other:?}"),
                }
            }
            req = requests.recv() => {
                if let (Some(found), Some(BoardRequest::Stop | BoardRequest::Arm(_))) = (as_found, &req) {
                    as_found = None;
                    if let Err(e) = take_over(&mut session, spec, found).await {
                        return End::Lost(e.to_string());
                    }
                }
                let result = match req {
                    None | Some(BoardRequest::Shutdown) => {
                        if as_found.is_none() {
                            let _ = session.stop().await;
                        }
                        return End::Shutdown;
                    }
                    Some(BoardRequest::Stop) => session.stop().await.map(|_| ()),
                    Some(BoardRequest::Arm(mode)) => session.arm(mode).await.map(|_| ()),
                    Some(BoardRequest::Command(_)) if as_found.is_some() => Ok(()),
                    Some(BoardRequest::Command(c)) => {
                        match session.link().send(&ToBoard::Command(c)).await {
                            Ok(seq) => {
                                if let Ok(mut s) = stats.lock() {
                                    s.command_sent(seq, Instant::now());
                                }
                                Ok(())
                            }
                            Err(e) => Err(e),
                        }
                    }
                };
                if let Err(e) = result {
                    return End::Lost(e.to_string());
                }
            }
        }
    }
}
