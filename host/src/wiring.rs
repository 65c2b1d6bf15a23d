//! How a command reaches its boards: the robot file, the links, the in-process rig and the
//! live view ([`Setup`]), paths relative to the workspace, and Ctrl-C.

use crate::bilateral::{Bilateral, EngageOptions};
use crate::coupling::Coupling;
use crate::link::{ArmSide, Connector};
use crate::pair::{LinkClock, LinkOptions, PairLinks};
use crate::setup::{board_ports, connectors, link_baud, parse_port_list, Placement};
use crate::state::ArmLayout;
use anyhow::{bail, Context, Result};
use robot::Robot;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;
#[cfg(feature = "rig")]
use tracing::info;
use tracing::warn;

/// Where the boards are.
#[derive(clap::Args, Clone, Debug)]
pub struct RigArgs {
    /// Robot description file (joints, boards, ports, gains, limits, motors).
    #[arg(long, default_value = "robots/crane-x7.toml")]
    pub robot: PathBuf,
    /// Run on the in-process emulated rig (hil-mock): every board of both arms is emulated,
    /// whatever ports the robot file gives. Without it the boards are where the robot
    /// file's ports or --leader-ports/--follower-ports say, and a board with no port is an
    /// error.
    #[arg(long, conflicts_with_all = ["leader_ports", "follower_ports", "lockstep"])]
    pub rig: bool,
    /// Leader ports, one per board in board-id order (comma-separated): serial devices,
    /// ptys, `tcp:HOST:PORT`, or `rig`. Default: the robot file's ports.
    #[arg(long)]
    pub leader_ports: Option<String>,
    /// Follower ports, as `--leader-ports`.
    #[arg(long)]
    pub follower_ports: Option<String>,
    /// Serial baud rate, bit/s (default: the robot file's `[link] baud`).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
    pub baud: Option<u32>,
    /// In-process rig: seed of everything random.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// In-process rig: run in real time instead of lockstep virtual time.
    #[arg(long)]
    pub realtime: bool,
    /// In-process rig: skip the 20 kHz FOC emulation (much faster; the current loop is
    /// then not what runs).
    #[arg(long)]
    pub ideal_current_loop: bool,
    /// In-process rig, reached through ptys (serial devices, as the `hil-mock` binary
    /// offers them) instead of in-process streams; implies --rig.
    #[arg(long, conflicts_with_all = ["leader_ports", "follower_ports", "lockstep"])]
    pub ptys: bool,
    /// In-process rig: link faults, e.g. `corrupt=1e-5,drop=0.001,reset=follower:3@2s`.
    #[arg(long)]
    pub faults: Option<String>,
    /// The boards behind `--leader-ports`/`--follower-ports` are a lockstep rig (`hil-mock
    /// --lockstep`): judge them in its virtual time — a silent board is a rig waiting for
    /// us, a closed port is a rig gone — instead of by wall-clock silence.
    #[arg(long)]
    pub lockstep: bool,
}

impl RigArgs {
    /// The in-process rig (lockstep, full electrical unless `ideal_current_loop`) for the
    /// robot file `robot`, seeded with `seed`: what `hpm demo` records on, and tests open.
    pub fn on_the_rig(robot: PathBuf, seed: u64, ideal_current_loop: bool) -> RigArgs {
        RigArgs {
            robot,
            rig: true,
            leader_ports: None,
            follower_ports: None,
            baud: None,
            seed,
            realtime: false,
            ideal_current_loop,
            ptys: false,
            faults: None,
            lockstep: false,
        }
    }
}

/// A path as given, or else relative to the workspace this binary was built from.
pub fn locate(path: &Path) -> PathBuf {
    if path.exists() || path.is_absolute() {
        return path.to_path_buf();
    }
    let fallback = Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(path);
    if fallback.exists() {
        fallback
    } else {
        path.to_path_buf()
    }
}

/// The robot file at `path` ([`locate`]d), with an error that names it.
pub fn load_robot(path: &Path) -> Result<Robot> {
    let path = locate(path);
    Robot::load(&path).with_context(|| format!("loading robot file {}", path.display()))
}

