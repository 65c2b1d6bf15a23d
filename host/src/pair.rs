//! The links of a whole rig (one or both arms): one task per board, and the host's servo
//! cycle on top — wait until every board has sent fresh telemetry (or the deadline passes),
//! hand the assembled arm states to the caller, send its commands, and account the cycle's
//! timing (lateness of the commands, late cycles, board ticks missed).
//!
//! Missed cycles. The host keeps a servo clock of its own: the ticks the boards' telemetry
//! ran (the furthest board's; each board is aligned to it when it first reports). A board
//! whose telemetry is missing when a cycle closes by its deadline while this clock ran
//! [`LinkOptions::missed_cycles_limit`] servo cycles past the last cycle it was in (on a
//! lockstep rig a cycle is a tick: exactly that many cycles missed) is reported lost
//! ([`LinkNote::Lost`]; an armed session stops both arms on it), once per silence; when it
//! is heard from again it is sent Stop (not in an observe-only session). The clock is the
//! boards' own, so a lockstep rig (it waits for the host: no cycle closes with a board
//! missing unless the rig drops frames on purpose) and a slow host are judged the same as a
//! wall-clock rig or hardware.

use crate::error::HostError;
use crate::link::{
    spawn_board, ArmSide, BoardEvent, BoardHandle, BoardRequest, BoardSpec, Connector, Found,
    LinkSummary,
};
use crate::state::{ArmLayout, ArmState};
use crate::timing::{Samples, Summary};
use protocol::{ArmMode, Diagnostics, HelloAck, JointCommand, Mode, Telemetry};
use std::sync::atomic::AtomicU64;
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::sync::mpsc;
use tracing::{info, warn};

/// Which clock the boards' time runs on, and so which clock the host judges them by.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum LinkClock {
    /// Hardware, or a rig paced by the wall clock: a silent board is a lost board.
    #[default]
    RealTime,
    /// A lockstep rig: its virtual time only runs while the host answers, so a silent board
    /// is a rig waiting for the host, not a lost one. Verdicts are counted in board ticks
    /// (see [`Deadline`]); a rig that is gone closes its streams (end of file, at once), and
    /// wall-clock limits are only a backstop for a rig that is alive but hung.
    Lockstep,
}

/// Wall-clock backstop of every wait on a lockstep rig: only a rig that is alive but has
/// stopped ticking (a hang) runs into it.
pub const LOCKSTEP_BACKSTOP: Duration = Duration::from_secs(30);

/// Timeouts and the servo period of the host's cycle.
#[derive(Debug, Clone, Copy)]
pub struct LinkOptions {
    /// Answer timeout for HelloAck / ConfigureResult.
    pub reply_timeout: Duration,
    /// Transport open timeout.
    pub connect_timeout: Duration,
    /// Telemetry silence after which a link counts as lost.
    pub silence_timeout: Duration,
    /// Connection attempts before a board task gives up (0 = never).
    pub max_attempts: u32,
    /// Servo period, s (a cycle later than this after its first telemetry is late).
    pub period: Duration,
    /// Longest wait for the slowest board once the first telemetry of a cycle arrived.
    pub deadline: Duration,
    /// The clock the boards run on.
    pub clock: LinkClock,
    /// Servo rate, Hz (converts timeouts into board ticks on a lockstep rig).
    pub servo_hz: u32,
    /// Observe-only session (`hpm status`): a board found latched or energised at first
    /// contact is left as found ([`crate::link::board`]); reconnects Stop it regardless.
    pub leave_as_found: bool,
    /// Servo cycles in a row a board may miss (no telemetry while the other boards ran on)
    /// before it counts as lost; the robot file's `[link] missed_cycles_limit`
    /// ([`robot::Robot::missed_cycles_limit`]).
    pub missed_cycles_limit: u32,
}

