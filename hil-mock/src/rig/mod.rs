//! The emulated two-arm rig: a leader and a follower arm (two instances of one robot file),
//! every board of each emulated by the real firmware core ([`crate::boards`]), the world
//! integrating both arms' coupled dynamics at the servo rate, the scripted operator pushing
//! the leader, the success detector watching; each board reachable through its own byte
//! stream speaking the protocol.
//!
//! ```no_run
//! # async fn demo() -> Result<(), Box<dyn std::error::Error>> {
//! use hil_mock::rig::{Clock, Rig, RigOptions};
//! let rig = Rig::load("robots/crane-x7.toml", "tasks/pick-place-right-to-left.toml",
//!     RigOptions { clock: Clock::Lockstep, ideal_current_loop: true, ..RigOptions::default() })?;
//! let mut handle = rig.spawn_in_process()?;
//! for port in handle.ports() {
//!     // port.arm, port.board_id, port.joints, port.stream (a tokio DuplexStream)
//! #   drop(port);
//! }
//! // ... handshake, configure, arm and relay through the streams ...
//! handle.wait_episode_end().await;
//! println!("{:?}", handle.outcome());
//! let report = handle.stop();
//! # Ok(()) }
//! ```
//!
//! Episode time. Until every board has been armed, both arms are held at the task's start
//! pose (brakes on) and the operator waits; the episode (world time 0, the operator's
//! script) starts at the tick in which the last board became armed
//! ([`RigOptions::hold_until_armed`]).
//!
//! Clocks ([`Clock`]). Real time: one servo tick per servo period of wall time. Lockstep:
//! after a tick in which telemetry reached the host for an armed board, the rig waits until
//! it has received a Command (or Stop) frame for every armed board (or until the host has sent nothing
//! for [`RigOptions::lockstep_timeout`], counted in [`RigReport::lockstep_timeouts`]; after
//! that it runs on without waiting until the host commands again);
//! bytes are delivered to the boards at the next tick boundary (plus any fault latency), so a
//! host that relays "telemetry in → commands out" runs the rig deterministically. Lockstep
//! also treats a session's Arm frames as one event: after the first Arm it waits (up to
//! [`RigOptions::arm_timeout`]) for an Arm to every board not yet armed — of both arms with the
//! operator (a teleoperation session arms both), of that arm in autonomous runs — so they are
//! armed in the same tick. While no board is armed, nothing waits for the host and lockstep
//! ticks at real time (idle boards at their real rate), so a host still handshaking is not
//! flooded with telemetry. Before the episode every idle tick draws its sensor noise from the
//! same seeds, so the arm tick does not depend on how long the boards idled.

mod core;
mod run;
mod transport;

pub use self::core::{BoardSlot, RigCore, StepTiming, TrajectorySample};

use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::Duration;

use thiserror::Error;
use tokio::io::DuplexStream;
use tokio::sync::{mpsc, watch};

use crate::link_faults::{LinkFaultCounters, LinkFaults};
use crate::success::Outcome;
use crate::task::{Task, TaskError};
use crate::world::{Arm, World, WorldError};
use robot::{Robot, RobotError};

/// Default [`RigOptions::lockstep_timeout`]: far beyond any stall of a live host.
pub const LOCKSTEP_HOST_BACKSTOP: Duration = Duration::from_secs(30);

/// How the rig's time runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Clock {
    /// Servo ticks paced by the wall clock (timing and watchdogs meaningful).
    #[default]
    RealTime,
    /// Deterministic virtual time, as fast as the host answers (see the module docs).
    Lockstep,
}

