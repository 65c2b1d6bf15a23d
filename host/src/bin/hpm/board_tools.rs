//! `hpm calibrate`, `hpm home` and `hpm config get|set`: one board, one session, request and
//! answer.

use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
use host::calibration::{
    all_done, apply_edit, failure_text, homing_line, result_table, settings_table, step_line,
    SettingsEdit,
};
use host::link::{ArmSide, BoardSession, BoxIo, Connector};
use host::setup::{board_ports, connectors, link_baud, parse_port_list, Placement};
use host::wiring::RigArgs;
use host::wiring::{load_robot, locate, RigSlot};
use protocol::{CalibrationStatus, HomingStatus, SettingsOutcome};
use std::time::Duration;

/// Which board of the robot file.
#[derive(Args, Clone, Debug)]
pub(crate) struct BoardArgs {
    #[command(flatten)]
    pub(crate) rig: RigArgs,
    /// Board id (from the robot file's joint → board mapping).
    #[arg(long)]
    pub(crate) board: u8,
    /// Which arm the board is on.
    #[arg(long, default_value = "follower", value_parser = ["leader", "follower"])]
    pub(crate) arm: String,
    /// The board's port (serial device, pty or `tcp:HOST:PORT`), instead of the robot
    /// file's or the --leader-ports/--follower-ports lists: for bringing up one board.
    #[arg(long, conflicts_with_all = ["rig", "ptys"])]
    pub(crate) port: Option<String>,
    /// Task file for the in-process rig (only the scene; no operator runs).
    #[arg(long, default_value = "tasks/pick-place-right-to-left.toml")]
    pub(crate) task: std::path::PathBuf,
}

/// `hpm config` subcommands.
#[derive(Subcommand, Clone, Debug)]
pub(crate) enum ConfigCmd {
    /// Prints the board's stored settings and what it found in its store at boot.
    Get(BoardArgs),
    /// Changes the board's stored settings (read, edit, write back); id, baud and encoder
    /// take effect at the board's next boot.
    Set {
        #[command(flatten)]
        board: BoardArgs,
        /// New board id (0..=254).
        #[arg(long)]
        id: Option<u8>,
        /// New link baud rate to store, bit/s (used from the board's next boot; keep the robot
        /// file's `[link] baud` in step). `--baud` is the rate the port is opened at now.
        #[arg(long)]
        new_baud: Option<u32>,
        /// Joint the joint settings apply to (default: every joint of the board).
        #[arg(long)]
        joint: Option<usize>,
        /// Encoder counts per mechanical revolution (x4 quadrature counts).
        #[arg(long)]
        encoder_counts: Option<u32>,
        /// Encoder direction, 1 or -1.
        #[arg(long, allow_negative_numbers = true)]
        encoder_direction: Option<i8>,
        /// Forget the stored calibration (the Configure's motor values are used again).
        #[arg(long)]
        clear_calibration: bool,
    },
}

fn side(arm: &str) -> ArmSide {
    if arm == "leader" {
        ArmSide::Leader
    } else {
        ArmSide::Follower
    }
}

/// A handshaken session with the one board, and the rig it is on (kept alive).
struct OneBoard {
    session: BoardSession<BoxIo>,
    config: protocol::BoardConfig,
    robot: robot::Robot,
    _rig: RigSlot,
}

