//! `hpm`: the HPM host command line.
//!
//! Every command runs against the in-process emulated rig by default (boards on port `rig`
//! in the robot file); `--leader-ports` / `--follower-ports` (or ports in the file) select
//! real boards, rig ptys (`hil-mock` prints them) or `tcp:HOST:PORT` (QEMU).

use anyhow::{bail, Context, Result};
use clap::{Args, Parser, Subcommand};
use host::bilateral::{Bilateral, EngageOptions};
use host::coupling::Coupling;
use host::link::{ArmSide, Connector};
use host::pair::{LinkOptions, PairLinks};
use host::setup::{board_ports, connectors, parse_port_list, DEFAULT_BAUD};
use host::state::ArmLayout;
use host::task::TaskInfo;
use host::wire;
use indicatif::{ProgressBar, ProgressStyle};
use robot::Robot;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tracing::{info, warn};

#[cfg(feature = "rig")]
mod demo;
mod run_model;

/// HPM: bilateral teleoperation, demonstration learning and hierarchical proportion models.
#[derive(Parser)]
#[command(version, about)]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

/// Where the boards are.
#[derive(Args, Clone, Debug)]
struct RigArgs {
    /// Robot description file (joints, boards, ports, gains, limits, motors).
    #[arg(long, default_value = "robots/crane-x7.toml")]
    robot: PathBuf,
    /// Leader ports, one per board in board-id order (comma-separated): serial devices,
    /// ptys, `tcp:HOST:PORT`, or `rig`. Default: the robot file's ports.
    #[arg(long)]
    leader_ports: Option<String>,
    /// Follower ports, as `--leader-ports`.
    #[arg(long)]
    follower_ports: Option<String>,
    /// Serial baud rate, bit/s.
    #[arg(long, default_value_t = DEFAULT_BAUD)]
    baud: u32,
    /// In-process rig: seed of everything random.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// In-process rig: run in real time instead of lockstep virtual time.
    #[arg(long)]
    realtime: bool,
    /// In-process rig: skip the 20 kHz FOC emulation (much faster; the current loop is
    /// then not what runs).
    #[arg(long)]
    ideal_current_loop: bool,
    /// In-process rig: reach its boards through ptys (serial devices, as the `hil-mock`
    /// binary offers them) instead of in-process streams.
    #[arg(long)]
    ptys: bool,
    /// In-process rig: link faults, e.g. `corrupt=1e-5,drop=0.001,reset=follower:3@2s`.
    #[arg(long)]
    faults: Option<String>,
    /// The boards behind `--leader-ports`/`--follower-ports` are a lockstep rig (`hil-mock
    /// --lockstep`): judge them in its virtual time — a silent board is a rig waiting for
    /// us, a closed port is a rig gone — instead of by wall-clock silence.
    #[arg(long)]
    lockstep: bool,
}

