//! From the robot description to connectors: which board of which arm is reached where.
//!
//! Each board's port comes from the robot file (`{arm}` expanded per arm) or from a
//! `--leader-ports` / `--follower-ports` override (one port per board, in board-id order).
//! The port `rig` means the in-process emulated rig; `tcp:HOST:PORT` a TCP socket; anything
//! else a serial device.

use crate::link::{ArmSide, Connector};
use protocol::BoardConfig;
use robot::Robot;

/// The baud rate serial devices are opened at, bit/s: `flag` (`hpm --baud`) if given, else
/// the robot file's `[link] baud` ([`robot::LinkSettings`], which defaults to the boards'
/// rate). Ptys, TCP and the in-process rig ignore it.
pub fn link_baud(robot: &Robot, flag: Option<u32>) -> u32 {
    flag.unwrap_or(robot.link.baud)
}

/// Why the boards could not be mapped to ports.
#[derive(Debug, thiserror::Error)]
pub enum SetupError {
    /// An override list has the wrong length.
    #[error(
        "--{arm}-ports: {given} ports given, but {file} describes {boards} boards (ids {ids})"
    )]
    PortCount {
        /// Which arm.
        arm: ArmSide,
        /// Ports given.
        given: usize,
        /// Boards in the robot file.
        boards: usize,
        /// Robot file.
        file: String,
        /// Board ids.
        ids: String,
    },
    /// Some board is on the in-process rig, but this build or this run has none.
    #[error("{arm} board {board} is on port \"rig\" but no in-process rig is available ({why}); give --{arm}-ports")]
    NoRig {
        /// Which arm.
        arm: ArmSide,
        /// Board id.
        board: u8,
        /// Why there is no rig.
        why: String,
    },
}

/// One board to link: arm, id, its configuration, and its port ("rig" or a device).
#[derive(Debug, Clone, PartialEq)]
pub struct BoardPort {
    /// Which arm.
    pub arm: ArmSide,
    /// Board id.
    pub board: u8,
    /// What it is sent after the handshake.
    pub config: BoardConfig,
    /// Port name after overrides and `{arm}` expansion.
    pub port: String,
}

impl BoardPort {
    /// Whether the board is on the in-process rig.
    pub fn is_rig(&self) -> bool {
        self.port == robot::RIG_PORT
    }
}

/// Every board of `arms`, with its port.
pub fn board_ports(
    robot: &Robot,
    arms: &[ArmSide],
    leader_ports: Option<&[String]>,
    follower_ports: Option<&[String]>,
) -> Result<Vec<BoardPort>, SetupError> {
    let boards = robot.boards();
    let configs = robot.board_configs();
    let mut out = Vec::new();
    for &arm in arms {
        let overrides = match arm {
            ArmSide::Leader => leader_ports,
            ArmSide::Follower => follower_ports,
        };
        if let Some(list) = overrides {
            if list.len() != boards.len() {
                return Err(SetupError::PortCount {
                    arm,
                    given: list.len(),
                    boards: boards.len(),
                    file: robot.source.clone(),
                    ids: boards
                        .iter()
                        .map(|b| b.id.to_string())
                        .collect::<Vec<_>>()
                        .join(","),
                });
            }
        }
        for (i, b) in boards.iter().enumerate() {
            let port = match overrides {
                Some(list) => list[i].clone(),
                None => b.port_for(arm.name()),
            };
            let config = configs
                .iter()
                .find(|(id, _)| *id == b.id)
                .map(|(_, c)| c.clone())
                .unwrap_or_else(|| configs[0].1.clone());
            out.push(BoardPort {
                arm,
                board: b.id,
                config,
                port,
            });
        }
    }
    Ok(out)
}

/// Connectors for every board; serial devices are opened at `baud`, bit/s (see
/// [`link_baud`]); `rig` is asked for the boards on the in-process rig.
pub fn connectors(
    ports: Vec<BoardPort>,
    baud: u32,
    mut rig: impl FnMut(ArmSide, u8) -> Result<Connector, String>,
) -> Result<Vec<(ArmSide, u8, BoardConfig, Connector)>, SetupError> {
    ports
        .into_iter()
        .map(|p| {
            let c = if p.is_rig() {
                rig(p.arm, p.board).map_err(|why| SetupError::NoRig {
                    arm: p.arm,
                    board: p.board,
                    why,
                })?
            } else {
                Connector::from_port(&p.port, baud)
            };
            Ok((p.arm, p.board, p.config, c))
        })
        .collect()
}

/// Splits a comma-separated port list.
pub fn parse_port_list(s: &str) -> Vec<String> {
    s.split(',')
        .map(|p| p.trim().to_string())
        .filter(|p| !p.is_empty())
        .collect()
}

/// Parses a numeric flag that must be a finite number above zero (a rate in Hz, a duration
/// in s): a negative, zero, NaN, infinite or non-numeric value is refused, naming the value
/// (clap adds the flag).
pub fn positive_number(text: &str) -> Result<f64, String> {
    let value: f64 = text
        .trim()
        .parse()
        .map_err(|_| format!("{text:?} is not a number"))?;
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(format!("{value}: must be a finite number above 0"))
    }
}

/// Parses a count flag (episodes, trials, demonstrations, joints): a whole number of at
/// least 1, so a run that would do nothing, or divide by nothing, is refused up front.
pub fn count(text: &str) -> Result<usize, String> {
    match text.trim().parse::<usize>() {
        Ok(n) if n >= 1 => Ok(n),
        _ => Err(format!("{text:?}: must be a whole number of at least 1")),
    }
}

/// Parses a duration flag in seconds: a finite number above zero, at most a year
/// (`Duration::from_secs_f64` panics on a negative or NaN value), so a bad value is refused
/// before anything connects or moves.
pub fn positive_seconds(text: &str) -> Result<f64, String> {
    let value = positive_number(text).map_err(|e| format!("{e} (seconds)"))?;
    if value <= 365.0 * 86_400.0 {
        Ok(value)
    } else {
        Err(format!("{value} s: at most a year of seconds"))
    }
}

/// `--planner`'s parser: one of the planners' names ([`learn::model::PlannerKind::name`]),
/// listed as the flag's choices in `--help`.
pub fn planner_parser() -> impl clap::builder::TypedValueParser<Value = learn::model::PlannerKind> {
    use clap::builder::TypedValueParser;
    use learn::model::PlannerKind;
    clap::builder::PossibleValuesParser::new(PlannerKind::ALL.map(PlannerKind::name))
        .try_map(|name| name.parse::<PlannerKind>())
}

/// `--preset`'s parser: one of the training presets' names
/// ([`learn::train::TrainConfig::PRESETS`]), listed in `--help`.
pub fn preset_parser() -> clap::builder::PossibleValuesParser {
    clap::builder::PossibleValuesParser::new(learn::train::TrainConfig::PRESETS)
}