impl LinkOptions {
    /// Defaults for servo rate `servo_hz`.
    pub fn for_rate(servo_hz: u32) -> LinkOptions {
        let period = Duration::from_secs_f64(1.0 / f64::from(servo_hz.max(1)));
        LinkOptions {
            reply_timeout: Duration::from_millis(500),
            connect_timeout: Duration::from_secs(2),
            silence_timeout: Duration::from_millis(500),
            max_attempts: 20,
            period,
            deadline: period * 2,
            clock: LinkClock::RealTime,
            servo_hz,
            leave_as_found: false,
            missed_cycles_limit: robot::LinkSettings::default_missed_cycles(servo_hz, 1),
        }
    }

    /// The options for `robot` on `clock`: [`LinkOptions::for_rate`] or
    /// [`LinkOptions::lockstep`] at its servo rate, with its missed-cycles limit.
    pub fn for_robot(robot: &robot::Robot, clock: LinkClock) -> LinkOptions {
        let hz = robot.boards.servo_hz;
        let options = match clock {
            LinkClock::RealTime => LinkOptions::for_rate(hz),
            LinkClock::Lockstep => LinkOptions::lockstep(hz),
        };
        LinkOptions {
            missed_cycles_limit: robot.missed_cycles_limit(),
            ..options
        }
    }

    /// Defaults for a lockstep rig at `servo_hz`: `silence_timeout` is counted in the rig's
    /// time (a board silent while the others run on is lost; all of them silent is a rig
    /// waiting for the host); no wall-clock verdict on a cycle's slowest board (the rig holds
    /// its next tick until every armed board is answered, so waiting longer changes nothing
    /// but the wall time), only the [`LOCKSTEP_BACKSTOP`]; replies get 5 s (handshakes run
    /// while the rig idles at real time, on a machine that may be loaded).
    pub fn lockstep(servo_hz: u32) -> LinkOptions {
        LinkOptions {
            reply_timeout: Duration::from_secs(5),
            deadline: LOCKSTEP_BACKSTOP,
            clock: LinkClock::Lockstep,
            ..LinkOptions::for_rate(servo_hz)
        }
    }
}

/// A time limit judged in the clock the boards run on: wall time on hardware and real-time
/// rigs, board ticks (the follower's, else any board's telemetry) on a lockstep rig — there
/// with [`LOCKSTEP_BACKSTOP`] of wall time as the limit for a hung rig.
#[derive(Debug, Clone, Copy)]
pub struct Deadline {
    limit: Duration,
    started: Instant,
    ticks: Option<(u32, u32)>,
}

impl Deadline {
    /// A limit of `limit` from now on `links`' clock.
    pub fn start(links: &PairLinks, limit: Duration) -> Deadline {
        let ticks = (links.options.clock == LinkClock::Lockstep).then(|| {
            let n = (limit.as_secs_f64() * f64::from(links.options.servo_hz)).ceil();
            (links.board_tick(), n.min(f64::from(u32::MAX / 2)) as u32)
        });
        Deadline {
            limit,
            started: Instant::now(),
            ticks,
        }
    }

    /// Whether the limit has passed.
    pub fn expired(&self, links: &PairLinks) -> bool {
        match self.ticks {
            None => self.started.elapsed() > self.limit,
            Some((t0, n)) => {
                links.board_tick().wrapping_sub(t0) > n
                    || self.started.elapsed() > LOCKSTEP_BACKSTOP
            }
        }
    }

    /// Wall time left before the limit (lockstep: before the backstop); zero once passed.
    pub fn wall_left(&self) -> Duration {
        let limit = if self.ticks.is_some() {
            LOCKSTEP_BACKSTOP
        } else {
            self.limit
        };
        limit.saturating_sub(self.started.elapsed())
    }
}

