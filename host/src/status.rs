//! `hpm status`: each board's mode, fault, limit flags, link statistics and loop timing,
//! measured over a short window of streaming. It only observes (its links are opened with
//! [`crate::pair::LinkOptions::leave_as_found`]): a board found Stopped gets commands that
//! hold its own state (it stays Stopped, nothing moves); a board found in any other mode (a
//! latched Timeout or Fault, or energised by another host) is left exactly as found, since
//! the link sends it no Stop, no configuration and no command ([`crate::link::board`]), so
//! the mode and fault shown are what the board was in. Only a board that reconnects during
//! the window is Stopped (and the table says what it was found in).

use crate::error::HostError;
use crate::link::{ArmSide, Found, LinkSummary};
use crate::pair::{CycleSummary, PairLinks};
use protocol::{Fault, LimitFlags, LoopTiming, Mode};
use std::fmt::Write;
use std::time::{Duration, Instant};

/// One board's line of the status table.
#[derive(Debug, Clone, PartialEq)]
pub struct BoardReport {
    /// Arm.
    pub arm: ArmSide,
    /// Board id.
    pub board: u8,
    /// Firmware version.
    pub firmware: [u8; 3],
    /// Servo rate, Hz.
    pub servo_hz: u32,
    /// Mode.
    pub mode: Option<Mode>,
    /// Latched fault.
    pub fault: Fault,
    /// Limit flags seen during the window (OR).
    pub limits: LimitFlags,
    /// Link statistics.
    pub link: LinkSummary,
    /// Loop timing from the board's Diagnostics (cycles; 0 without a cycle counter).
    pub timing: Option<LoopTiming>,
    /// Cycles the board missed.
    pub missed_cycles: u64,
    /// Mode and fault in its first telemetry, before anything but Hello was sent.
    pub found: Option<Found>,
    /// Left as found (not Stopped, not configured).
    pub left_as_found: bool,
}

/// The whole status.
#[derive(Debug, Clone, PartialEq)]
pub struct StatusReport {
    /// Per board.
    pub boards: Vec<BoardReport>,
    /// Host cycle timing over the window.
    pub cycles: CycleSummary,
}

/// Streams for `window` without arming and collects the report.
pub async fn collect(links: &mut PairLinks, window: Duration) -> Result<StatusReport, HostError> {
    let end = Instant::now() + window;
    let mut limits = vec![0u16; links.boards().len()];
    links.reset_timing();
    while Instant::now() < end {
        links.next_cycle().await?;
        for (i, s) in links.boards().iter().enumerate() {
            limits[i] |= s.telemetry.as_ref().map_or(0, |t| t.limits.0);
        }
        for arm in [ArmSide::Leader, ArmSide::Follower] {
            let st = links.state(arm);
            let hold: Vec<protocol::JointCommand> = st
                .theta
                .iter()
                .map(|&position| protocol::JointCommand {
                    position,
                    ..Default::default()
                })
                .collect();
            links.send(arm, &hold);
        }
        links.finish_cycle();
    }
    let summaries = links.link_summaries();
    let boards = links
        .boards()
        .iter()
        .enumerate()
        .map(|(i, s)| BoardReport {
            arm: s.arm,
            board: s.board,
            firmware: s.info.map_or([0; 3], |h| h.firmware_version),
            servo_hz: s.info.map_or(0, |h| h.servo_hz),
            mode: s.mode(),
            fault: s.telemetry.as_ref().map_or(Fault::NONE, |t| t.fault),
            limits: LimitFlags(limits[i]),
            link: summaries
                .iter()
                .find(|(a, b, _)| *a == s.arm && *b == s.board)
                .map(|x| x.2)
                .unwrap_or_default(),
            timing: s.diagnostics.map(|d| d.timing),
            missed_cycles: s.missed_cycles,
            found: s.found,
            left_as_found: s.left_as_found,
        })
        .collect();
    Ok(StatusReport {
        boards,
        cycles: links.cycle_summary(),
    })
}

fn flags(l: LimitFlags) -> String {
    let names = [
        (LimitFlags::TORQUE, "torque"),
        (LimitFlags::VOLTAGE, "voltage"),
        (LimitFlags::POSITION_COMMAND, "position"),
        (LimitFlags::TIMEOUT_TORQUE, "timeout-torque"),
        (LimitFlags::GAIN_RAMP, "gain-ramp"),
    ];
    let set: Vec<&str> = names
        .iter()
        .filter(|(b, _)| l.contains(*b))
        .map(|(_, n)| *n)
        .collect();
    if set.is_empty() {
        "-".into()
    } else {
        set.join(",")
    }
}

impl StatusReport {
    /// The report as a text table.
    pub fn to_table(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "{:<9} {:>2} {:>7} {:>5} {:<18} {:<16} {:<10} {:>7} {:>7} {:>9} {:>9} {:>4} {:>4} {:>9}",
            "arm", "id", "fw", "Hz", "mode", "fault", "limits", "unechoed", "tlm-loss", "rtt-p50", "rtt-p99", "crc", "rec", "servo-cyc"
        );
        for b in &self.boards {
            let fault = if b.fault.code == protocol::FaultCode::None {
                "-".to_string()
            } else {
                format!("{:?}@{}", b.fault.code, b.fault.joint)
            };
            let _ = writeln!(
                s,
                "{:<9} {:>2} {:>7} {:>5} {:<18} {:<16} {:<10} {:>7.2}% {:>7.2}% {:>6.0} µs {:>6.0} µs {:>4} {:>4} {:>9}",
                b.arm.name(),
                b.board,
                format!("{}.{}.{}", b.firmware[0], b.firmware[1], b.firmware[2]),
                b.servo_hz,
                b.mode.map_or("-".into(), |m| format!("{m:?}")),
                fault,
                flags(b.limits),
                100.0 * b.link.command_loss,
                100.0 * b.link.telemetry_loss,
                b.link.round_trip.p50,
                b.link.round_trip.p99,
                b.link.host_crc_rejects + b.link.board_crc_rejects,
                b.link.reconnects,
                b.timing.map_or("-".into(), |t| format!("{}/{}", t.servo_cycles_last, t.servo_cycles_max)),
            );
        }
        let c = &self.cycles;
        let _ = writeln!(
            s,
            "host cycle: {} cycles, lateness {}, {} late, {} incomplete",
            c.cycles, c.lateness, c.late, c.incomplete
        );
        for b in &self.boards {
            let Some(found) = b.found.filter(|f| f.mode != Mode::Stopped) else {
                continue;
            };
            let what = if b.left_as_found {
                "left as found; the next session that arms it sends Stop first"
            } else {
                "Stopped by this session (it reconnected)"
            };
            let _ = writeln!(
                s,
                "{} board {}: found in {found}, {what}",
                b.arm.name(),
                b.board
            );
        }
        s
    }
}
