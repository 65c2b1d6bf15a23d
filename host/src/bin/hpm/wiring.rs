//! How a command reaches its boards: the robot file, the links, the in-process rig and the
//! live view ([`Setup`]), paths relative to the workspace, and Ctrl-C.

use crate::RigArgs;
use anyhow::{bail, Context, Result};
use host::bilateral::{Bilateral, EngageOptions};
use host::coupling::Coupling;
use host::link::{ArmSide, Connector};
use host::pair::{LinkClock, LinkOptions, PairLinks};
use host::setup::{board_ports, connectors, link_baud, parse_port_list, Placement};
use host::state::ArmLayout;
use robot::Robot;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;
use tracing::{info, warn};

/// A path as given, or else relative to the workspace this binary was built from.
pub(crate) fn locate(path: &Path) -> PathBuf {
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
pub(crate) fn load_robot(path: &Path) -> Result<Robot> {
    let path = locate(path);
    Robot::load(&path).with_context(|| format!("loading robot file {}", path.display()))
}

/// The robot, its links (spawned), and the rig if some board is on it.
pub(crate) struct Setup {
    pub(crate) robot: Robot,
    pub(crate) links: PairLinks,
    #[cfg(feature = "rig")]
    pub(crate) rig: Option<host::rig::InProcessRig>,
}

impl Setup {
    /// Waits until every board has answered (at most 5 s of the links' clock).
    pub(crate) async fn wait_ready(&mut self) -> Result<()> {
        self.links
            .wait_ready(Duration::from_secs(5))
            .await
            .context("connecting to the boards")
    }

    pub(crate) async fn open(args: &RigArgs, task: &Path, seed: u64) -> Result<Setup> {
        Setup::open_scene(args, task, seed, None, false).await
    }

    /// As [`Setup::open`], for a session that only observes (`hpm status`): boards found
    /// latched or energised are left as found ([`LinkOptions::leave_as_found`]).
    pub(crate) async fn open_observer(args: &RigArgs, task: &Path, seed: u64) -> Result<Setup> {
        Setup::open_scene(args, task, seed, None, true).await
    }

    /// As [`Setup::open`], for autonomous execution: an in-process rig runs with no
    /// operator (the leader parked) and the task's objects of `variant` (None: the
    /// demonstration objects).
    pub(crate) async fn open_autonomous(
        args: &RigArgs,
        task: &Path,
        seed: u64,
        variant: Option<&str>,
    ) -> Result<Setup> {
        Setup::open_scene(args, task, seed, Some(variant), false).await
    }

    pub(crate) async fn open_scene(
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
        let mut rig = if needs_rig {
            let task = locate(task);
            let mut options = host::rig::RigOptions {
                seed,
                clock: if args.realtime {
                    host::rig::Clock::RealTime
                } else {
                    host::rig::Clock::Lockstep
                },
                ideal_current_loop: args.ideal_current_loop,
                ..Default::default()
            };
            if let Some(f) = &args.faults {
                options.link_faults =
                    host::rig::LinkFaults::from_arg(f).with_context(|| format!("--faults {f}"))?;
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
            let rig = rig.and_then(|r| host::rig::InProcessRig::from_rig(r, args.ptys));
            Some(rig.with_context(context)?)
        } else {
            None
        };
        #[cfg(not(feature = "rig"))]
        let _ = (task, seed, needs_rig, autonomous);
        let conns = connectors(
            ports,
            link_baud(&robot, args.baud),
            |arm, board| -> Result<Connector, String> {
                #[cfg(feature = "rig")]
                {
                    match rig.as_mut() {
                        Some(r) => r.take(arm, board),
                        None => Err("no rig started".into()),
                    }
                }
                #[cfg(not(feature = "rig"))]
                {
                    let _ = (arm, board);
                    Err("this hpm was built without the `rig` feature".into())
                }
            },
        )?;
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
            options.deadline = host::rig::LOSSY_LOCKSTEP_DEADLINE;
        }
        options.leave_as_found = observe_only;
        let links = PairLinks::spawn(ArmLayout::of(&robot), conns, options);
        Ok(Setup {
            robot,
            links,
            #[cfg(feature = "rig")]
            rig,
        })
    }

    /// The robot, the links and the rig (if any), apart.
    pub(crate) fn split(self) -> (Robot, PairLinks, RigSlot) {
        #[cfg(feature = "rig")]
        let slot = RigSlot(self.rig);
        #[cfg(not(feature = "rig"))]
        let slot = RigSlot;
        (self.robot, self.links, slot)
    }

    pub(crate) fn bilateral(self) -> (Robot, Bilateral, RigSlot) {
        let coupling = Coupling::for_robot(&self.robot);
        let (robot, links, slot) = self.split();
        (robot, Bilateral::new(links, coupling), slot)
    }
}

#[cfg(feature = "rig")]
pub(crate) struct RigSlot(Option<host::rig::InProcessRig>);
#[cfg(not(feature = "rig"))]
pub(crate) struct RigSlot;

impl RigSlot {
    pub(crate) fn present(&self) -> bool {
        #[cfg(feature = "rig")]
        return self.0.is_some();
        #[cfg(not(feature = "rig"))]
        false
    }
    pub(crate) fn outcome(&self) -> Option<String> {
        #[cfg(feature = "rig")]
        return self.0.as_ref().map(|r| r.outcome_label());
        #[cfg(not(feature = "rig"))]
        None
    }
}

/// The Foxglove live view if `--live` was given (feature `foxglove`); without the feature
/// `--live` is refused.
#[cfg(feature = "foxglove")]
pub(crate) struct LiveSlot(Option<host::live::LiveView>);
#[cfg(not(feature = "foxglove"))]
pub(crate) struct LiveSlot;

impl LiveSlot {
    pub(crate) async fn start(addr: Option<SocketAddr>, robot: &Robot) -> Result<LiveSlot> {
        #[cfg(feature = "foxglove")]
        {
            let Some(addr) = addr else {
                return Ok(LiveSlot(None));
            };
            let options = host::live::LiveOptions {
                addr,
                ..Default::default()
            };
            let view = host::live::LiveView::start(options, ArmLayout::of(robot).names)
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
    pub(crate) async fn engage(
        &mut self,
        pair: &mut Bilateral,
        period_s: f64,
    ) -> Result<Duration, host::error::HostError> {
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
    pub(crate) fn pair(&mut self, pair: &Bilateral, time_s: f64) {
        #[cfg(feature = "foxglove")]
        if let Some(v) = &mut self.0 {
            v.publish_pair(pair, time_s);
        }
        #[cfg(not(feature = "foxglove"))]
        let _ = (pair, time_s);
    }

    /// After a recorded tick: offers it (rate-limited, never waits).
    pub(crate) fn tick(&mut self, tick: &dataset::Tick<'_>) {
        #[cfg(feature = "foxglove")]
        if let Some(v) = &mut self.0 {
            v.publish_tick(tick);
        }
        #[cfg(not(feature = "foxglove"))]
        let _ = tick;
    }

    /// Boards and coupling now (between runs, when no tick is offered).
    pub(crate) fn status(&self, pair: &Bilateral, time_s: f64) {
        #[cfg(feature = "foxglove")]
        if let Some(v) = &self.0 {
            v.send_status(pair, time_s);
        }
        #[cfg(not(feature = "foxglove"))]
        let _ = (pair, time_s);
    }

    /// Stops the view (if any) and prints its counters.
    pub(crate) async fn close(&mut self) {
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

pub(crate) fn ctrl_c_flag() -> Arc<AtomicBool> {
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
    pub(crate) fn none() -> RigSlot {
        #[cfg(feature = "rig")]
        return RigSlot(None);
        #[cfg(not(feature = "rig"))]
        RigSlot
    }
}