/// What the control loop knows about one board.
#[derive(Debug, Clone)]
pub struct BoardStatus {
    /// Arm.
    pub arm: ArmSide,
    /// Board id.
    pub board: u8,
    /// Handshake answer, once connected.
    pub info: Option<HelloAck>,
    /// Handshaken and configured, streaming.
    pub ready: bool,
    /// Latest telemetry.
    pub telemetry: Option<Telemetry>,
    /// Latest diagnostics.
    pub diagnostics: Option<Diagnostics>,
    /// Cycles this board contributed no fresh telemetry to (deadline passed).
    pub missed_cycles: u64,
    /// Times the link was lost (reset or transport).
    pub losses: u32,
    /// Mode and latched fault in the board's first telemetry of its latest session, before
    /// the host sent it anything but Hello.
    pub found: Option<Found>,
    /// Left as found by an observe-only session (not Stopped, not configured).
    pub left_as_found: bool,
    fresh: bool,
    /// Servo ticks its telemetry ran, on the host's servo clock (aligned to it at the
    /// board's first frame of a session).
    ticks_run: u64,
    /// The host's servo clock when the last cycle it sent fresh telemetry in closed (or at
    /// its Ready): its missed cycles are counted from there.
    heard_at: u64,
    /// Reported lost for missed cycles, not heard from since.
    silence_noted: bool,
}

impl BoardStatus {
    /// Latest reported mode (`None` before any telemetry).
    pub fn mode(&self) -> Option<Mode> {
        self.telemetry.as_ref().map(|t| t.mode)
    }
}

/// Something that happened to a link during a cycle.
#[derive(Debug, Clone, PartialEq)]
pub enum LinkNote {
    /// The board reset or its transport was lost (the task reconnects), or it missed
    /// [`LinkOptions::missed_cycles_limit`] servo cycles in a row (its task keeps listening;
    /// when it is heard from again it is sent Stop).
    Lost {
        /// Arm.
        arm: ArmSide,
        /// Board id.
        board: u8,
        /// What was seen.
        reason: String,
    },
    /// The board is back: handshaken, configured and Stopped.
    Reconnected {
        /// Arm.
        arm: ArmSide,
        /// Board id.
        board: u8,
    },
}

impl LinkNote {
    /// Whether this note reports a lost link.
    pub fn is_lost(&self) -> bool {
        matches!(self, LinkNote::Lost { .. })
    }
}

/// The host cycle's timing.
#[derive(Debug, Clone, Default)]
pub struct CycleTiming {
    /// Completed cycles.
    pub cycles: u64,
    /// Command lateness: first telemetry of the cycle → last command queued, µs.
    pub lateness: Samples,
    /// Gathering: first → last telemetry frame of the cycle, µs (board and link skew).
    pub gather: Samples,
    /// Host compute: last telemetry frame → last command queued, µs.
    pub compute: Samples,
    /// Cycles whose lateness exceeded the servo period.
    pub late: u64,
    /// Cycles closed by the deadline with some board's telemetry missing.
    pub incomplete: u64,
}

/// A digest of [`CycleTiming`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CycleSummary {
    /// Completed cycles.
    pub cycles: u64,
    /// Lateness percentiles, µs.
    pub lateness: Summary,
    /// Gathering (first → last telemetry of a cycle) percentiles, µs.
    pub gather: Summary,
    /// Host compute (last telemetry → commands queued) percentiles, µs.
    pub compute: Summary,
    /// Late cycles.
    pub late: u64,
    /// Incomplete cycles.
    pub incomplete: u64,
}

/// The links of the rig's boards and the host's servo cycle.
pub struct PairLinks {
    layout: ArmLayout,
    handles: Vec<BoardHandle>,
    status: Vec<BoardStatus>,
    events: mpsc::Receiver<BoardEvent>,
    options: LinkOptions,
    /// The leader's latest assembled state.
    pub leader: ArmState,
    /// The follower's latest assembled state.
    pub follower: ArmState,
    timing: CycleTiming,
    cycle_start: Option<Instant>,
    last_arrival: Option<Instant>,
    notes: Vec<LinkNote>,
    /// The host's servo clock: the furthest board's ticks run, servo ticks.
    clock: u64,
}