async fn open(args: &BoardArgs) -> Result<OneBoard> {
    let robot_path = locate(&args.rig.robot);
    let robot = load_robot(&robot_path)?;
    let arm = side(&args.arm);
    let leader = args.rig.leader_ports.as_deref().map(parse_port_list);
    let follower = args.rig.follower_ports.as_deref().map(parse_port_list);
    // --port: the file's configuration for the board, on the given port.
    let placement = if args.rig.rig || args.rig.ptys || args.port.is_some() {
        Placement::Rig
    } else {
        Placement::Ports {
            leader: leader.as_deref(),
            follower: follower.as_deref(),
        }
    };
    let ports: Vec<_> = board_ports(&robot, &[arm], placement)?
        .into_iter()
        .filter(|p| p.board == args.board)
        .collect();
    if ports.is_empty() {
        let ids: Vec<String> = robot.boards().iter().map(|b| b.id.to_string()).collect();
        bail!(
            "--board {}: {} has no such board (ids {})",
            args.board,
            robot_path.display(),
            ids.join(",")
        );
    }
    let mut ports = ports;
    if let Some(port) = &args.port {
        for p in ports.iter_mut() {
            p.port = port.clone();
        }
    }
    #[cfg(feature = "rig")]
    let rig = if ports.iter().any(|p| p.is_rig()) {
        // Real time, no operator, arms not held: the calibration must be free to turn the
        // rotor, as on a bench.
        let options = host::rig::RigOptions {
            seed: args.rig.seed,
            ideal_current_loop: args.rig.ideal_current_loop,
            hold_until_armed: false,
            operator: false,
            ..Default::default()
        };
        let task = locate(&args.task);
        let rig = hil_mock::rig::Rig::load(&robot_path, &task, options)
            .and_then(|r| host::rig::InProcessRig::from_rig(r, args.rig.ptys))
            .with_context(|| format!("starting the in-process rig ({})", task.display()))?;
        Some(rig)
    } else {
        None
    };
    #[cfg(feature = "rig")]
    let mut rig = RigSlot::new(rig);
    #[cfg(not(feature = "rig"))]
    let mut rig = RigSlot::none();
    let mut conns = connectors(ports, link_baud(&robot, args.rig.baud), |arm, board| {
        rig.take(arm, board)
    })?;
    let (_, id, config, mut connector): (_, u8, _, Connector) = conns.remove(0);
    let what = connector.describe();
    let io = connector
        .connect(Duration::from_secs(5))
        .await
        .with_context(|| format!("opening {what}"))?;
    let session = BoardSession::connect(io, id, Duration::from_secs(2))
        .await
        .with_context(|| format!("handshake with board {id} on {what}"))?;
    Ok(OneBoard {
        session,
        config,
        robot,
        _rig: rig,
    })
}

/// `hpm calibrate`: Configure from the robot file, Calibrate, progress, result table; Ctrl-C
/// aborts the calibration on the board.
pub(crate) async fn calibrate(args: BoardArgs, current: f32, limit_s: f64) -> Result<()> {
    let mut b = open(&args).await?;
    println!(
        "board {}: {}",
        args.board,
        host::calibration::load_text(&b.session.info().settings)
    );
    stop_and_configure(&mut b, &args).await?;
    let cancel = ctrl_c("aborting the calibration");
    let reports = b
        .session
        .calibrate(current, Duration::from_secs_f64(limit_s), cancel, |r| {
            if let CalibrationStatus::Running(step) = r.status {
                println!("{}", step_line(r.joint, step));
            }
        })
        .await
        .with_context(|| format!("calibrating board {}", args.board))?;
    print!("{}", result_table(args.board, &reports));
    if !all_done(&reports) {
        let why: Vec<String> = reports
            .iter()
            .filter_map(|r| match &r.status {
                CalibrationStatus::Failed(f) => {
                    Some(format!("joint {}: {}", r.joint, failure_text(f)))
                }
                CalibrationStatus::Aborted => Some("aborted".into()),
                _ => None,
            })
            .collect();
        bail!(
            "board {}: calibration did not complete ({})",
            args.board,
            why.join("; ")
        );
    }
    println!(
        "stored on board {}; it is used from the next Configure (`hpm config get` shows it)",
        args.board
    );
    Ok(())
}

/// Completes at Ctrl-C, saying it is `doing` (never, where no Ctrl-C can be caught).
async fn ctrl_c(doing: &str) {
    if tokio::signal::ctrl_c().await.is_ok() {
        eprintln!("Ctrl-C: {doing}");
    } else {
        std::future::pending::<()>().await
    }
}

/// Stop, then Configure from the robot file (what every host session does first).
async fn stop_and_configure(b: &mut OneBoard, args: &BoardArgs) -> Result<()> {
    b.session.stop().await.context("Stop")?;
    let config = b.config.clone();
    b.session.configure(&config).await.with_context(|| {
        format!(
            "configuring board {} from {}",
            args.board,
            args.rig.robot.display()
        )
    })
}