#[derive(Subcommand)]
enum Cmd {
    /// Print the link protocol's identity and frame budget.
    Protocol {
        /// Joints per board to size frames for.
        #[arg(long, default_value_t = 7, value_parser = host::setup::count)]
        joints: usize,
        /// Servo / stream rate, Hz.
        #[arg(long, default_value_t = 1000.0, value_parser = host::setup::positive_number)]
        rate_hz: f64,
        /// UART baud rate, bit/s.
        #[arg(long, default_value_t = 3_000_000.0, value_parser = host::setup::positive_number)]
        baud: f64,
    },
    /// Bilateral teleoperation: leader ⇄ follower every servo tick, until Ctrl-C (or
    /// --duration). On the rig the scripted operator of --task moves the leader.
    Teleop {
        #[command(flatten)]
        rig: RigArgs,
        /// Task file (on the rig: what the scripted operator does).
        #[arg(long, default_value = "tasks/pick-place-right-to-left.toml")]
        task: PathBuf,
        /// Stop after this many seconds of coupled teleoperation (rig default: the task's
        /// duration; hardware default: until Ctrl-C).
        #[arg(long, value_parser = host::setup::positive_seconds)]
        duration: Option<f64>,
        /// Live view in Foxglove (build feature `foxglove`): serve the Foxglove WebSocket
        /// on ADDR (default 127.0.0.1:8765, this machine only).
        #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = "127.0.0.1:8765")]
        live: Option<SocketAddr>,
    },
    /// Record demonstrations into a LeRobotDataset v3 folder (appends if it exists).
    Record {
        #[command(flatten)]
        rig: RigArgs,
        /// Task file: its name is the episode's task, its duration the episode length.
        #[arg(long)]
        task: PathBuf,
        /// Episodes to record.
        #[arg(long, default_value_t = 1, value_parser = host::setup::count)]
        episodes: usize,
        /// Dataset folder.
        #[arg(long, default_value = "datasets/demos")]
        out: PathBuf,
        /// Episode length, s (default: the task's duration).
        #[arg(long, value_parser = host::setup::positive_seconds)]
        duration: Option<f64>,
        /// Live view in Foxglove (build feature `foxglove`): serve the Foxglove WebSocket
        /// on ADDR (default 127.0.0.1:8765, this machine only).
        #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = "127.0.0.1:8765")]
        live: Option<SocketAddr>,
    },
    /// PNG plots of one episode: leader vs follower θ and τ per joint.
    Plot {
        /// Episode index.
        episode: usize,
        /// Dataset folder.
        #[arg(long, default_value = "datasets/demos")]
        dataset: PathBuf,
        /// Output folder (default: <dataset>/plots).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Train the motion primitives and the hierarchical models from a recorded dataset.
    Train {
        /// Dataset folder (LeRobotDataset v3, as `hpm record` writes it).
        #[arg(long, default_value = "datasets/demos")]
        dataset: PathBuf,
        /// Model folder to write.
        #[arg(long)]
        out: PathBuf,
        /// Sizes and hyperparameters: `quick` (small, minutes) or `paper` (the paper's sizes).
        #[arg(long, default_value = "quick", value_parser = host::setup::preset_parser())]
        preset: String,
        /// TOML file overriding any field of the preset (see `learn::train::TrainConfig`).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Target task (task name as recorded): its episodes train the upper layers and the
        /// baseline; default: every episode serves every role.
        #[arg(long)]
        target_task: Option<String>,
        /// Primitive tasks, comma-separated (default: every task but the target).
        #[arg(long)]
        primitive_tasks: Option<String>,
        /// Train only on episodes with one of these outcomes, comma-separated ("" = all).
        #[arg(long, default_value = "success")]
        outcomes: String,
    },
    /// Closed-loop trials of a trained model on the emulated rig (lockstep), with the task's
    /// execution objects; prints the success rate and writes a JSON report.
    #[cfg(feature = "rig")]
    Eval {
        /// Robot description file.
        #[arg(long, default_value = "robots/crane-x7.toml")]
        robot: PathBuf,
        /// Task file.
        #[arg(long)]
        task: PathBuf,
        /// Task variant (execution objects); `none` keeps the demonstration objects.
        #[arg(long, default_value = "execution")]
        variant: String,
        /// Model folder (`hpm train --out`).
        #[arg(long)]
        model: PathBuf,
        /// Planner (`replay`: no model, the recorded leader replayed).
        #[arg(long, default_value = "sampling", value_parser = host::setup::planner_parser())]
        planner: learn::model::PlannerKind,
        /// Trials.
        #[arg(long, default_value_t = 20, value_parser = host::setup::count)]
        trials: usize,
        /// Seed of trial 0 (trial i uses seed + i).
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Skip the 20 kHz FOC emulation (faster; the current loop is then not what runs).
        #[arg(long)]
        ideal_current_loop: bool,
        /// JSON report path (default: <model>/eval-<task>-<planner>.json).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Also record every trial into this dataset folder (plot them with `hpm plot`).
        #[arg(long)]
        record: Option<PathBuf>,
        #[command(flatten)]
        sampling: run_model::SamplingArgs,
        /// How the virtual leader moves between model updates: `step` (the prediction at
        /// once) or `ramp` (reached over the model period).
        #[arg(long, default_value = "step")]
        hold: host::command_ramp::Hold,
    },
    /// The paper's experiment end to end on the emulated rig: record the demonstrations,
    /// train every model, evaluate the four planners on the two validation tasks, report.
    #[cfg(feature = "rig")]
    Demo(demo::DemoArgs),
    /// A trained model drives the follower: the planner's predicted leader state streamed
    /// to the follower boards as their bilateral reference, until the task's duration (rig)
    /// or Ctrl-C.
    Run(run_model::RunArgs),
    /// Each board's mode, faults, limit flags, link statistics and loop timing.
    Status {
        #[command(flatten)]
        rig: RigArgs,
        /// Task file (rig only).
        #[arg(long, default_value = "tasks/pick-place-right-to-left.toml")]
        task: PathBuf,
        /// Measurement window, s.
        #[arg(long, default_value_t = 1.0, value_parser = host::setup::positive_seconds)]
        window: f64,
    },
    /// Host loop timing: lateness of command ticks and round-trip latency from echoed
    /// sequence numbers, over a coupled teleoperation run.
    BenchLink {
        #[command(flatten)]
        rig: RigArgs,
        /// Task file (rig only).
        #[arg(long, default_value = "tasks/pick-place-right-to-left.toml")]
        task: PathBuf,
        /// Seconds of coupled operation measured.
        #[arg(long, default_value_t = 5.0, value_parser = host::setup::positive_seconds)]
        seconds: f64,
    },
}

fn main() -> Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    if let Cmd::Protocol {
        joints,
        rate_hz,
        baud,
    } = cli.command
    {
        return protocol_info(joints, rate_hz, baud);
    }
    if let Cmd::Plot {
        episode,
        dataset,
        out,
    } = &cli.command
    {
        let out = out.clone().unwrap_or_else(|| dataset.join("plots"));
        let files = host::plot::plot_episode(dataset, *episode, &out)
            .with_context(|| format!("plotting episode {episode} of {}", dataset.display()))?;
        for f in files {
            println!("{}", f.display());
        }
        return Ok(());
    }
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .context("starting the async runtime")?;
    runtime.block_on(async move {
        match cli.command {
            Cmd::Teleop {
                rig,
                task,
                duration,
                live,
            } => teleop(rig, task, duration, live).await,
            Cmd::Record {
                rig,
                task,
                episodes,
                out,
                duration,
                live,
            } => record_live(rig, task, episodes, out, duration, live).await,
            Cmd::Status { rig, task, window } => status(rig, task, window).await,
            Cmd::Train {
                dataset,
                out,
                preset,
                config,
                target_task,
                primitive_tasks,
                outcomes,
            } => {
                let cfg = train_config(
                    &preset,
                    config.as_deref(),
                    target_task,
                    primitive_tasks.as_deref(),
                    &outcomes,
                )?;
                train(cfg, dataset, out, learn::train::Progress::Bars)
                    .await
                    .map(|_| ())
            }
            #[cfg(feature = "rig")]
            Cmd::Eval {
                robot,
                task,
                variant,
                model,
                planner,
                trials,
                seed,
                ideal_current_loop,
                out,
                record,
                sampling,
                hold,
            } => {
                let variant = (variant != "none").then_some(variant);
                let job = EvalJob {
                    robot,
                    task,
                    variant,
                    model,
                    planner,
                    trials,
                    seed,
                    ideal_current_loop,
                    record,
                    sampling: sampling.config()?,
                    hold,
                    bar: true,
                };
                eval(&job, out).await.map(|_| ())
            }
            #[cfg(feature = "rig")]
            Cmd::Demo(args) => demo::run(args).await,
            Cmd::BenchLink { rig, task, seconds } => bench(rig, task, seconds).await,
            Cmd::Run(args) => run_model::run(args).await,
            Cmd::Protocol { .. } | Cmd::Plot { .. } => Ok(()),
        }
    })
}