impl PairLinks {
    /// Starts one task per board. `boards` lists every board of the linked arms with its
    /// connector; configurations come from the robot description.
    pub fn spawn(
        layout: ArmLayout,
        boards: Vec<(ArmSide, u8, protocol::BoardConfig, Connector)>,
        options: LinkOptions,
    ) -> PairLinks {
        let (tx, rx) = mpsc::channel(4096);
        let mut handles = Vec::new();
        let mut status = Vec::new();
        let progress = Arc::new(AtomicU64::new(0));
        let others = boards.len().saturating_sub(1).max(1) as u64;
        for (arm, board, config, connector) in boards {
            let frames_in_silence = (options.silence_timeout.as_secs_f64()
                * f64::from(options.servo_hz)
                / f64::from(config.telemetry_decimation.max(1)))
            .ceil() as u64;
            let spec = BoardSpec {
                arm,
                board_id: board,
                config,
                reply_timeout: options.reply_timeout,
                connect_timeout: options.connect_timeout,
                silence_timeout: options.silence_timeout,
                max_attempts: options.max_attempts,
                clock: options.clock,
                progress: progress.clone(),
                silence_frames: frames_in_silence.max(1) * others,
                leave_as_found: options.leave_as_found,
            };
            handles.push(spawn_board(spec, connector, tx.clone()));
            status.push(BoardStatus {
                arm,
                board,
                info: None,
                ready: false,
                telemetry: None,
                diagnostics: None,
                missed_cycles: 0,
                losses: 0,
                found: None,
                left_as_found: false,
                fresh: false,
                ticks_run: 0,
                heard_at: 0,
                silence_noted: false,
            });
        }
        let j = layout.joints();
        PairLinks {
            layout,
            handles,
            status,
            events: rx,
            options,
            leader: ArmState::zeros(j),
            follower: ArmState::zeros(j),
            timing: CycleTiming::default(),
            cycle_start: None,
            last_arrival: None,
            notes: Vec::new(),
            clock: 0,
        }
    }

    /// The options the links run with.
    pub fn options(&self) -> &LinkOptions {
        &self.options
    }

    /// The latest board tick seen: the first follower board's, else the first board's with
    /// telemetry (0 before any). The clock of [`Deadline`] on a lockstep rig.
    pub fn board_tick(&self) -> u32 {
        let of = |arm: Option<ArmSide>| {
            self.status
                .iter()
                .filter(|s| arm.is_none_or(|a| s.arm == a))
                .find_map(|s| s.telemetry.as_ref().map(|t| t.tick))
        };
        of(Some(ArmSide::Follower))
            .or_else(|| of(None))
            .unwrap_or(0)
    }

    /// The arm layout (active joints, boards).
    pub fn layout(&self) -> &ArmLayout {
        &self.layout
    }

    /// Every board's status.
    pub fn boards(&self) -> &[BoardStatus] {
        &self.status
    }

    /// Board handles (link statistics).
    pub fn handles(&self) -> &[BoardHandle] {
        &self.handles
    }

    /// The state of `arm`.
    pub fn state(&self, arm: ArmSide) -> &ArmState {
        match arm {
            ArmSide::Leader => &self.leader,
            ArmSide::Follower => &self.follower,
        }
    }

    /// Waits until every board is handshaken, configured and has sent telemetry.
    pub async fn wait_ready(&mut self, limit: Duration) -> Result<(), HostError> {
        let end = Instant::now() + limit;
        while !self.status.iter().all(|s| s.ready && s.telemetry.is_some()) {
            let left = end.saturating_duration_since(Instant::now());
            match tokio::time::timeout(left, self.events.recv()).await {
                Ok(Some(ev)) => self.handle(ev)?,
                Ok(None) | Err(_) => {
                    let missing = self
                        .status
                        .iter()
                        .filter(|s| !(s.ready && s.telemetry.is_some()))
                        .map(|s| format!("{}:{}", s.arm, s.board))
                        .collect::<Vec<_>>()
                        .join(", ");
                    return Err(HostError::NotReady {
                        timeout: limit,
                        missing,
                    });
                }
            }
        }
        self.notes.clear();
        Ok(())
    }