/// Settings of a rig run.
#[derive(Debug, Clone, PartialEq)]
pub struct RigOptions {
    /// Seeds everything random: object placement, operator variability, sensor noise, link
    /// faults. Same seed (and same host behaviour in lockstep) ⇒ same trajectory.
    pub seed: u64,
    /// Real time or lockstep.
    pub clock: Clock,
    /// Faults on every board's link.
    pub link_faults: LinkFaults,
    /// Skip the 20 kHz FOC emulation: torque = commanded iq·kt·gear directly
    /// (see [`crate::boards`]). Faster; the current loop is then not what is tested.
    pub ideal_current_loop: bool,
    /// Current-loop rate of the emulated boards, Hz (a multiple of the servo rate).
    pub current_loop_hz: u32,
    /// Longest electrical integration sub-step of the emulated motors, s, used only while a
    /// power stage freewheels or a phase is open (a period with every phase driven or braked
    /// is solved exactly in one step); `None` keeps sim-board's default (12.5 µs: four
    /// sub-steps per 20 kHz PWM period).
    pub electrical_substep: Option<f32>,
    /// Hold both arms at the start pose until every board is armed (see the module docs).
    pub hold_until_armed: bool,
    /// Who moves the follower. `true` (teleoperation): the scripted operator pushes the
    /// leader and the host relays leader ⇄ follower. `false` (autonomous execution, e.g. a
    /// learned planner): no operator; the leader arm stays held at the start pose (its boards
    /// may stay Stopped) and the episode starts once every follower board is armed.
    pub operator: bool,
    /// Lockstep: give up waiting for commands after the host was silent this long (wall),
    /// then run on without waiting until the host sends a Command again. Only a backstop for
    /// a host that is gone without closing its streams (a pty whose reader died): a host
    /// that is merely slow or stalled (a loaded machine, a debugger) must never let it
    /// expire, or the trajectory changes. Default [`LOCKSTEP_HOST_BACKSTOP`].
    pub lockstep_timeout: Duration,
    /// Lockstep: longest wait for the rest of a session's Arm frames (wall).
    pub arm_timeout: Duration,
    /// Record the arms' angles and the objects every this many episode ticks (0: never);
    /// see [`RigCore::trajectory`].
    pub record_every: u32,
}

impl Default for RigOptions {
    fn default() -> Self {
        RigOptions {
            seed: 1,
            clock: Clock::RealTime,
            link_faults: LinkFaults::default(),
            ideal_current_loop: false,
            current_loop_hz: 20_000,
            electrical_substep: None,
            hold_until_armed: true,
            operator: true,
            lockstep_timeout: LOCKSTEP_HOST_BACKSTOP,
            arm_timeout: Duration::from_secs(10),
            record_every: 0,
        }
    }
}

impl RigOptions {
    /// One line describing these options (printed by the CLI and benchmarks).
    pub fn describe(&self) -> String {
        format!(
            "seed {}, clock {:?}, current loop {}, link faults: {}",
            self.seed,
            self.clock,
            if self.ideal_current_loop {
                "IDEAL (iq·kt·gear, no FOC emulation)".to_string()
            } else {
                format!(
                    "full electrical FOC at {} Hz ({})",
                    self.current_loop_hz,
                    match self.electrical_substep {
                        Some(h) => format!("electrical sub-step {:.1} µs", h * 1e6),
                        None => "sim-board's electrical sub-steps".to_string(),
                    }
                )
            },
            self.link_faults.describe()
        )
    }
}