fn protocol_info(joints: usize, rate_hz: f64, baud: f64) -> Result<()> {
    println!("protocol version {}", protocol::PROTOCOL_VERSION);
    println!("schema hash      {:#018x}", protocol::SCHEMA_HASH);
    let period = 1.0 / rate_hz;
    for (name, len) in [
        (
            "command",
            wire::frame_len(&wire::sample_command(joints)).map_err(|e| anyhow::anyhow!("{e:?}"))?,
        ),
        (
            "telemetry",
            wire::frame_len(&wire::sample_telemetry(joints))
                .map_err(|e| anyhow::anyhow!("{e:?}"))?,
        ),
    ] {
        println!(
            "{name:<10} {len:>4} B per frame, {:>5.1} % of {baud} baud at {rate_hz} Hz",
            100.0 * wire::line_use(len, period, baud)
        );
    }
    Ok(())
}

/// A path as given, or else relative to the workspace this binary was built from.
fn locate(path: &Path) -> PathBuf {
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

/// The robot, its links (spawned), and the rig if some board is on it.
struct Setup {
    robot: Robot,
    links: PairLinks,
    #[cfg(feature = "rig")]
    rig: Option<host::rig::InProcessRig>,
}

impl Setup {
    async fn open(args: &RigArgs, task: &Path, seed: u64) -> Result<Setup> {
        Setup::open_scene(args, task, seed, None, false).await
    }

    /// As [`Setup::open`], for a session that only observes (`hpm status`): boards found
    /// latched or energised are left as found ([`LinkOptions::leave_as_found`]).
    async fn open_observer(args: &RigArgs, task: &Path, seed: u64) -> Result<Setup> {
        Setup::open_scene(args, task, seed, None, true).await
    }

    /// As [`Setup::open`], for autonomous execution: an in-process rig runs with no
    /// operator (the leader parked) and the task's objects of `variant` (None: the
    /// demonstration objects).
    async fn open_autonomous(
        args: &RigArgs,
        task: &Path,
        seed: u64,
        variant: Option<&str>,
    ) -> Result<Setup> {
        Setup::open_scene(args, task, seed, Some(variant), false).await
    }

    async fn open_scene(
        args: &RigArgs,
        task: &Path,
        seed: u64,
        autonomous: Option<Option<&str>>,
        observe_only: bool,
    ) -> Result<Setup> {
        let robot_path = locate(&args.robot);
        let robot = Robot::load(&robot_path)
            .with_context(|| format!("loading robot file {}", robot_path.display()))?;
        let leader = args.leader_ports.as_deref().map(parse_port_list);
        let follower = args.follower_ports.as_deref().map(parse_port_list);
        let ports = board_ports(
            &robot,
            &[ArmSide::Leader, ArmSide::Follower],
            leader.as_deref(),
            follower.as_deref(),
        )?;
        let needs_rig = ports.iter().any(|p| p.is_rig());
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
            let rig = match autonomous {
                None => {
                    info!("in-process rig: {}", options.describe());
                    host::rig::InProcessRig::spawn(&robot_path, &task, options)
                }
                Some(variant) => {
                    options.operator = false;
                    info!("in-process rig, no operator: {}", options.describe());
                    let mut scene = hil_mock::task::Task::load(&task)
                        .with_context(|| format!("reading task file {}", task.display()))?;
                    if let Some(v) = variant {
                        scene = scene
                            .with_variant(v)
                            .with_context(|| format!("task {}: variant {v}", task.display()))?;
                    }
                    host::rig::InProcessRig::spawn_task(robot.clone(), scene, options)
                }
            };
            Some(rig.with_context(context)?)
        } else {
            None
        };
        #[cfg(not(feature = "rig"))]
        let _ = (task, seed, needs_rig, autonomous);
        let conns = connectors(
            ports,
            args.baud,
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
        let mut options = if (needs_rig && !args.realtime) || args.lockstep {
            LinkOptions::lockstep(robot.boards.servo_hz)
        } else {
            LinkOptions::for_rate(robot.boards.servo_hz)
        };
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
    fn split(self) -> (Robot, PairLinks, RigSlot) {
        #[cfg(feature = "rig")]
        let slot = RigSlot(self.rig);
        #[cfg(not(feature = "rig"))]
        let slot = RigSlot;
        (self.robot, self.links, slot)
    }

    fn bilateral(self) -> (Robot, Bilateral, RigSlot) {
        let coupling = Coupling::for_robot(&self.robot);
        let (robot, links, slot) = self.split();
        (robot, Bilateral::new(links, coupling), slot)
    }
}

#[cfg(feature = "rig")]
struct RigSlot(Option<host::rig::InProcessRig>);
#[cfg(not(feature = "rig"))]
struct RigSlot;

impl RigSlot {
    fn present(&self) -> bool {
        #[cfg(feature = "rig")]
        return self.0.is_some();
        #[cfg(not(feature = "rig"))]
        false
    }
    fn outcome(&self) -> Option<String> {
        #[cfg(feature = "rig")]
        return self.0.as_ref().map(|r| r.outcome_label());
        #[cfg(not(feature = "rig"))]
        None
    }
}

/// The Foxglove live view if `--live` was given (feature `foxglove`); without the feature
/// `--live` is refused.
#[cfg(feature = "foxglove")]
struct LiveSlot(Option<host::live::LiveView>);
#[cfg(not(feature = "foxglove"))]
struct LiveSlot;

impl LiveSlot {
    async fn start(addr: Option<SocketAddr>, robot: &Robot) -> Result<LiveSlot> {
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
    async fn engage(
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
    fn pair(&mut self, pair: &Bilateral, time_s: f64) {
        #[cfg(feature = "foxglove")]
        if let Some(v) = &mut self.0 {
            v.publish_pair(pair, time_s);
        }
        #[cfg(not(feature = "foxglove"))]
        let _ = (pair, time_s);
    }

    /// After a recorded tick: offers it (rate-limited, never waits).
    fn tick(&mut self, tick: &dataset::Tick<'_>) {
        #[cfg(feature = "foxglove")]
        if let Some(v) = &mut self.0 {
            v.publish_tick(tick);
        }
        #[cfg(not(feature = "foxglove"))]
        let _ = tick;
    }

    /// Boards and coupling now (between runs, when no tick is offered).
    fn status(&self, pair: &Bilateral, time_s: f64) {
        #[cfg(feature = "foxglove")]
        if let Some(v) = &self.0 {
            v.send_status(pair, time_s);
        }
        #[cfg(not(feature = "foxglove"))]
        let _ = (pair, time_s);
    }

    /// Stops the view (if any) and prints its counters.
    async fn close(&mut self) {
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

fn ctrl_c_flag() -> Arc<AtomicBool> {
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

async fn teleop(
    args: RigArgs,
    task: PathBuf,
    duration: Option<f64>,
    live: Option<SocketAddr>,
) -> Result<()> {
    let stop = ctrl_c_flag();
    // A bad task file is an error before anything connects, on hardware too.
    let task_info = TaskInfo::load(locate(&task)).context("--task")?;
    let mut setup = Setup::open(&args, &task, args.seed).await?;
    setup
        .links
        .wait_ready(Duration::from_secs(5))
        .await
        .context("connecting to the boards")?;
    let (robot, mut pair, rig) = setup.bilateral();
    let mut live = match LiveSlot::start(live, &robot).await {
        Ok(l) => l,
        Err(e) => {
            pair.links.shutdown().await;
            return Err(e);
        }
    };
    live.status(&pair, 0.0);
    let limit = duration.or_else(|| rig.present().then_some(task_info.duration));
    info!(
        "{}: {} boards per arm; engaging",
        robot.name,
        robot.boards().len()
    );
    let servo_period = 1.0 / f64::from(robot.boards.servo_hz);
    if let Err(e) = live.engage(&mut pair, servo_period).await {
        // The pair already sent Stop to every board; let the link tasks write it.
        pair.links.shutdown().await;
        return Err(e).context("safe start");
    }
    pair.links.reset_timing();
    let start = Instant::now();
    let period = 1.0 / f64::from(robot.boards.servo_hz);
    let mut ticks = 0u64;
    let result = loop {
        if stop.load(Ordering::SeqCst) {
            break Ok(());
        }
        if let Some(l) = limit {
            if ticks as f64 * period >= l {
                break Ok(());
            }
        }
        if let Err(e) = pair.cycle().await {
            break Err(e);
        }
        ticks += 1;
        live.pair(&pair, ticks as f64 * period);
    };
    let stopped = pair.disengage(Duration::from_secs(1)).await;
    live.status(&pair, ticks as f64 * period);
    live.close().await;
    print_timing(&pair.links);
    print_run_end(
        "teleoperation",
        "both arms",
        ticks,
        period,
        start,
        stopped,
        &rig,
    );
    pair.links.shutdown().await;
    result.context("teleoperation stopped")?;
    Ok(())
}

/// The closing lines of a run: ticks, servo and wall time, whether every board confirmed
/// Stopped, and the rig's task outcome (if on the rig).
fn print_run_end(
    what: &str,
    who: &str,
    ticks: u64,
    period: f64,
    start: Instant,
    stopped: bool,
    rig: &RigSlot,
) {
    println!(
        "{what}: {ticks} ticks ({:.2} s servo time, {:.2} s wall), {who} {}",
        ticks as f64 * period,
        start.elapsed().as_secs_f64(),
        if stopped {
            "stopped"
        } else {
            "NOT confirmed stopped"
        }
    );
    if let Some(o) = rig.outcome() {
        println!("rig task outcome: {o}");
    }
}

fn print_timing(links: &PairLinks) {
    let c = links.cycle_summary();
    println!(
        "host cycle: {} cycles; command lateness {}; {} late (> period), {} incomplete",
        c.cycles, c.lateness, c.late, c.incomplete
    );
    println!(
        "  of which gathering (first → last telemetry of the tick): {}",
        c.gather
    );
    println!(
        "  of which host compute (last telemetry → commands queued): {}",
        c.compute
    );
    for (arm, board, s) in links.link_summaries() {
        println!(
            "  {arm:<8} board {board}: rtt {}, commands unechoed {:.3} %, telemetry lost {:.3} %, crc rejects {} host / {} board, reconnects {}",
            s.round_trip,
            100.0 * s.command_loss,
            100.0 * s.telemetry_loss,
            s.host_crc_rejects,
            s.board_crc_rejects,
            s.reconnects
        );
    }
}

/// `hpm record` without a live view.
#[cfg_attr(not(feature = "rig"), allow(dead_code))]
async fn record(
    args: RigArgs,
    task: PathBuf,
    episodes: usize,
    out: PathBuf,
    duration: Option<f64>,
) -> Result<()> {
    record_live(args, task, episodes, out, duration, None).await
}

/// `hpm record`, with the live view at `live` if given.
async fn record_live(
    args: RigArgs,
    task: PathBuf,
    episodes: usize,
    out: PathBuf,
    duration: Option<f64>,
    live: Option<SocketAddr>,
) -> Result<()> {
    let stop = ctrl_c_flag();
    let task_path = locate(&task);
    let info = TaskInfo::load(&task_path)
        .with_context(|| format!("reading task file {}", task_path.display()))?;
    let seconds = duration.unwrap_or(info.duration);
    let robot_path = locate(&args.robot);
    let robot = Robot::load(&robot_path)
        .with_context(|| format!("loading robot file {}", robot_path.display()))?;
    let layout = ArmLayout::of(&robot);
    let spec = host::record::spec_for(&robot, &layout.names);
    let mut writer = dataset::DatasetWriter::create_or_open(&out, &spec)
        .with_context(|| format!("opening dataset {}", out.display()))?;
    let first = writer.episode_count();
    let ticks = (seconds * spec.fps).round() as usize;
    let mut live = LiveSlot::start(live, &robot).await?;
    println!(
        "recording {episodes} episode(s) of {:?} ({seconds} s, {ticks} ticks) into {} (has {first} episodes)",
        info.name,
        out.display()
    );
    let all = ProgressBar::new((episodes * ticks) as u64);
    all.set_style(
        ProgressStyle::with_template(
            "{bar:40} {pos}/{len} ticks  episode {msg}  {elapsed_precise} (eta {eta})",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let mut hardware_links: Option<Bilateral> = None;
    for e in 0..episodes {
        all.set_message(format!("{}/{episodes}", e + 1));
        // On the rig, a fresh rig per episode is the task reset (seeded per episode); on
        // hardware the links persist and the operator resets the scene.
        let (mut pair, rig) = match hardware_links.take() {
            Some(p) => {
                all.suspend(|| {
                    println!("reset the scene for episode {}, then press Enter", e + 1);
                    let mut line = String::new();
                    let _ = std::io::stdin().read_line(&mut line);
                });
                (p, RigSlot::none())
            }
            None => {
                let seed = args.seed.wrapping_add((first + e) as u64);
                let mut setup = Setup::open(&args, &task_path, seed).await?;
                setup
                    .links
                    .wait_ready(Duration::from_secs(5))
                    .await
                    .context("connecting to the boards")?;
                let (_, pair, rig) = setup.bilateral();
                (pair, rig)
            }
        };
        let base = all.position();
        live.status(&pair, 0.0);
        let report = host::record::record_episode(
            &mut pair,
            &mut writer,
            &info.name,
            ticks,
            EngageOptions::default(),
            |n, tick| {
                live.tick(tick);
                all.set_position(base + n as u64);
                !stop.load(Ordering::SeqCst)
            },
            || rig.outcome().unwrap_or_else(|| "unlabelled".into()),
        )
        .await;
        live.status(&pair, seconds);
        match report {
            Ok(r) => all.suspend(|| {
                println!(
                    "episode {} committed: {} frames at {} fps, outcome {}, safe start {:.2} s{}",
                    r.index,
                    r.ticks,
                    spec.fps,
                    r.outcome,
                    r.engage_s,
                    if r.held_frames > 0 {
                        format!(
                            " ({} frames without telemetry hold the last values)",
                            r.held_frames
                        )
                    } else {
                        String::new()
                    }
                )
            }),
            Err(err) => {
                pair.links.shutdown().await;
                all.abandon();
                live.close().await;
                return Err(err).with_context(|| format!("episode {} of {}", e + 1, episodes));
            }
        }
        if rig.present() {
            pair.links.shutdown().await;
        } else {
            hardware_links = Some(pair);
        }
        if stop.load(Ordering::SeqCst) {
            break;
        }
    }
    all.finish();
    if let Some(p) = hardware_links {
        p.links.shutdown().await;
    }
    live.close().await;
    println!(
        "{}: {} episodes, {} ticks",
        out.display(),
        writer.episode_count(),
        writer.total_frames()
    );
    Ok(())
}

impl RigSlot {
    fn none() -> RigSlot {
        #[cfg(feature = "rig")]
        return RigSlot(None);
        #[cfg(not(feature = "rig"))]
        RigSlot
    }
}

async fn status(args: RigArgs, task: PathBuf, window: f64) -> Result<()> {
    let mut setup = Setup::open_observer(&args, &task, args.seed).await?;
    setup
        .links
        .wait_ready(Duration::from_secs(5))
        .await
        .context("connecting to the boards")?;
    let report = host::status::collect(&mut setup.links, Duration::from_secs_f64(window)).await?;
    print!("{}", report.to_table());
    setup.links.shutdown().await;
    Ok(())
}

async fn bench(args: RigArgs, task: PathBuf, seconds: f64) -> Result<()> {
    let mut setup = Setup::open(&args, &task, args.seed).await?;
    setup
        .links
        .wait_ready(Duration::from_secs(5))
        .await
        .context("connecting to the boards")?;
    let (robot, mut pair, _rig) = setup.bilateral();
    if let Err(e) = pair.engage(EngageOptions::default()).await {
        // The pair already sent Stop to every board; let the link tasks write it.
        pair.links.shutdown().await;
        return Err(e).context("safe start");
    }
    pair.links.reset_timing();
    let ticks = (seconds * f64::from(robot.boards.servo_hz)).round() as u64;
    let bar = ProgressBar::new(ticks);
    let start = Instant::now();
    for _ in 0..ticks {
        pair.cycle().await.context("benchmark run")?;
        bar.inc(1);
    }
    bar.finish_and_clear();
    let wall = start.elapsed().as_secs_f64();
    pair.disengage(Duration::from_secs(1)).await;
    println!(
        "bench-link: {ticks} coupled ticks of {} ({} boards per arm) in {wall:.2} s wall ({:.0} ticks/s), transport {}",
        robot.name,
        robot.boards().len(),
        ticks as f64 / wall,
        if args.ptys {
            "rig ptys"
        } else if args.leader_ports.is_some() || args.follower_ports.is_some() {
            "serial/pty/tcp"
        } else {
            "in-process rig streams"
        }
    );
    print_timing(&pair.links);
    if ticks > 0 && pair.links.cycle_summary().cycles == 0 {
        bail!("no cycle completed");
    }
    pair.links.shutdown().await;
    Ok(())
}

/// A training configuration: the preset, then the TOML file's fields, then the flags.
fn train_config(
    preset: &str,
    file: Option<&Path>,
    target_task: Option<String>,
    primitive_tasks: Option<&str>,
    outcomes: &str,
) -> Result<learn::train::TrainConfig> {
    let mut cfg = learn::train::TrainConfig::preset(preset).context("--preset")?;
    if let Some(file) = file {
        cfg = overlay_toml(cfg, file, "training config")?;
    }
    if let Some(t) = target_task {
        cfg.target_task = t;
    }
    if let Some(p) = primitive_tasks {
        cfg.primitive_tasks = p
            .split(',')
            .map(str::trim)
            .filter(|s| !s.is_empty())
            .map(String::from)
            .collect();
    }
    cfg.outcomes = outcomes
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(String::from)
        .collect();
    cfg.validate().context("training config")?;
    Ok(cfg)
}

/// `base` with every field set in the TOML file `file` replaced; an unknown field or a value
/// of the wrong type is an error naming the file and field (`what`: "training config", …).
pub(crate) fn overlay_toml<T>(base: T, file: &Path, what: &str) -> Result<T>
where
    T: serde::Serialize + serde::de::DeserializeOwned,
{
    let text = std::fs::read_to_string(file)
        .with_context(|| format!("reading {what} {}", file.display()))?;
    let over: toml::Table =
        toml::from_str(&text).with_context(|| format!("{what} {}", file.display()))?;
    let mut table = toml::Table::try_from(&base).with_context(|| format!("{what} as TOML"))?;
    for (k, v) in over {
        if !table.contains_key(&k) {
            bail!(
                "{what} {}: unknown field `{k}` (fields: {})",
                file.display(),
                table.keys().cloned().collect::<Vec<_>>().join(", ")
            );
        }
        table.insert(k, v);
    }
    table
        .try_into()
        .with_context(|| format!("{what} {}", file.display()))
}

/// `hpm train`: trains on a blocking thread (burn), with or without progress bars.
async fn train(
    cfg: learn::train::TrainConfig,
    dataset: PathBuf,
    out: PathBuf,
    progress: learn::train::Progress,
) -> Result<learn::train::TrainReport> {
    println!(
        "training preset {:?} on {} (target task {:?}) into {}",
        cfg.preset,
        dataset.display(),
        cfg.target_task,
        out.display()
    );
    let (d, o) = (dataset.clone(), out.clone());
    let report = tokio::task::spawn_blocking(move || learn::train::train(&cfg, &d, &o, progress))
        .await
        .context("training thread")?
        .with_context(|| format!("training on {} into {}", dataset.display(), out.display()))?;
    println!(
        "model {}: {} primitives, decimation {}, {} networks in {:.1} s{}",
        report.model_dir.display(),
        report.primitives,
        report.decimation,
        report.networks.len(),
        report.seconds,
        report
            .loss_plot
            .as_ref()
            .map(|p| format!("; loss curves {}", p.display()))
            .unwrap_or_default()
    );
    print!("{}", learn::train::held_out::table(&report.held_out));
    for r in report.held_out.iter().filter(|r| !r.beats_persistence()) {
        warn!(
            "{} does not beat persistence on the joint angles of the held-out episodes \
             (θ MSE {:.2}× that of \"no change\"): it is not trained",
            r.network,
            r.theta_ratio()
        );
    }
    if report.held_out.is_empty() {
        warn!("no held-out episodes (every task has one episode): networks are not validated");
    }
    for w in &report.warnings {
        warn!("{w}");
    }
    Ok(report)
}

/// What `hpm eval` runs.
#[cfg(feature = "rig")]
struct EvalJob {
    robot: PathBuf,
    task: PathBuf,
    variant: Option<String>,
    model: PathBuf,
    planner: learn::model::PlannerKind,
    trials: usize,
    seed: u64,
    ideal_current_loop: bool,
    record: Option<PathBuf>,
    sampling: learn::planner::SamplingConfig,
    hold: host::command_ramp::Hold,
    /// Show a progress bar (off while several evaluations share the terminal).
    bar: bool,
}

#[cfg(feature = "rig")]
/// `hpm eval`: trials with a progress bar; writes the JSON report and returns it with the
/// first trial's proportions.
async fn eval(
    job: &EvalJob,
    out: Option<PathBuf>,
) -> Result<(host::eval::EvalReport, host::eval::ProportionTrace)> {
    let robot_path = locate(&job.robot);
    let robot = Robot::load(&robot_path)
        .with_context(|| format!("loading robot file {}", robot_path.display()))?;
    let task_path = locate(&job.task);
    let task = hil_mock::task::Task::load(&task_path)
        .with_context(|| format!("reading task file {}", task_path.display()))?;
    let planner = job.planner;
    let model = learn::model::Model::load(
        &job.model,
        &learn::model::Expectation {
            robot: Some(robot.name.clone()),
            joints: Some(ArmLayout::of(&robot).joints()),
        },
    )
    .with_context(|| format!("loading model {}", job.model.display()))?;
    let config = host::eval::EvalConfig {
        robot,
        task,
        variant: job.variant.clone(),
        planner,
        sampling: job.sampling.clone(),
        hold: job.hold,
        trials: job.trials,
        seed: job.seed,
        ideal_current_loop: job.ideal_current_loop,
        record: job.record.clone(),
    };
    let bar = if job.bar {
        ProgressBar::new(job.trials as u64)
    } else {
        ProgressBar::hidden()
    };
    bar.set_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} trials  {msg}  {elapsed_precise}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar.set_message(format!("{} / {}", config.task.name, planner.name()));
    let mut wins = 0;
    let (report, trace) = host::eval::evaluate(&config, &model, |r| {
        wins += usize::from(r.success);
        bar.set_message(format!(
            "{} / {}: {wins} successes; last {}",
            config.task.name,
            planner.name(),
            r.outcome
        ));
        bar.inc(1);
    })
    .await
    .with_context(|| {
        format!(
            "evaluating {} on {}",
            job.model.display(),
            task_path.display()
        )
    })?;
    bar.finish_and_clear();
    let out = out.unwrap_or_else(|| {
        job.model
            .join(format!("eval-{}-{}.json", report.task, report.planner))
    });
    let json = serde_json::to_vec_pretty(&report).context("eval report as JSON")?;
    learn::model::store::write_atomic(&out, &json)
        .with_context(|| format!("writing eval report {}", out.display()))?;
    println!(
        "{} / {} ({}): {}/{} successes ({:.0} %, Wilson 95 % {:.0}–{:.0} %); report {}",
        report.task,
        report.planner,
        report.variant.as_deref().unwrap_or("demonstration objects"),
        report.successes,
        report.trials,
        100.0 * report.rate,
        100.0 * report.wilson95.0,
        100.0 * report.wilson95.1,
        out.display()
    );
    Ok((report, trace))
}