    fn handle(&mut self, ev: BoardEvent) -> Result<(), HostError> {
        match ev {
            BoardEvent::Ready {
                arm,
                board,
                info,
                reconnect,
                found,
                left_as_found,
            } => {
                let clock = self.clock;
                if let Some(s) = self.find(arm, board) {
                    s.info = Some(info);
                    s.found = found;
                    s.left_as_found = left_as_found;
                    s.ready = true;
                    s.telemetry = None;
                    s.fresh = false;
                    s.heard_at = clock;
                    s.silence_noted = false;
                }
                if reconnect {
                    self.notes.push(LinkNote::Reconnected { arm, board });
                }
            }
            BoardEvent::Telemetry {
                arm,
                board,
                telemetry,
                at,
            } => {
                let Some(slot) = self
                    .status
                    .iter()
                    .position(|s| s.arm == arm && s.board == board)
                else {
                    return Ok(());
                };
                if let Some(bslot) = self.layout.board_slot(board) {
                    let idx = &self.layout.boards[bslot].1;
                    match arm {
                        ArmSide::Leader => self.leader.set_board(idx, &telemetry.joints),
                        ArmSide::Follower => self.follower.set_board(idx, &telemetry.joints),
                    }
                }
                let s = &mut self.status[slot];
                match s
                    .telemetry
                    .as_ref()
                    .map(|t| telemetry.tick.wrapping_sub(t.tick))
                {
                    // Ticks run since its last frame (a tick that went back is a reset,
                    // which its task reports before any such frame).
                    Some(d) if d <= u32::MAX / 2 => s.ticks_run += u64::from(d),
                    Some(_) => {}
                    // First frame of a session: aligned to the clock.
                    None => s.ticks_run = s.ticks_run.max(self.clock),
                }
                self.clock = self.clock.max(s.ticks_run);
                s.telemetry = Some(telemetry);
                if std::mem::take(&mut s.silence_noted) && !self.options.leave_as_found {
                    // Declared lost, so whatever it did meanwhile must stop; only an
                    // explicit Arm energises it again. (An observe-only session changes
                    // nothing.)
                    info!(%arm, board, "heard from again after missing cycles; sending Stop");
                    if let Some(h) = self
                        .handles
                        .iter()
                        .find(|h| h.arm == arm && h.board_id == board)
                    {
                        h.request(BoardRequest::Stop);
                    }
                }
                if !s.fresh {
                    s.fresh = true;
                    self.cycle_start.get_or_insert(at);
                    self.last_arrival = Some(at);
                }
            }
            BoardEvent::Diagnostics {
                arm,
                board,
                diagnostics,
            } => {
                if let Some(s) = self.find(arm, board) {
                    s.diagnostics = Some(diagnostics);
                }
            }
            BoardEvent::Lost { arm, board, reason } => {
                if let Some(s) = self.find(arm, board) {
                    s.ready = false;
                    s.fresh = false;
                    s.losses += 1;
                }
                self.notes.push(LinkNote::Lost { arm, board, reason });
            }
            BoardEvent::Failed { arm, board, error } => {
                return Err(HostError::Link {
                    arm,
                    board,
                    source: error,
                });
            }
        }
        Ok(())
    }

    fn find(&mut self, arm: ArmSide, board: u8) -> Option<&mut BoardStatus> {
        self.status
            .iter_mut()
            .find(|s| s.arm == arm && s.board == board)
    }

    fn none_ready(&self) -> bool {
        self.status.iter().all(|s| !s.ready)
    }

    fn complete(&self) -> bool {
        let mut any = false;
        for s in &self.status {
            if s.ready {
                any = true;
                if !s.fresh {
                    return false;
                }
            }
        }
        any
    }

    /// Longest wall-clock wait for any event before the links count as silent: twice the
    /// silence timeout in real time, the backstop on a lockstep rig.
    fn wait_limit(&self) -> Duration {
        match self.options.clock {
            LinkClock::RealTime => self.options.silence_timeout * 2,
            LinkClock::Lockstep => LOCKSTEP_BACKSTOP,
        }
    }

