//! Calibration, homing and board settings on the host side: the lines and tables
//! `hpm calibrate`, `hpm home` and `hpm config get` print, and the edits `hpm config set`
//! applies to a board's settings.

use protocol::{
    BoardSettings, CalibrationFailure, CalibrationReport, CalibrationStatus, CalibrationStep,
    HomingFailure, HomingStatus, SettingsFault, SettingsLoad, SettingsOutcome, SettingsRejection,
    SettingsReport,
};
use std::fmt::Write as _;

/// One line for a calibration step as it starts.
pub fn step_line(joint: u8, step: CalibrationStep) -> String {
    let what = match step {
        CalibrationStep::CurrentOffsets => "current-sense offsets (power stage off)",
        CalibrationStep::Resistance => "phase resistance (rotor locked at electrical 0)",
        CalibrationStep::Encoder => "encoder direction and offset (one electrical turn)",
        CalibrationStep::Inductance => "phase inductance (voltage step on the d axis)",
        CalibrationStep::IndexSearch => "encoder index search (the field turns the rotor forward)",
    };
    format!("joint {joint}: {what}")
}

/// What a calibration failure means, in words, with its value.
pub fn failure_text(f: &CalibrationFailure) -> String {
    match f {
        CalibrationFailure::NotStopped => {
            "the board is not Stopped (or already calibrating): send Stop first".into()
        }
        CalibrationFailure::NotConfigured => {
            "the board has no accepted configuration (pole pairs, R, current_max)".into()
        }
        CalibrationFailure::BadCurrent => {
            "the test current must be > 0 and at most the joint's current_max".into()
        }
        CalibrationFailure::OffsetTooLarge(a) => {
            format!("a current-sense offset of {a:.3} A is implausible (sensing broken?)")
        }
        CalibrationFailure::NoCurrent(a) => {
            format!("only {a:.3} A flowed with the voltage applied (open winding, no bus?)")
        }
        CalibrationFailure::NoMotion => {
            "the rotor did not follow the field (blocked, or too little current)".into()
        }
        CalibrationFailure::PolePairMismatch(p) => {
            format!("the sweep implies {p:.2} pole pairs: check motor.pole_pairs")
        }
        CalibrationFailure::InductanceUnmeasurable => {
            "the current rose too fast to time at the loop rate".into()
        }
        CalibrationFailure::EncoderFailed => "the encoder failed during the calibration".into(),
        CalibrationFailure::Fault(code) => format!("stopped by a fault: {code:?}"),
        CalibrationFailure::StoreFailed => {
            "measured, but the board could not store the result".into()
        }
        CalibrationFailure::Unsupported => "this board cannot run the calibration".into(),
    }
}

/// The line for a homing search's end `status` on a joint with gear ratio `gear`.
pub fn homing_line(status: &HomingStatus, gear: f64) -> String {
    match status {
        HomingStatus::Searching => "searching".into(),
        HomingStatus::Done(r) => {
            let rad = std::f64::consts::TAU * f64::from(r.turn_correction) / gear;
            format!(
                "stop found: turn count corrected by {:+} motor turns ({rad:+.4} rad at the joint), \
                 stop {:+.4} rad from stop_position",
                r.turn_correction, r.stop_error
            )
        }
        HomingStatus::Failed(f) => format!("FAILED: {}", homing_failure_text(f)),
        HomingStatus::Aborted => "ABORTED by Stop (turn count unchanged)".into(),
    }
}

/// What a homing failure means, in words, with its value.
pub fn homing_failure_text(f: &HomingFailure) -> String {
    match f {
        HomingFailure::NotStopped => "the board is not Stopped: send Stop first".into(),
        HomingFailure::NotConfigured => "the board has no accepted configuration".into(),
        HomingFailure::BadRequest => {
            "the board refused the search (direction ±1; velocity, torque and travel_max > 0; \
             torque ≤ the joint's torque_max)"
                .into()
        }
        HomingFailure::NoStop => {
            "no stop within travel_max (wrong direction, or the torque too low to tell a stall)"
                .into()
        }
        HomingFailure::Ambiguous { turns, reading } => format!(
            "the stall read {reading:+.4} rad, {turns:.2} motor turns from any reading of \
             stop_position: measure stop_position again (if this joint's angle was right \
             before homing, stop_position = {reading:.4}), or the stop is not repeatable"
        ),
        HomingFailure::Fault(fault) => format!(
            "stopped by a fault: {:?} on joint {}",
            fault.code, fault.joint
        ),
    }
}

