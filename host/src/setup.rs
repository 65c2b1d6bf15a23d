//! From the robot description to connectors: which board of which arm is reached where.
//!
//! Each board's port comes from the robot file (a joint's `port`, else `[link] port`;
//! `{arm}` expanded per arm) or from a `--leader-ports` / `--follower-ports` override (one
//! port per board, in board-id order); a board with neither is an error naming the file and
//! the field, never a silent emulator. `hpm --rig` ([`Placement::Rig`]) puts every board on
//! the in-process emulated rig. The port `rig` means that rig; `tcp:HOST:PORT` a TCP
//! socket; anything else a serial device.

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
    /// A board has no port (neither its joints' `port` nor `[link] port` in the robot file,
    /// nor an override) and the run is not on the emulated rig.
    #[error(
        "{file}: {field} is not set ({arm} board {board}; no [link] port either): name the \
         board's serial port there or with --{arm}-ports, or run on the emulated rig with \
         --rig (or port = \"rig\" in the robot file)"
    )]
    NoPort {
        /// Which arm.
        arm: ArmSide,
        /// Board id.
        board: u8,
        /// Robot file.
        file: String,
        /// The field that would give the port, e.g. `joints[0].port`.
        field: String,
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

/// Where the boards of a run are: every one on the in-process emulated rig, or each on its
/// port (the robot file's, or one of the overrides).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Placement<'a> {
    /// Every board on the in-process emulated rig (`hpm --rig`), whatever the file says.
    Rig,
    /// Each board on the port the overrides give (`--leader-ports` / `--follower-ports`,
    /// one per board in board-id order), else the robot file's; a board with neither is
    /// refused ([`SetupError::NoPort`]).
    Ports {
        /// Leader ports, if overridden.
        leader: Option<&'a [String]>,
        /// Follower ports, if overridden.
        follower: Option<&'a [String]>,
    },
}

impl Placement<'_> {
    /// The robot file's ports, no overrides.
    pub const FILE: Placement<'static> = Placement::Ports {
        leader: None,
        follower: None,
    };
}

/// Every board of `arms`, with its port as `placement` says.
pub fn board_ports(
    robot: &Robot,
    arms: &[ArmSide],
    placement: Placement<'_>,
) -> Result<Vec<BoardPort>, SetupError> {
    let boards = robot.boards();
    let configs = robot.board_configs();
    let mut out = Vec::new();
    for &arm in arms {
        let overrides = match placement {
            Placement::Rig => None,
            Placement::Ports { leader, follower } => match arm {
                ArmSide::Leader => leader,
                ArmSide::Follower => follower,
            },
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
            let port = match (placement, overrides) {
                (Placement::Rig, _) => robot::RIG_PORT.to_string(),
                (_, Some(list)) => list[i].clone(),
                (_, None) => b.port_for(arm.name()).ok_or_else(|| SetupError::NoPort {
                    arm,
                    board: b.id,
                    file: robot.source.clone(),
                    field: b.port_field(),
                })?,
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

#[cfg(test)]
mod tests {
    use super::*;

    fn shipped() -> Robot {
        Robot::load(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../robots/crane-x7.toml"
        ))
        .unwrap()
    }

    const BOTH: [ArmSide; 2] = [ArmSide::Leader, ArmSide::Follower];

    #[test]
    fn a_board_without_a_port_is_refused_naming_the_field_not_put_on_the_rig() {
        let robot = shipped();
        let e = board_ports(&robot, &BOTH, Placement::FILE).unwrap_err();
        let msg = e.to_string();
        println!("{msg}");
        assert!(
            matches!(&e, SetupError::NoPort { arm: ArmSide::Leader, board: 1, field, .. } if field == "joints[0].port"),
            "{e:?}"
        );
        assert!(
            msg.contains("crane-x7.toml: joints[0].port is not set"),
            "{msg}"
        );
        assert!(
            msg.contains("--leader-ports") && msg.contains("--rig"),
            "{msg}"
        );
        // Overriding one arm is not enough: the other arm's boards still have no port.
        let ports: Vec<String> = (1..=7).map(|i| format!("/dev/hpm-{i}")).collect();
        let e = board_ports(
            &robot,
            &BOTH,
            Placement::Ports {
                leader: Some(&ports),
                follower: None,
            },
        )
        .unwrap_err();
        assert!(
            matches!(
                e,
                SetupError::NoPort {
                    arm: ArmSide::Follower,
                    ..
                }
            ),
            "{e:?}"
        );
        let all = board_ports(
            &robot,
            &BOTH,
            Placement::Ports {
                leader: Some(&ports),
                follower: Some(&ports),
            },
        )
        .unwrap();
        assert!(all.iter().all(|p| !p.is_rig()) && all.len() == 14);
    }

    #[test]
    fn the_rig_is_chosen_by_placement_or_by_the_file() {
        let mut robot = shipped();
        let ports = board_ports(&robot, &BOTH, Placement::Rig).unwrap();
        assert_eq!(ports.len(), 14);
        assert!(ports.iter().all(BoardPort::is_rig));
        // A file that says so: `[link] port = "rig"`.
        robot.link.port = Some(robot::RIG_PORT.into());
        let ports = board_ports(&robot, &BOTH, Placement::FILE).unwrap();
        assert!(ports.iter().all(BoardPort::is_rig));
        // --rig wins over hardware ports in the file.
        robot.link.port = Some("/dev/ttyACM-{arm}".into());
        let ports = board_ports(&robot, &[ArmSide::Follower], Placement::FILE).unwrap();
        assert_eq!(ports[0].port, "/dev/ttyACM-follower");
        let ports = board_ports(&robot, &[ArmSide::Follower], Placement::Rig).unwrap();
        assert!(ports.iter().all(BoardPort::is_rig));
    }
}