    /// Waits for the next cycle: fresh telemetry from every ready board, or the deadline
    /// after the first one. Returns what happened to the links meanwhile.
    pub async fn next_cycle(&mut self) -> Result<Vec<LinkNote>, HostError> {
        loop {
            if self.complete() || (self.notes.iter().any(LinkNote::is_lost) && self.none_ready()) {
                // Every board heard from, or every board lost: nothing more to wait for (a
                // board task that gives up reconnecting later must not hide the loss).
                break;
            }
            let limit = match self.cycle_start {
                Some(start) => {
                    let end = start + self.options.deadline;
                    end.saturating_duration_since(Instant::now())
                }
                None => self.wait_limit(),
            };
            match tokio::time::timeout(limit, self.events.recv()).await {
                Ok(Some(ev)) => self.handle(ev)?,
                Ok(None) => return Err(HostError::Silent(self.options.silence_timeout)),
                Err(_) if self.cycle_start.is_some() => {
                    self.timing.incomplete += 1;
                    self.note_missing();
                    break;
                }
                Err(_) => {
                    if !self.notes.is_empty() {
                        // Every link is down (e.g. all reconnecting): let the caller react.
                        break;
                    }
                    return Err(HostError::Silent(self.wait_limit()));
                }
            }
        }
        Ok(std::mem::take(&mut self.notes))
    }

    /// [`PairLinks::next_cycle`] for a control loop: logs what happened to the links and,
    /// when `armed`, returns the first link lost as [`HostError::LostWhileArmed`] (as it
    /// returns an error of the links); the caller stops the arms on either.
    pub async fn control_cycle(&mut self, armed: bool) -> Result<(), HostError> {
        for note in self.next_cycle().await? {
            match note {
                LinkNote::Lost { arm, board, reason } => {
                    warn!(%arm, board, "link lost: {reason}");
                    if armed {
                        return Err(HostError::LostWhileArmed { arm, board, reason });
                    }
                }
                LinkNote::Reconnected { arm, board } => {
                    info!(%arm, board, "link back, board Stopped")
                }
            }
        }
        Ok(())
    }

    /// At a cycle closed by its deadline: counts the cycle against every ready board that
    /// sent nothing fresh, and reports each one the servo clock ran
    /// [`LinkOptions::missed_cycles_limit`] cycles past its last frame as lost (once).
    fn note_missing(&mut self) {
        let limit = u64::from(self.options.missed_cycles_limit.max(1));
        let hz = f64::from(self.options.servo_hz.max(1));
        for s in self.status.iter_mut().filter(|s| s.ready && !s.fresh) {
            s.missed_cycles += 1;
            let silent = self.clock.saturating_sub(s.heard_at);
            if silent >= limit && !s.silence_noted {
                s.silence_noted = true;
                self.notes.push(LinkNote::Lost {
                    arm: s.arm,
                    board: s.board,
                    reason: format!(
                        "no telemetry for {silent} servo cycles in a row ({:.1} ms at {hz} Hz) \
                         while the other boards ran on; the limit is {limit} \
                         ([link] missed_cycles_limit)",
                        silent as f64 * 1e3 / hz
                    ),
                });
            }
        }
    }

    /// Takes link events until `done` holds (checked after every event) or `limit` (wall)
    /// passes; true when `done` holds. Unlike [`PairLinks::next_cycle`] this does not wait
    /// for a telemetry frame from every board, so it cannot stall on a lockstep rig that
    /// holds its next tick until it is answered.
    pub async fn wait_until(
        &mut self,
        limit: Duration,
        mut done: impl FnMut(&PairLinks) -> bool,
    ) -> Result<bool, HostError> {
        let end = Instant::now() + limit;
        while !done(self) {
            let left = end.saturating_duration_since(Instant::now());
            match tokio::time::timeout(left, self.events.recv()).await {
                Ok(Some(ev)) => self.handle(ev)?,
                Ok(None) => return Err(HostError::Silent(self.options.silence_timeout)),
                Err(_) => return Ok(false),
            }
        }
        Ok(true)
    }

    /// Queues this cycle's commands for `arm` (per active joint).
    pub fn send(&self, arm: ArmSide, joints: &[JointCommand]) {
        for h in self.handles.iter().filter(|h| h.arm == arm) {
            if let Some(slot) = self.layout.board_slot(h.board_id) {
                let cmd = self.layout.board_command(slot, joints);
                if !h.request(BoardRequest::Command(cmd)) {
                    warn!(%arm, board = h.board_id, "command queue full or task ended");
                }
            }
        }
    }