/// `hpm home`: Configure from the robot file, then each joint of the board with a `homing`
/// section (or only `--joint`) searches its hard stop in turn; prints each result and the
/// joint's reading afterwards. Ctrl-C aborts the search (Stop). The board is Stopped after.
pub(crate) async fn home(args: BoardArgs, joint: Option<String>, limit_s: f64) -> Result<()> {
    let mut b = open(&args).await?;
    let file = args.rig.robot.display().to_string();
    let robot = &b.robot;
    let on_board: Vec<usize> = robot
        .boards()
        .into_iter()
        .filter(|x| x.id == args.board)
        .flat_map(|x| x.joints)
        .collect();
    let listed = || {
        let names: Vec<String> = on_board
            .iter()
            .map(|&i| format!("joints[{i}] ({})", robot.joints[i].name))
            .collect();
        names.join(", ")
    };
    if let Some(n) = &joint {
        if !on_board.iter().any(|&i| &robot.joints[i].name == n) {
            bail!(
                "--joint {n}: board {} of {file} drives {}",
                args.board,
                listed()
            );
        }
    }
    let requests: Vec<_> = robot
        .homing_requests()
        .into_iter()
        .filter(|h| h.board == args.board)
        .filter(|h| {
            joint
                .as_ref()
                .is_none_or(|n| &robot.joints[h.joint].name == n)
        })
        .collect();
    if requests.is_empty() {
        bail!(
            "{file}: no joint of board {} has a `homing` section ({} need one: \
             homing = {{ direction, velocity, torque, stop_position }}, see docs/flashing.md)",
            args.board,
            listed()
        );
    }
    stop_and_configure(&mut b, &args).await?;
    let mut failed = Vec::new();
    for h in requests {
        let name = b.robot.joints[h.joint].name.clone();
        let s = h.request.search;
        println!(
            "{name}: searching its stop towards {:+} at {} rad/s with at most {} N·m (stop at {} rad, travel ≤ {:.2} rad)",
            s.direction, s.velocity, s.torque, s.stop_position, s.travel_max
        );
        let cancel = ctrl_c("stopping the search");
        let reports = b
            .session
            .home(&h.request, Duration::from_secs_f64(limit_s), cancel, |_| {})
            .await
            .with_context(|| format!("homing {name} on board {}", args.board))?;
        let last = reports.last().map(|r| r.status);
        let gear = f64::from(
            b.config.joints[usize::from(h.request.joint)]
                .motor
                .gear_ratio,
        );
        if let Some(status) = last {
            println!("{name}: {}", homing_line(&status, gear));
        }
        if !matches!(last, Some(HomingStatus::Done(_))) {
            failed.push(name.clone());
            if matches!(last, Some(HomingStatus::Aborted)) {
                break;
            }
            continue;
        }
        // The tick that reported Done still measured with the old count: skip a few.
        let mut reading = None;
        for _ in 0..5 {
            let t = b
                .session
                .next_telemetry(Duration::from_millis(500))
                .await
                .with_context(|| format!("reading {name} after homing"))?;
            reading = t.and_then(|t| t.joints.get(usize::from(h.request.joint)).copied());
        }
        match reading {
            Some(j) => println!("{name}: now reads {:+.4} rad", j.position),
            None => bail!("board {}: no telemetry after homing {name}", args.board),
        }
    }
    if !failed.is_empty() {
        bail!(
            "board {}: homing did not complete for {}",
            args.board,
            failed.join(", ")
        );
    }
    println!(
        "board {} homed; the correction holds until the board is powered off (a Configure keeps it)",
        args.board
    );
    Ok(())
}

/// `hpm config get|set`.
pub(crate) async fn config(cmd: ConfigCmd) -> Result<()> {
    match cmd {
        ConfigCmd::Get(args) => {
            let mut b = open(&args).await?;
            let report = b.session.get_settings().await.context("GetSettings")?;
            print!("{}", settings_table(&report));
            Ok(())
        }
        ConfigCmd::Set {
            board,
            id,
            new_baud,
            joint,
            encoder_counts,
            encoder_direction,
            clear_calibration,
        } => {
            let edit = SettingsEdit {
                board_id: id,
                baud: new_baud,
                joint,
                encoder_counts,
                encoder_direction,
                clear_calibration,
            };
            let mut b = open(&board).await?;
            let current = b.session.get_settings().await.context("GetSettings")?;
            let new = apply_edit(&current.settings, &edit).map_err(anyhow::Error::msg)?;
            let report = b.session.set_settings(&new).await.context("SetSettings")?;
            print!("{}", settings_table(&report));
            match report.outcome {
                SettingsOutcome::Written => Ok(()),
                SettingsOutcome::Rejected(r) => bail!(
                    "board {} rejected the settings: {}",
                    board.board,
                    host::calibration::rejection_text(&r)
                ),
                SettingsOutcome::StoreFailed => {
                    bail!("board {}: its settings store failed to write", board.board)
                }
                SettingsOutcome::Read => {
                    bail!("board {}: answered SetSettings with a read", board.board)
                }
            }
        }
    }
}