/// The robot, its links (spawned), and the rig if some board is on it.
pub struct Setup {
    /// The robot file, loaded and checked.
    pub robot: Robot,
    /// One link per board of both arms, spawned.
    pub links: PairLinks,
    /// The in-process rig, if any board is on it (kept alive for the session).
    #[cfg(feature = "rig")]
    pub rig: Option<crate::rig::InProcessRig>,
}

impl Setup {
    /// Waits until every board has answered (at most 5 s of the links' clock).
    pub async fn wait_ready(&mut self) -> Result<()> {
        self.links
            .wait_ready(Duration::from_secs(5))
            .await
            .context("connecting to the boards")
    }

    /// The robot file of `args` and links to its boards where `args` put them; on the
    /// in-process rig, the scene of `task` with its scripted operator, seeded with `seed`.
    pub async fn open(args: &RigArgs, task: &Path, seed: u64) -> Result<Setup> {
        Setup::open_scene(args, task, seed, None, false).await
    }

    /// As [`Setup::open`], for a session that only observes (`hpm status`): boards found
    /// latched or energised are left as found ([`LinkOptions::leave_as_found`]).
    pub async fn open_observer(args: &RigArgs, task: &Path, seed: u64) -> Result<Setup> {
        Setup::open_scene(args, task, seed, None, true).await
    }

    /// As [`Setup::open`], for autonomous execution: an in-process rig runs with no
    /// operator (the leader parked) and the task's objects of `variant` (None: the
    /// demonstration objects).
    pub async fn open_autonomous(
        args: &RigArgs,
        task: &Path,
        seed: u64,
        variant: Option<&str>,
    ) -> Result<Setup> {
        Setup::open_scene(args, task, seed, Some(variant), false).await
    }

    /// What the other `open` functions share: `autonomous` is `Some(variant)` for a rig with
    /// no operator (see [`Setup::open_autonomous`]), `observe_only` leaves the boards as
    /// found (see [`Setup::open_observer`]).
    pub async fn open_scene(
        args: &RigArgs,
        task: &Path,
        seed: u64,
        autonomous: Option<Option<&str>>,
        observe_only: bool,
    ) -> Result<Setup> {
        let robot_path = locate(&args.robot);
        let robot = load_robot(&robot_path)?;
        let leader = args.leader_ports.as_deref().map(parse_port_list);
        let follower = args.follower_ports.as_deref().map(parse_port_list);
        let placement = if args.rig || args.ptys {
            Placement::Rig
        } else {
            Placement::Ports {
                leader: leader.as_deref(),
                follower: follower.as_deref(),
            }
        };
        let ports = board_ports(&robot, &[ArmSide::Leader, ArmSide::Follower], placement)?;
        let needs_rig = ports.iter().any(|p| p.is_rig());
        if !needs_rig {
            let rig_only = [
                ("--realtime", args.realtime),
                ("--ideal-current-loop", args.ideal_current_loop),
                ("--faults", args.faults.is_some()),
            ];
            if let Some((flag, _)) = rig_only.iter().find(|f| f.1) {
                bail!(
                    "{flag} is an option of the in-process emulated rig, and no board of this \
                     run is on it (add --rig to run on the rig)"
                );
            }
        }
        #[cfg(feature = "rig")]
        let rig = if needs_rig {
            let task = locate(task);
            let mut options = crate::rig::RigOptions {
                seed,
                clock: if args.realtime {
                    crate::rig::Clock::RealTime
                } else {
                    crate::rig::Clock::Lockstep
                },
                ideal_current_loop: args.ideal_current_loop,
                ..Default::default()
            };
            if let Some(f) = &args.faults {
                options.link_faults =
                    crate::rig::LinkFaults::from_arg(f).with_context(|| format!("--faults {f}"))?;
            }
            let context = || {
                format!(
                    "starting the in-process rig ({} / {})",
                    robot_path.display(),
                    task.display()
                )
            };
            let transport = if args.ptys { ", through ptys" } else { "" };
            let rig = match autonomous {
                None => {
                    info!("in-process rig{transport}: {}", options.describe());
                    hil_mock::rig::Rig::load(&robot_path, &task, options)
                }
                Some(variant) => {
                    options.operator = false;
                    info!(
                        "in-process rig{transport}, no operator: {}",
                        options.describe()
                    );
                    let mut scene = hil_mock::task::Task::load(&task)
                        .with_context(|| format!("reading task file {}", task.display()))?;
                    if let Some(v) = variant {
                        scene = scene
                            .with_variant(v)
                            .with_context(|| format!("task {}: variant {v}", task.display()))?;
                    }
                    hil_mock::rig::Rig::new(robot.clone(), scene, options)
                }
            };
            let rig = rig.and_then(|r| crate::rig::InProcessRig::from_rig(r, args.ptys));
            Some(rig.with_context(context)?)
        } else {
            None
        };
        #[cfg(not(feature = "rig"))]
        let _ = (task, seed, needs_rig, autonomous);
        #[cfg(feature = "rig")]
        let mut rig = RigSlot(rig);
        #[cfg(not(feature = "rig"))]
        let mut rig = RigSlot;
        let conns = connectors(ports, link_baud(&robot, args.baud), |arm, board| {
            rig.take(arm, board)
        })?;
        // Lockstep: the rig waits for us, so a verdict by wall-clock silence (a loaded or
        // stalled host) would change the trajectory or call a waiting rig lost.
        let clock = if (needs_rig && !args.realtime) || args.lockstep {
            LinkClock::Lockstep
        } else {
            LinkClock::RealTime
        };
        let mut options = LinkOptions::for_robot(&robot, clock);
        #[cfg(feature = "rig")]
        if needs_rig && clock == LinkClock::Lockstep && args.faults.is_some() {
            // Frames the rig drops on purpose never come: only a wall-clock deadline closes
            // such a cycle (and lets a silent board's missed cycles be counted).
            options.deadline = crate::rig::LOSSY_LOCKSTEP_DEADLINE;
        }
        options.leave_as_found = observe_only;
        let links = PairLinks::spawn(ArmLayout::of(&robot), conns, options);
        Ok(Setup {
            robot,
            links,
            #[cfg(feature = "rig")]
            rig: rig.0,
        })
    }

