//! `hpm calibrate` and `hpm config get|set`: one board, one session, request and answer.

use crate::wiring::{load_robot, locate};
use crate::RigArgs;
use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
use host::calibration::{
    all_done, apply_edit, failure_text, result_table, settings_table, step_line, SettingsEdit,
};
use host::link::{ArmSide, BoardSession, BoxIo, Connector};
use host::setup::{board_ports, connectors, link_baud, parse_port_list, Placement};
use protocol::{CalibrationStatus, SettingsOutcome};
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
    #[cfg(feature = "rig")]
    _rig: Option<host::rig::InProcessRig>,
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
    let mut rig = if ports.iter().any(|p| p.is_rig()) {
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
    let mut conns = connectors(ports, link_baud(&robot, args.rig.baud), |arm, board| {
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
            Err("this hpm was built without the `rig` feature".to_string())
        }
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
        #[cfg(feature = "rig")]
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
    b.session
        .stop()
        .await
        .context("Stop before the calibration")?;
    let config = b.config.clone();
    b.session.configure(&config).await.with_context(|| {
        format!(
            "configuring board {} from {}",
            args.board,
            args.rig.robot.display()
        )
    })?;
    let cancel = async {
        if tokio::signal::ctrl_c().await.is_ok() {
            eprintln!("Ctrl-C: aborting the calibration");
        } else {
            std::future::pending::<()>().await
        }
    };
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
