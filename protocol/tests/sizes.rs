//! Worst-case frame sizes, the line budget they use, and the figures in the crate docs.
//!
//! Worst case: every varint at its longest (u32::MAX ticks and sequence numbers, u16::MAX
//! fields, the largest enum discriminants), floats with no zero byte (so COBS can insert no
//! shortcut), the largest header values. Below 254 raw bytes COBS adds exactly one byte
//! whatever the content; above, at most one per started 254 bytes, and `cobs_max_len` is
//! that bound, so the "wire" figure is an upper bound for any content.

mod common;

use common::*;
use protocol::frame::{cobs_max_len, CRC_LEN, HEADER_LEN, MAX_RAW};
use protocol::*;
use serde::Serialize;

/// A float with no zero byte.
const F: f32 = f32::from_bits(0x3FA5_A5A5);

/// Raw and worst-case wire bytes of `msg`, checked against the real encoder.
fn sizes<M: Serialize>(msg: &M) -> (usize, usize) {
    let raw = HEADER_LEN + body_bytes(msg).len() + CRC_LEN;
    let wire_bound = cobs_max_len(raw) + 1;
    let measured = frame_of(0xFF, u32::MAX, msg).len();
    assert!(measured <= wire_bound, "{measured} > bound {wire_bound}");
    if raw < 254 {
        assert_eq!(
            measured,
            raw + 2,
            "below 254 raw bytes COBS adds exactly one byte"
        );
    }
    (raw, wire_bound)
}

fn worst_command(n: usize) -> ToBoard {
    let j = JointCommand {
        position: F,
        velocity: F,
        torque: F,
        compensation_torque: F,
    };
    ToBoard::Command(Command {
        joints: (0..n).map(|_| j).collect(),
    })
}

fn worst_telemetry(n: usize) -> ToHost {
    let j = JointState {
        position: F,
        velocity: F,
        torque: F,
        current_q: F,
    };
    ToHost::Telemetry(Telemetry {
        tick: u32::MAX,
        last_host_seq: u32::MAX,
        mode: Mode::Fault,
        fault: Fault {
            code: FaultCode::GateDriver,
            joint: 0xFF,
        },
        limits: LimitFlags(u16::MAX),
        joints: (0..n).map(|_| j).collect(),
    })
}

fn worst_diagnostics() -> ToHost {
    let m = u32::MAX;
    ToHost::Diagnostics(Diagnostics {
        tick: m,
        timing: LoopTiming {
            current_cycles_last: m,
            current_cycles_max: m,
            servo_cycles_last: m,
            servo_cycles_max: m,
            overruns: m,
        },
        link: LinkCounters {
            ok: m,
            cobs: m,
            crc: m,
            oversize: m,
            version: m,
            unknown_kind: m,
            malformed: m,
        },
        bus_voltage: F,
        board_temperature: Some(F),
    })
}

fn worst_hello_ack() -> ToHost {
    ToHost::HelloAck(HelloAck {
        protocol_version: 0xFF,
        schema_hash: u64::MAX,
        board_id: 0xFF,
        joint_count: 0xFF,
        firmware_version: [0xFF; 3],
        current_loop_hz: u32::MAX,
        servo_hz: u32::MAX,
        settings: SettingsLoad::Refused(SettingsFault::WrongVersion(u16::MAX)),
    })
}

fn worst_settings(n: usize) -> BoardSettings {
    BoardSettings {
        board_id: 0xFF,
        baud: u32::MAX,
        joints: (0..n)
            .map(|_| JointSettings {
                encoder_counts: u32::MAX,
                encoder_direction: -1,
                calibration: Some(CalibrationResult {
                    current_offsets: [F; 3],
                    encoder_offset: F,
                    encoder_direction: -1,
                    resistance: F,
                    inductance: F,
                }),
            })
            .collect(),
    }
}

fn worst_settings_report(n: usize) -> ToHost {
    let rejection = SettingsRejection {
        joint: 0xFF,
        field: SettingsField::Mode,
        reason: RejectReason::NotStopped,
    };
    ToHost::Settings(SettingsReport {
        loaded: SettingsLoad::Refused(SettingsFault::Invalid(rejection)),
        outcome: SettingsOutcome::Rejected(rejection),
        settings: worst_settings(n),
    })
}

fn worst_configure(n: usize) -> ToBoard {
    let joint = JointConfig {
        gains: ServoGains {
            kp: F,
            kd: F,
            kf: F,
            observer_cutoff: F,
            velocity_cutoff: F,
        },
        dynamics: JointDynamics {
            inertia: F,
            viscous: F,
            coulomb: F,
        },
        limits: JointLimits {
            position_min: F,
            position_max: F,
            velocity_max: F,
            torque_max: F,
            current_max: F,
            tracking_error_max: F,
        },
        motor: MotorConfig {
            pole_pairs: 0xFF,
            resistance: F,
            inductance: F,
            torque_constant: F,
            gear_ratio: F,
            direction: -1,
            encoder_offset: F,
            joint_offset: F,
            current_bandwidth: F,
        },
    };
    ToBoard::Configure(BoardConfig {
        servo_hz: u32::MAX,
        telemetry_decimation: u16::MAX,
        diagnostics_decimation: u16::MAX,
        watchdog_timeout_ms: u16::MAX,
        timeout_action: TimeoutAction {
            damping: F,
            torque_limit: F,
        },
        reference: ReferenceMode::Interpolate,
        bus_voltage_min: F,
        bus_voltage_max: F,
        joints: (0..n).map(|_| joint).collect(),
    })
}