    /// The robot, the links and the rig (if any), apart.
    pub fn split(self) -> (Robot, PairLinks, RigSlot) {
        #[cfg(feature = "rig")]
        let slot = RigSlot(self.rig);
        #[cfg(not(feature = "rig"))]
        let slot = RigSlot;
        (self.robot, self.links, slot)
    }

    /// The robot, teleoperation over the links (the robot file's coupling) and the rig.
    pub fn bilateral(self) -> (Robot, Bilateral, RigSlot) {
        let coupling = Coupling::for_robot(&self.robot);
        let (robot, links, slot) = self.split();
        (robot, Bilateral::new(links, coupling), slot)
    }
}

/// The in-process rig of a session, if it runs on one (kept alive while the links are used).
#[cfg(feature = "rig")]
pub struct RigSlot(Option<crate::rig::InProcessRig>);
/// The in-process rig of a session: never, in a build without the `rig` feature.
#[cfg(not(feature = "rig"))]
pub struct RigSlot;

impl RigSlot {
    /// Whether the session runs on the rig.
    pub fn present(&self) -> bool {
        #[cfg(feature = "rig")]
        return self.0.is_some();
        #[cfg(not(feature = "rig"))]
        false
    }
    /// The rig's success detector's verdict on the episode so far (`None` off the rig).
    pub fn outcome(&self) -> Option<String> {
        #[cfg(feature = "rig")]
        return self.0.as_ref().map(|r| r.outcome_label());
        #[cfg(not(feature = "rig"))]
        None
    }
}

/// The Foxglove live view if `--live` was given (feature `foxglove`); without the feature
/// `--live` is refused.
#[cfg(feature = "foxglove")]
pub struct LiveSlot(Option<crate::live::LiveView>);
/// The live view: never, in a build without the `foxglove` feature.
#[cfg(not(feature = "foxglove"))]
pub struct LiveSlot;