    /// Closes the cycle after its commands were queued: records lateness.
    pub fn finish_cycle(&mut self) {
        if let Some(start) = self.cycle_start.take() {
            let now = Instant::now();
            if let Some(last) = self.last_arrival.take() {
                self.timing
                    .gather
                    .add_duration(last.saturating_duration_since(start));
                self.timing
                    .compute
                    .add_duration(now.saturating_duration_since(last));
            }
            let lateness = now.saturating_duration_since(start);
            self.timing.lateness.add_duration(lateness);
            if lateness > self.options.period {
                self.timing.late += 1;
            }
        }
        self.timing.cycles += 1;
        for s in &mut self.status {
            if s.fresh {
                s.heard_at = self.clock;
            }
            s.fresh = false;
        }
    }

    /// Asks every board of `arm` to energise in `mode`.
    pub fn arm(&self, arm: ArmSide, mode: ArmMode) {
        for h in self.handles.iter().filter(|h| h.arm == arm) {
            h.request(BoardRequest::Arm(mode));
        }
    }

    /// Power stage off on every board.
    pub fn stop_all(&self) {
        for h in &self.handles {
            h.request(BoardRequest::Stop);
        }
    }

    /// Whether every ready board of `arm` reports `mode`.
    pub fn all_in(&self, arm: ArmSide, mode: Mode) -> bool {
        self.status
            .iter()
            .filter(|s| s.arm == arm)
            .all(|s| s.ready && s.mode() == Some(mode))
    }

    /// The first board reporting a latched fault, if any.
    pub fn fault(&self) -> Option<HostError> {
        self.status.iter().find_map(|s| {
            let t = s.telemetry.as_ref()?;
            (t.mode == Mode::Fault).then_some(HostError::Fault {
                arm: s.arm,
                board: s.board,
                fault: t.fault,
            })
        })
    }

    /// The first board of `arm` not in `expected`, if any.
    pub fn off_mode(&self, arm: ArmSide, expected: Mode) -> Option<HostError> {
        self.status.iter().filter(|s| s.arm == arm).find_map(|s| {
            let mode = s.mode()?;
            (mode != expected).then_some(HostError::UnexpectedMode {
                arm,
                board: s.board,
                mode,
                expected,
            })
        })
    }

    /// Runs cycles (sending no command) until every board reports Stopped or `limit` passes
    /// (on the boards' clock, see [`Deadline`]).
    pub async fn stop_and_wait(&mut self, limit: Duration) -> bool {
        self.stop_all();
        let deadline = Deadline::start(self, limit);
        while !deadline.expired(self) {
            if self
                .status
                .iter()
                .all(|s| !s.ready || s.mode() == Some(Mode::Stopped))
            {
                return true;
            }
            if self.next_cycle().await.is_err() {
                return false;
            }
            self.finish_cycle();
        }
        false
    }

    /// The host cycle's timing digest.
    pub fn cycle_summary(&self) -> CycleSummary {
        CycleSummary {
            cycles: self.timing.cycles,
            lateness: self.timing.lateness.summary(),
            gather: self.timing.gather.summary(),
            compute: self.timing.compute.summary(),
            late: self.timing.late,
            incomplete: self.timing.incomplete,
        }
    }

    /// Forgets the timing so far (e.g. after start-up).
    pub fn reset_timing(&mut self) {
        self.timing = CycleTiming::default();
    }

    /// Link statistics of every board, with its arm and id.
    pub fn link_summaries(&self) -> Vec<(ArmSide, u8, LinkSummary)> {
        self.handles
            .iter()
            .map(|h| (h.arm, h.board_id, h.stats().summary()))
            .collect()
    }

    /// Stops every board and ends the tasks.
    pub async fn shutdown(self) {
        for h in &self.handles {
            let _ = h.requests.send(BoardRequest::Shutdown).await;
        }
        // Let the tasks write their Stop frames.
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}