/// The table in the crate docs (src/lib.rs): (frame, raw bytes, wire bytes).
const DOC_TABLE: [(&str, usize, usize); 8] = [
    ("Command, 7 joints", 124, 126),
    ("Telemetry, 7 joints", 140, 142),
    ("Diagnostics", 85, 87),
    ("HelloAck", 42, 44),
    ("Configure, 7 joints", 645, 649),
    ("Configure, 8 joints", 731, 735),
    ("Settings, 8 joints", 283, 286),
    ("SetSettings, 8 joints", 274, 277),
];

#[test]
fn worst_case_sizes_match_the_crate_docs() {
    let measured = [
        sizes(&worst_command(7)),
        sizes(&worst_telemetry(7)),
        sizes(&worst_diagnostics()),
        sizes(&worst_hello_ack()),
        sizes(&worst_configure(7)),
        sizes(&worst_configure(MAX_JOINTS)),
        sizes(&worst_settings_report(MAX_JOINTS)),
        sizes(&ToBoard::SetSettings(worst_settings(MAX_JOINTS))),
    ];
    for ((name, raw, wire), (m_raw, m_wire)) in DOC_TABLE.iter().zip(measured) {
        println!("{name:<22} raw {m_raw:>4} B, wire {m_wire:>4} B (docs: {raw}, {wire})");
        assert_eq!(
            (m_raw, m_wire),
            (*raw, *wire),
            "{name}: fix the table in src/lib.rs"
        );
    }
}

#[test]
fn largest_configure_fits_max_frame() {
    let (_, wire) = sizes(&worst_configure(MAX_JOINTS));
    println!("{MAX_JOINTS}-joint Configure: {wire} B worst case, MAX_FRAME {MAX_FRAME} B");
    assert!(wire <= MAX_FRAME);
    // MAX_RAW is exact: MAX_RAW raw bytes always fit, one more may not.
    assert!(cobs_max_len(MAX_RAW) < MAX_FRAME);
    assert!(cobs_max_len(MAX_RAW + 1) >= MAX_FRAME);
    println!("MAX_RAW {MAX_RAW} B");
}

/// `protocol::line`'s worst-case stream frames are the encoder's, for every joint count.
#[test]
fn line_budget_frame_sizes_match_the_encoder() {
    for n in 0..=MAX_JOINTS {
        assert_eq!(
            sizes(&worst_command(n)).1,
            line::command_wire_max(n),
            "{n} joints"
        );
        assert_eq!(
            sizes(&worst_telemetry(n)).1,
            line::telemetry_wire_max(n),
            "{n} joints"
        );
    }
    assert_eq!(sizes(&worst_diagnostics()).1, line::DIAGNOSTICS_WIRE_MAX);
}

/// The figures the crate docs quote: at the firmware's default 2 Mbaud and 1 kHz a one-joint
/// board (the B-G431B-ESC1) is well within the budget; a 7-joint board is not, and needs
/// 3 Mbaud (or telemetry every second tick).
#[test]
fn stream_load_at_the_default_baud() {
    let baud = 2_000_000;
    let (down1, up1) = line::stream_load(1, 1000, 1, 100, baud);
    let (down7, up7) = line::stream_load(7, 1000, 1, 100, baud);
    println!(
        "2 Mbaud, 1 kHz, diagnostics every 100 ticks: 1 joint {:.1} % / {:.1} %, \
         7 joints {:.1} % / {:.1} % (host -> board / board -> host)",
        down1 * 100.0,
        up1 * 100.0,
        down7 * 100.0,
        up7 * 100.0
    );
    assert!(down1 <= line::LINE_BUDGET && up1 <= line::LINE_BUDGET);
    assert!(down7 > line::LINE_BUDGET && up7 > line::LINE_BUDGET);
    assert_eq!(line::baud_needed(1, 1000, 1, 100), Some(1_000_000));
    assert_eq!(line::baud_needed(7, 1000, 1, 100), Some(3_000_000));
    assert_eq!(line::baud_needed(7, 1000, 2, 100), Some(1_500_000));
    assert_eq!(line::baud_needed(MAX_JOINTS, 1000, 1, 10), Some(3_500_000));
    // The crate docs' table.
    let percent = |x: f64| (x * 1000.0).round() / 10.0;
    assert_eq!((percent(down1), percent(up1)), (15.0, 23.4));
    assert_eq!((percent(down7), percent(up7)), (63.0, 71.4));
}