/// The result table of a finished calibration: one row per joint report that ended it.
pub fn result_table(board: u8, reports: &[CalibrationReport]) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "board {board}  joint  offsets a/b/c (A)          R (Ω)     L (mH)   encoder offset (rad)  dir"
    );
    for r in reports {
        let who = if r.joint == 255 {
            "board".to_string()
        } else {
            r.joint.to_string()
        };
        match &r.status {
            CalibrationStatus::Done(c) => {
                let _ = writeln!(
                    out,
                    "         {who:>5}  {:+.3} {:+.3} {:+.3}     {:8.4}  {:8.4}   {:20.4}  {:+}",
                    c.current_offsets[0],
                    c.current_offsets[1],
                    c.current_offsets[2],
                    c.resistance,
                    c.inductance * 1e3,
                    c.encoder_offset,
                    c.encoder_direction
                );
            }
            CalibrationStatus::Failed(f) => {
                let _ = writeln!(out, "         {who:>5}  FAILED: {}", failure_text(f));
            }
            CalibrationStatus::Aborted => {
                let _ = writeln!(out, "         {who:>5}  ABORTED (power stage off)");
            }
            CalibrationStatus::Running(_) => {}
        }
    }
    out
}

/// Whether every report that ended the calibration is a Done.
pub fn all_done(reports: &[CalibrationReport]) -> bool {
    let ended: Vec<_> = reports
        .iter()
        .filter(|r| !matches!(r.status, CalibrationStatus::Running(_)))
        .collect();
    !ended.is_empty()
        && ended
            .iter()
            .all(|r| matches!(r.status, CalibrationStatus::Done(_)))
}

/// What the board found in its store at boot, in words.
pub fn load_text(load: &SettingsLoad) -> String {
    match load {
        SettingsLoad::Stored => "stored settings in use".into(),
        SettingsLoad::NeverConfigured => {
            "never configured: running on the firmware's defaults".into()
        }
        SettingsLoad::Refused(fault) => format!(
            "STORED SETTINGS REFUSED ({}): running on defaults, arming refused until \
             `hpm config set` writes valid settings",
            fault_text(fault)
        ),
    }
}

fn fault_text(f: &SettingsFault) -> String {
    match f {
        SettingsFault::BadMagic => "not a settings block".into(),
        SettingsFault::WrongVersion(v) => format!("written by settings format {v}"),
        SettingsFault::BadLength(n) => format!("stored length {n} B does not fit"),
        SettingsFault::BadCrc => "CRC mismatch".into(),
        SettingsFault::Malformed => "body does not decode".into(),
        SettingsFault::Invalid(r) => rejection_text(r),
        SettingsFault::ReadFailed => "the store could not be read".into(),
    }
}

/// A settings rejection, naming the joint and field.
pub fn rejection_text(r: &SettingsRejection) -> String {
    let joint = if r.joint == 255 {
        "board".to_string()
    } else {
        format!("joint {}", r.joint)
    };
    format!("{joint}, field {:?}: {:?}", r.field, r.reason)
}

/// The table `hpm config get` prints.
pub fn settings_table(report: &SettingsReport) -> String {
    let s = &report.settings;
    let mut out = String::new();
    let _ = writeln!(out, "boot: {}", load_text(&report.loaded));
    match &report.outcome {
        SettingsOutcome::Read => {}
        SettingsOutcome::Written => {
            let _ = writeln!(
                out,
                "written (id, baud and encoder take effect at the next boot, a calibration at the next Configure)"
            );
        }
        SettingsOutcome::Rejected(r) => {
            let _ = writeln!(out, "REJECTED: {}", rejection_text(r));
        }
        SettingsOutcome::StoreFailed => {
            let _ = writeln!(out, "STORE FAILED: the previous settings stay");
        }
    }
    let _ = writeln!(out, "board id {}  baud {}", s.board_id, s.baud);
    let _ = writeln!(out, "joint  encoder counts  direction  calibration");
    for (j, joint) in s.joints.iter().enumerate() {
        let cal = match &joint.calibration {
            Some(c) => format!(
                "R {:.4} Ω, L {:.4} mH, encoder offset {:.4} rad, offsets {:+.3}/{:+.3}/{:+.3} A",
                c.resistance,
                c.inductance * 1e3,
                c.encoder_offset,
                c.current_offsets[0],
                c.current_offsets[1],
                c.current_offsets[2]
            ),
            None => "none (the Configure's motor values are used)".into(),
        };
        let _ = writeln!(
            out,
            "{j:>5}  {:>14}  {:>9}  {cal}",
            joint.encoder_counts, joint.encoder_direction
        );
    }
    out
}