/// Why a rig could not be built or run.
#[derive(Debug, Error)]
pub enum RigError {
    /// The robot file.
    #[error(transparent)]
    RobotFile(#[from] RobotError),
    /// The task file.
    #[error(transparent)]
    Task(#[from] TaskError),
    /// The world could not be built.
    #[error(transparent)]
    World(#[from] WorldError),
    /// The robot cannot be emulated.
    #[error("{0}")]
    Robot(String),
    /// Inconsistent options.
    #[error("rig options: {0}")]
    Options(String),
    /// A pty or the rig thread could not be created.
    #[error("rig transport: {0}")]
    Io(#[from] std::io::Error),
}

/// A built rig, not yet running.
pub struct Rig {
    core: RigCore,
    options: RigOptions,
}

/// One board's in-process link.
#[derive(Debug)]
pub struct RigPort {
    /// Which arm.
    pub arm: Arm,
    /// Board id (frame header), from the robot file.
    pub board_id: u8,
    /// The robot's joints this board drives (indices into `Robot::joints`), in board order.
    pub joints: Vec<usize>,
    /// The host end of the board's byte stream.
    pub stream: DuplexStream,
    /// Replacement streams: after a link-loss fault closed `stream` (the host reads end of
    /// file), a fresh stream arrives here when the link comes back.
    pub replugs: mpsc::UnboundedReceiver<DuplexStream>,
}

/// One board's pty.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PtyPort {
    /// Which arm.
    pub arm: Arm,
    /// Board id (frame header), from the robot file.
    pub board_id: u8,
    /// The robot's joints this board drives, in board order.
    pub joints: Vec<usize>,
    /// The serial device to open (the pty's slave side), e.g. `/dev/pts/7`.
    pub path: String,
}

/// Progress of a running rig (see [`RigHandle::status`]).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RigStatus {
    /// Servo ticks simulated.
    pub tick: u64,
    /// Episode time, s (0 until the episode starts).
    pub episode_time: f64,
    /// The episode runs.
    pub episode_started: bool,
    /// The episode has run for the task's duration.
    pub episode_finished: bool,
    /// The rig loop has ended.
    pub stopped: bool,
}

/// What a rig run did, returned by [`RigHandle::stop`].
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RigReport {
    /// Servo ticks simulated.
    pub ticks: u64,
    /// Simulated time, s.
    pub simulated: f64,
    /// Wall time the loop ran, s.
    pub wall: f64,
    /// Lockstep barriers passed by receiving every command.
    pub lockstep_waits: u64,
    /// Lockstep barriers given up after [`RigOptions::lockstep_timeout`].
    pub lockstep_timeouts: u64,
    /// Real time: ticks that started late by more than one servo period.
    pub late_ticks: u64,
    /// Bytes to the host dropped because its stream was full (it did not read), all boards.
    pub overflowed_to_host: u64,
    /// What the link faults did, per board (leader arm first, each in board-id order).
    pub faults: Vec<(Arm, u8, LinkFaultCounters)>,
    /// An error that ended the loop early, if any.
    pub error: Option<String>,
}

impl RigReport {
    /// Simulated seconds per wall second.
    pub fn speed(&self) -> f64 {
        if self.wall > 0.0 {
            self.simulated / self.wall
        } else {
            0.0
        }
    }
}

/// A running rig: its ports, its world, and a way to stop it.
pub struct RigHandle {
    core: Arc<Mutex<RigCore>>,
    counters: Arc<Mutex<Vec<(Arm, u8, LinkFaultCounters)>>>,
    stop: Arc<run::StopSignal>,
    status: watch::Receiver<RigStatus>,
    thread: Option<JoinHandle<RigReport>>,
    ports: Vec<RigPort>,
    ptys: Vec<PtyPort>,
    options: RigOptions,
}

impl Rig {
    /// A rig of `robot` (one arm's description; leader and follower are two instances) doing
    /// `task`.
    pub fn new(robot: Robot, task: Task, options: RigOptions) -> Result<Rig, RigError> {
        if options.current_loop_hz == 0 {
            return Err(RigError::Options("current_loop_hz = 0: must be > 0".into()));
        }
        if let Some(h) = options.electrical_substep {
            if !(h.is_finite() && h > 0.0) {
                return Err(RigError::Options(format!(
                    "electrical_substep = {h}: must be > 0"
                )));
            }
        }
        Ok(Rig {
            core: RigCore::new(robot, task, &options)?,
            options,
        })
    }

    /// Loads the robot and task files, then [`Rig::new`].
    pub fn load(
        robot: impl AsRef<std::path::Path>,
        task: impl AsRef<std::path::Path>,
        options: RigOptions,
    ) -> Result<Rig, RigError> {
        Rig::new(Robot::load(robot)?, Task::load(task)?, options)
    }

    /// The options.
    pub fn options(&self) -> &RigOptions {
        &self.options
    }

    /// The simulation core, for stepping without any transport (benchmarks, unit tests).
    pub fn core_mut(&mut self) -> &mut RigCore {
        &mut self.core
    }

    /// The simulation core, by value.
    pub fn into_core(self) -> RigCore {
        self.core
    }

    /// Starts the rig on its own thread with one in-process stream per board
    /// ([`RigHandle::ports`]).
    pub fn spawn_in_process(self) -> Result<RigHandle, RigError> {
        self.spawn(transport::Kind::InProcess)
    }

    /// Starts the rig on its own thread with one pty per board ([`RigHandle::ptys`]); a host
    /// opens each path as a serial port.
    pub fn spawn_ptys(self) -> Result<RigHandle, RigError> {
        self.spawn(transport::Kind::Pty)
    }

    fn spawn(self, kind: transport::Kind) -> Result<RigHandle, RigError> {
        let Rig { core, options } = self;
        let boards: Vec<(Arm, robot::BoardInfo)> = core
            .slots()
            .iter()
            .map(|s| (s.arm, s.info.clone()))
            .collect();
        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_time()
            .build()?;
        let (links, ports, ptys) = {
            // Stream tasks are spawned on the rig's runtime (entered, not blocked on, so this
            // works from inside a caller's runtime too).
            let _entered = runtime.enter();
            transport::open(kind, &boards)?
        };
        let counters = Arc::new(Mutex::new(
            boards
                .iter()
                .map(|(a, b)| (*a, b.id, LinkFaultCounters::default()))
                .collect(),
        ));
        let core = Arc::new(Mutex::new(core));
        let stop = Arc::new(run::StopSignal::default());
        let (status_tx, status) = watch::channel(RigStatus::default());
        let thread = {
            let (core, counters, stop, options) = (
                core.clone(),
                counters.clone(),
                stop.clone(),
                options.clone(),
            );
            std::thread::Builder::new()
                .name("hil-mock-rig".into())
                .spawn(move || {
                    runtime.block_on(run::run(core, links, options, stop, status_tx, counters))
                })?
        };
        Ok(RigHandle {
            core,
            counters,
            stop,
            status,
            thread: Some(thread),
            ports,
            ptys,
            options,
        })
    }
}

impl RigHandle {
    /// The in-process ports, once (later calls return an empty list). Empty for a pty rig.
    pub fn ports(&mut self) -> Vec<RigPort> {
        std::mem::take(&mut self.ports)
    }

    /// The pty of every board (empty for an in-process rig).
    pub fn ptys(&self) -> &[PtyPort] {
        &self.ptys
    }

    /// The options the rig runs with.
    pub fn options(&self) -> &RigOptions {
        &self.options
    }

    fn lock(&self) -> MutexGuard<'_, RigCore> {
        // A panic in the rig thread poisons the lock; the state is still readable.
        self.core.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Runs `f` on the simulation core (world, boards, operator) between two ticks.
    pub fn with_core<R>(&self, f: impl FnOnce(&mut RigCore) -> R) -> R {
        f(&mut self.lock())
    }

    /// Runs `f` on the world between two ticks.
    pub fn with_world<R>(&self, f: impl FnOnce(&World) -> R) -> R {
        f(self.lock().world())
    }

    /// The true joint angles (rad) and velocities (rad/s) of an arm, indexed like the
    /// robot's joints.
    pub fn joint_states(&self, arm: Arm) -> (Vec<f64>, Vec<f64>) {
        let core = self.lock();
        (
            core.world().positions(arm).to_vec(),
            core.world().velocities(arm).to_vec(),
        )
    }

    /// The success detector's verdict on the world now.
    pub fn outcome(&self) -> Outcome {
        self.lock().outcome()
    }

    /// The latest progress.
    pub fn status(&self) -> RigStatus {
        *self.status.borrow()
    }

    /// A receiver of progress updates (one per tick).
    pub fn subscribe(&self) -> watch::Receiver<RigStatus> {
        self.status.clone()
    }

    /// Waits until the episode has run for `seconds` of episode time (or the rig stopped).
    pub async fn wait_episode_time(&self, seconds: f64) {
        let mut rx = self.status.clone();
        let _ = rx
            .wait_for(|s| s.stopped || (s.episode_started && s.episode_time >= seconds))
            .await;
    }

    /// Waits until the episode has run for the task's whole duration (or the rig stopped).
    pub async fn wait_episode_end(&self) {
        let mut rx = self.status.clone();
        let _ = rx.wait_for(|s| s.stopped || s.episode_finished).await;
    }

    /// What the link faults did so far, per board.
    pub fn fault_counters(&self) -> Vec<(Arm, u8, LinkFaultCounters)> {
        self.counters
            .lock()
            .map(|c| c.clone())
            .unwrap_or_else(|e| e.into_inner().clone())
    }

    /// Stops the rig loop and returns its report.
    pub fn stop(mut self) -> RigReport {
        self.shutdown()
    }

    fn shutdown(&mut self) -> RigReport {
        self.stop.request();
        match self.thread.take().map(JoinHandle::join) {
            Some(Ok(report)) => report,
            Some(Err(_)) => RigReport {
                error: Some("the rig thread panicked".into()),
                ..RigReport::default()
            },
            None => RigReport::default(),
        }
    }
}

impl Drop for RigHandle {
    fn drop(&mut self) {
        if self.thread.is_some() {
            self.shutdown();
        }
    }
}
