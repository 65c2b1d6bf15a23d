//! How much of a UART link the streamed frames take, so that a robot file can be refused
//! before its boards are asked to stream more than their line carries.
//!
//! Worst-case frame sizes (every varint at its longest, no zero byte; `tests/sizes.rs`
//! checks them against the real encoder for every joint count): below 254 raw bytes COBS adds
//! exactly one byte whatever the content, so a streamed frame's size on the wire depends only
//! on its joint count. The host sends one Command per telemetry frame it receives; the board
//! sends Telemetry every `telemetry_decimation` servo ticks and Diagnostics every
//! `diagnostics_decimation`. A UART is full duplex: each direction has its own wire, budgeted
//! at [`LINE_BUDGET`] of it, which leaves room for replies, retries and timing jitter.

use crate::frame::{CRC_LEN, HEADER_LEN};

/// Largest share of one direction's line the streamed frames may take.
pub const LINE_BUDGET: f64 = 0.5;
/// Bits on the line per byte (8N1: a start bit, 8 data bits, a stop bit).
pub const BITS_PER_BYTE: f64 = 10.0;
/// Worst-case Diagnostics frame on the wire, bytes.
pub const DIAGNOSTICS_WIRE_MAX: usize = 87;

/// Bytes of one joint's entry in a Command or Telemetry (four f32).
const JOINT_BYTES: usize = 16;

/// Worst-case Command frame for `joints` joints on the wire, bytes (≤ 15 joints: one-byte
/// length varint and raw < 254): kind, length, the joints; header, CRC, COBS code byte and
/// delimiter.
pub const fn command_wire_max(joints: usize) -> usize {
    HEADER_LEN + 2 + JOINT_BYTES * joints + CRC_LEN + 2
}

/// Worst-case Telemetry frame for `joints` joints on the wire, bytes (≤ 13 joints): kind,
/// tick and last host sequence number (5-byte varints), mode, fault code and joint, limit
/// flags (3-byte varint), length, the joints; header, CRC, COBS code byte and delimiter.
pub const fn telemetry_wire_max(joints: usize) -> usize {
    HEADER_LEN + 18 + JOINT_BYTES * joints + CRC_LEN + 2
}

/// The share of each direction's line that a board with `joints` joints streaming at
/// `servo_hz` (telemetry every `telemetry_decimation` ticks, diagnostics every
/// `diagnostics_decimation`) takes at `baud` bit/s: (host → board, board → host).
pub fn stream_load(
    joints: usize,
    servo_hz: u32,
    telemetry_decimation: u16,
    diagnostics_decimation: u16,
    baud: u32,
) -> (f64, f64) {
    let telemetry_hz = f64::from(servo_hz) / f64::from(telemetry_decimation.max(1));
    let diagnostics_hz = f64::from(servo_hz) / f64::from(diagnostics_decimation.max(1));
    let line = f64::from(baud.max(1)) / BITS_PER_BYTE;
    let down = command_wire_max(joints) as f64 * telemetry_hz;
    let up = telemetry_wire_max(joints) as f64 * telemetry_hz
        + DIAGNOSTICS_WIRE_MAX as f64 * diagnostics_hz;
    (down / line, up / line)
}

/// The slowest standard baud rate (multiples of 500 kbit/s up to 12 Mbit/s) at which
/// [`stream_load`] stays within [`LINE_BUDGET`] both ways, if any.
pub fn baud_needed(
    joints: usize,
    servo_hz: u32,
    telemetry_decimation: u16,
    diagnostics_decimation: u16,
) -> Option<u32> {
    (1..=24).map(|k| k * 500_000).find(|&baud| {
        let (down, up) = stream_load(
            joints,
            servo_hz,
            telemetry_decimation,
            diagnostics_decimation,
            baud,
        );
        down <= LINE_BUDGET && up <= LINE_BUDGET
    })
}
