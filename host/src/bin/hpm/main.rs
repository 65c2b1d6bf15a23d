//! `hpm`: the HPM host command line.
//!
//! The boards are where the robot file's ports say (a joint's `port`, else `[link] port`),
//! or where `--leader-ports` / `--follower-ports` put them: real boards, rig ptys
//! (`hil-mock` prints them) or `tcp:HOST:PORT` (QEMU). The in-process emulated rig is an
//! explicit choice: `--rig` (or `--ptys`), or port `rig` in the file; a board with no port
//! is an error naming the file's field. `hpm demo` and `hpm eval` always run on the rig.

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use host::wire;
use host::wiring::RigArgs;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};

mod board_tools;
#[cfg(feature = "rig")]
mod demo;
#[cfg(feature = "rig")]
mod eval;
mod hold;
mod joint_tools;
mod ports;
mod primitives;
mod record;
mod run_model;
mod status;
mod teleop;
mod train;

#[cfg(feature = "rig")]
use eval::eval;
use record::record_live;
use status::{bench, status};
use teleop::teleop;
use train::train;

/// HPM: bilateral teleoperation, demonstration learning and hierarchical proportion models.
#[derive(Parser)]
#[command(version, about)]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Print the link protocol's identity and frame budget.
    Protocol {
        /// Robot description file (its `[link] baud` is the default `--baud`).
        #[arg(long, default_value = "robots/crane-x7.toml")]
        robot: PathBuf,
        /// Joints per board to size frames for.
        #[arg(long, default_value_t = 7, value_parser = host::setup::count)]
        joints: usize,
        /// Servo / stream rate, Hz.
        #[arg(long, default_value_t = 1000.0, value_parser = host::setup::positive_number)]
        rate_hz: f64,
        /// UART baud rate, bit/s (default: the robot file's `[link] baud`).
        #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
        baud: Option<u32>,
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
    /// Both arms hold their pose (PositionHold with gravity compensation) until Enter or
    /// Ctrl-C, or for --duration; then Stop, and how far each arm drifted
    Hold {
        #[command(flatten)]
        rig: RigArgs,
        /// Task file (rig only: the scene).
        #[arg(long, default_value = "tasks/pick-place-right-to-left.toml")]
        task: PathBuf,
        /// Hold this many seconds of the boards' clock, then Stop (default: until Enter or
        /// Ctrl-C).
        #[arg(long, value_parser = host::setup::positive_seconds)]
        duration: Option<f64>,
    },
    /// Moves one joint by a small angle at a safe speed (its arm's boards in follower mode
    /// tracking the move, every other joint holding), within the robot file's limits
    Jog {
        #[command(flatten)]
        joint: joint_tools::JointArgs,
        /// How far, rad (signed; at most 0.5 either way).
        #[arg(long, allow_negative_numbers = true)]
        by: f64,
        /// Speed, rad/s (at most 0.5 and the joint's velocity_max).
        #[arg(long, default_value_t = 0.1)]
        speed: f64,
    },
    /// Applies a small torque to one joint for a moment (its arm in Torque mode on gravity
    /// compensation, the other arm holding) and says whether it turned the torque's way
    TorqueTest {
        #[command(flatten)]
        joint: joint_tools::JointArgs,
        /// Torque added to its gravity compensation, N·m (signed; at most its torque_max).
        #[arg(long, allow_negative_numbers = true)]
        torque: f64,
        /// For how long, s (at most 1).
        #[arg(long, default_value_t = 0.2)]
        duration: f64,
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
        #[command(flatten)]
        training: train::TrainingArgs,
        /// Target task (task name as recorded): its episodes train the upper layers and the
        /// baseline; default: every episode serves every role.
        #[arg(long)]
        target_task: Option<String>,
        /// Primitive tasks, comma-separated (default: every task but the target).
        #[arg(long, conflicts_with = "primitives")]
        primitive_tasks: Option<String>,
        /// Primitive library (`hpm primitives train`) to build the model on: only the task's
        /// networks are trained, and the model records the library's hash. Default: the model
        /// gets a library of its own, trained first into `<out>/primitives`.
        #[arg(long)]
        primitives: Option<PathBuf>,
    },
    /// Primitive libraries: the lower-layer primitives and the L-to-F network of a robot,
    /// trained once and shared by every task model; add or remove primitives without
    /// retraining the models built on them.
    Primitives {
        #[command(subcommand)]
        cmd: primitives::PrimitivesCmd,
    },
    /// Closed-loop trials of a trained model on the emulated rig (lockstep), with the task's
    /// execution objects; prints the success rate and writes a JSON report.
    #[cfg(feature = "rig")]
    Eval(eval::EvalArgs),
    /// The paper's experiment end to end on the emulated rig: record the demonstrations,
    /// train every model, evaluate the four planners on the two validation tasks, report.
    #[cfg(feature = "rig")]
    Demo(demo::DemoArgs),
    /// A trained model drives the follower: the planner's predicted leader state streamed
    /// to the follower boards as their bilateral reference, until the task's duration (rig)
    /// or Ctrl-C.
    Run(run_model::RunArgs),
    /// Calibrates one board over its link: Configure from the robot file, then current-sense
    /// offsets, phase resistance, encoder direction and offset, phase inductance; prints each
    /// step and the result table and stores the result on the board. Ctrl-C aborts it (power
    /// stage off).
    Calibrate {
        #[command(flatten)]
        board: board_tools::BoardArgs,
        /// Test current through the windings, A (at most the joint's current_max).
        #[arg(long, default_value_t = 2.0)]
        current: f32,
        /// Give up (and abort) after this long, s.
        #[arg(long, default_value_t = 20.0, value_parser = host::setup::positive_seconds)]
        timeout: f64,
    },
    /// Finds the angle behind the gear of each joint of one board that has a `homing`
    /// section in the robot file: the joint moves slowly to its hard stop with little torque,
    /// and the board corrects its motor turn count (kept until power-off); prints each result
    /// and the joint's reading. Ctrl-C stops the search.
    Home {
        #[command(flatten)]
        board: board_tools::BoardArgs,
        /// Only this joint (its name in the robot file).
        #[arg(long)]
        joint: Option<String>,
        /// Give up on a joint (and Stop) after this long, s.
        #[arg(long, default_value_t = 60.0, value_parser = host::setup::positive_seconds)]
        timeout: f64,
    },
    /// Lists the serial ports (or probes the ports given) and asks each who is on it: board
    /// id, joints, firmware version, protocol and schema hash, and whether this host can talk
    /// to it
    Ports {
        /// Ports to probe (serial devices, ptys, `tcp:HOST:PORT`); default: every serial port
        /// the system lists.
        ports: Vec<String>,
        /// Robot file (its `[link] baud` is the default rate).
        #[arg(long, default_value = "robots/crane-x7.toml")]
        robot: PathBuf,
        /// Serial baud rate, bit/s (default: the robot file's `[link] baud`).
        #[arg(long)]
        baud: Option<u32>,
        /// How long each port gets to answer, s.
        #[arg(long, default_value_t = 1.0, value_parser = host::setup::positive_seconds)]
        timeout: f64,
    },
    /// Reads or changes one board's stored settings (id, baud, encoder, calibration).
    Config {
        #[command(subcommand)]
        cmd: board_tools::ConfigCmd,
    },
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
        robot,
        joints,
        rate_hz,
        baud,
    } = &cli.command
    {
        return protocol_info(robot, *joints, *rate_hz, *baud);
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
            Cmd::Hold {
                rig,
                task,
                duration,
            } => hold::hold(rig, task, duration).await,
            Cmd::Jog { joint, by, speed } => joint_tools::jog(joint, by, speed).await,
            Cmd::TorqueTest {
                joint,
                torque,
                duration,
            } => joint_tools::torque_test(joint, torque, duration).await,
            Cmd::Calibrate {
                board,
                current,
                timeout,
            } => board_tools::calibrate(board, current, timeout).await,
            Cmd::Home {
                board,
                joint,
                timeout,
            } => board_tools::home(board, joint, timeout).await,
            Cmd::Config { cmd } => board_tools::config(cmd).await,
            Cmd::Ports {
                ports,
                robot,
                baud,
                timeout,
            } => ports::ports(ports, &robot, baud, timeout).await,
            Cmd::Train {
                dataset,
                out,
                training,
                target_task,
                primitive_tasks,
                primitives,
            } => {
                let cfg = training.config(target_task, primitive_tasks.as_deref())?;
                train(cfg, dataset, primitives, out, learn::train::Progress::Bars)
                    .await
                    .map(|_| ())
            }
            Cmd::Primitives { cmd } => primitives::run(cmd).await,
            #[cfg(feature = "rig")]
            Cmd::Eval(args) => {
                let (job, out) = args.into_job()?;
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

fn protocol_info(robot: &Path, joints: usize, rate_hz: f64, baud: Option<u32>) -> Result<()> {
    // The robot file is read only for its default baud.
    let baud = match baud {
        Some(b) => b,
        None => host::wiring::load_robot(robot)?.link.baud,
    };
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
            100.0 * wire::line_use(len, period, f64::from(baud))
        );
    }
    Ok(())
}