impl LiveSlot {
    /// Starts the view on `addr` for `robot`'s joints (none without `addr`).
    pub async fn start(addr: Option<SocketAddr>, robot: &Robot) -> Result<LiveSlot> {
        #[cfg(feature = "foxglove")]
        {
            let Some(addr) = addr else {
                return Ok(LiveSlot(None));
            };
            let options = crate::live::LiveOptions {
                addr,
                ..Default::default()
            };
            let view = crate::live::LiveView::start(options, ArmLayout::of(robot).names)
                .await
                .with_context(|| format!("--live {addr}"))?;
            println!(
                "live view: ws://{} (Foxglove: Open connection → Foxglove WebSocket)",
                view.local_addr()
            );
            Ok(LiveSlot(Some(view)))
        }
        #[cfg(not(feature = "foxglove"))]
        {
            let _ = robot;
            if let Some(addr) = addr {
                bail!("--live {addr}: this hpm was built without the `foxglove` feature");
            }
            Ok(LiveSlot)
        }
    }

    /// The safe start ([`Bilateral::engage`]), every cycle of it offered to the view.
    pub async fn engage(
        &mut self,
        pair: &mut Bilateral,
        period_s: f64,
    ) -> Result<Duration, crate::error::HostError> {
        let options = EngageOptions::default();
        #[cfg(feature = "foxglove")]
        if let Some(v) = &mut self.0 {
            return pair
                .engage_observed(options, v.engage_hook(0.0, period_s))
                .await;
        }
        let _ = period_s;
        pair.engage(options).await
    }

    /// After a cycle: offers the pair's tick (rate-limited, never waits).
    pub fn pair(&mut self, pair: &Bilateral, time_s: f64) {
        #[cfg(feature = "foxglove")]
        if let Some(v) = &mut self.0 {
            v.publish_pair(pair, time_s);
        }
        #[cfg(not(feature = "foxglove"))]
        let _ = (pair, time_s);
    }

    /// After a recorded tick: offers it (rate-limited, never waits).
    pub fn tick(&mut self, tick: &dataset::Tick<'_>) {
        #[cfg(feature = "foxglove")]
        if let Some(v) = &mut self.0 {
            v.publish_tick(tick);
        }
        #[cfg(not(feature = "foxglove"))]
        let _ = tick;
    }

    /// Boards and coupling now (between runs, when no tick is offered).
    pub fn status(&self, pair: &Bilateral, time_s: f64) {
        #[cfg(feature = "foxglove")]
        if let Some(v) = &self.0 {
            v.send_status(pair, time_s);
        }
        #[cfg(not(feature = "foxglove"))]
        let _ = (pair, time_s);
    }

    /// Stops the view (if any) and prints its counters.
    pub async fn close(&mut self) {
        #[cfg(feature = "foxglove")]
        if let Some(v) = self.0.take() {
            let c = v.close().await;
            println!(
                "live view: {} ticks offered, {} frames queued, {} dropped, {} published",
                c.offered, c.queued, c.dropped, c.published
            );
        }
    }
}

/// A flag that Ctrl-C raises (once, with a warning that both arms stop): long-running
/// commands poll it between cycles and end the way Stop would.
pub fn ctrl_c_flag() -> Arc<AtomicBool> {
    let flag = Arc::new(AtomicBool::new(false));
    let f = flag.clone();
    tokio::spawn(async move {
        if tokio::signal::ctrl_c().await.is_ok() {
            warn!("Ctrl-C: stopping both arms");
            f.store(true, Ordering::SeqCst);
        }
    });
    flag
}

impl RigSlot {
    /// A session on `rig` (none: on hardware).
    #[cfg(feature = "rig")]
    pub fn new(rig: Option<crate::rig::InProcessRig>) -> RigSlot {
        RigSlot(rig)
    }

    /// The connector of `arm`'s board `board` on the rig (for [`connectors`]), or why
    /// there is none.
    pub fn take(&mut self, arm: ArmSide, board: u8) -> Result<Connector, String> {
        #[cfg(feature = "rig")]
        {
            match self.0.as_mut() {
                Some(r) => r.take(arm, board),
                None => Err("no rig started".into()),
            }
        }
        #[cfg(not(feature = "rig"))]
        {
            let _ = (arm, board);
            Err("this hpm was built without the `rig` feature".into())
        }
    }

    /// No rig (a session on hardware).
    pub fn none() -> RigSlot {
        #[cfg(feature = "rig")]
        return RigSlot(None);
        #[cfg(not(feature = "rig"))]
        RigSlot
    }
}