/// Changes `hpm config set` can make to a board's settings (`None`: keep).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SettingsEdit {
    /// New board id.
    pub board_id: Option<u8>,
    /// New baud rate, bit/s.
    pub baud: Option<u32>,
    /// Which joint the joint edits apply to (`None`: every joint).
    pub joint: Option<usize>,
    /// New encoder counts per revolution.
    pub encoder_counts: Option<u32>,
    /// New encoder direction (+1 / −1); clears a calibration that disagrees.
    pub encoder_direction: Option<i8>,
    /// Drop the stored calibration.
    pub clear_calibration: bool,
}

/// `current` with `edit` applied, or which edit is impossible (a joint the board lacks).
/// The board validates the values themselves and names a bad field in its answer.
pub fn apply_edit(current: &BoardSettings, edit: &SettingsEdit) -> Result<BoardSettings, String> {
    let mut s = current.clone();
    if let Some(id) = edit.board_id {
        s.board_id = id;
    }
    if let Some(baud) = edit.baud {
        s.baud = baud;
    }
    let n = s.joints.len();
    let joints: Vec<usize> = match edit.joint {
        Some(j) if j >= n => {
            return Err(format!("--joint {j}: the board has {n} joint(s) (0..{n})"));
        }
        Some(j) => vec![j],
        None => (0..n).collect(),
    };
    for j in joints {
        let joint = &mut s.joints[j];
        if let Some(c) = edit.encoder_counts {
            joint.encoder_counts = c;
        }
        if let Some(d) = edit.encoder_direction {
            joint.encoder_direction = d;
            if joint.calibration.is_some_and(|c| c.encoder_direction != d) {
                joint.calibration = None;
            }
        }
        if edit.clear_calibration {
            joint.calibration = None;
        }
    }
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::{CalibrationResult, JointSettings};

    fn settings() -> BoardSettings {
        let joint = JointSettings {
            encoder_counts: 4000,
            encoder_direction: 1,
            calibration: Some(CalibrationResult {
                current_offsets: [0.1, 0.0, -0.1],
                encoder_offset: 1.0,
                encoder_direction: 1,
                resistance: 0.5,
                inductance: 3e-4,
            }),
        };
        BoardSettings {
            board_id: 1,
            baud: 2_000_000,
            joints: [joint, joint].into_iter().collect(),
        }
    }

    #[test]
    fn edits_apply_to_the_named_joint_and_a_contradicting_calibration_is_dropped() {
        let edit = SettingsEdit {
            board_id: Some(4),
            joint: Some(1),
            encoder_direction: Some(-1),
            ..SettingsEdit::default()
        };
        let s = apply_edit(&settings(), &edit).unwrap();
        assert_eq!(s.board_id, 4);
        assert_eq!(s.baud, 2_000_000);
        assert_eq!(s.joints[0], settings().joints[0]);
        assert_eq!(s.joints[1].encoder_direction, -1);
        assert_eq!(s.joints[1].calibration, None);
        let all = SettingsEdit {
            encoder_counts: Some(2048),
            clear_calibration: true,
            ..SettingsEdit::default()
        };
        let s = apply_edit(&settings(), &all).unwrap();
        assert!(s
            .joints
            .iter()
            .all(|j| j.encoder_counts == 2048 && j.calibration.is_none()));
        let bad = SettingsEdit {
            joint: Some(2),
            ..SettingsEdit::default()
        };
        let e = apply_edit(&settings(), &bad).unwrap_err();
        assert!(e.contains("--joint 2") && e.contains("2 joint"), "{e}");
    }

    #[test]
    fn tables_show_results_failures_and_refused_settings() {
        let c = settings().joints[0].calibration.unwrap();
        let reports = [
            CalibrationReport {
                joint: 0,
                status: CalibrationStatus::Running(CalibrationStep::Encoder),
            },
            CalibrationReport {
                joint: 0,
                status: CalibrationStatus::Done(c),
            },
            CalibrationReport {
                joint: 1,
                status: CalibrationStatus::Failed(CalibrationFailure::NoMotion),
            },
        ];
        let t = result_table(3, &reports);
        assert!(
            t.contains("0.5000") && t.contains("0.3000") && t.contains("1.0000"),
            "{t}"
        );
        assert!(t.contains("FAILED: the rotor did not follow"), "{t}");
        assert!(!all_done(&reports));
        assert!(all_done(&reports[..2]));
        assert!(!all_done(&reports[..1]), "nothing ended");
        let report = SettingsReport {
            loaded: SettingsLoad::Refused(SettingsFault::WrongVersion(3)),
            outcome: SettingsOutcome::Read,
            settings: settings(),
        };
        let t = settings_table(&report);
        assert!(t.contains("REFUSED (written by settings format 3)"), "{t}");
        assert!(t.contains("board id 1  baud 2000000"), "{t}");
    }
}
