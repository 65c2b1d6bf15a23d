//! The wire contract between the HPM host and its joint-controller boards.
//!
//! `no_std`, no allocation: the same crate runs in the firmware's link handler and in the
//! host's link tasks.
//!
//! - [`message`]: every message, host → board ([`ToBoard`]) and board → host ([`ToHost`]);
//! - [`frame`]: how one message becomes bytes on the wire (header, postcard, CRC-32, COBS);
//! - [`line`]: the worst-case stream sizes and the share of a UART line they take;
//! - [`decoder`]: the streaming decoder both sides use, which resynchronises after garbage and
//!   counts what it rejects;
//! - [`schema`]: the protocol version and the schema hash that make mismatched builds refuse
//!   to talk.
//!
//! # Frame sizes
//!
//! Worst case (every varint at its longest, the largest enum discriminants, no zero byte),
//! measured by `tests/sizes.rs`:
//!
//! | frame | joints | raw bytes | bytes on the wire | sent |
//! |---|---|---|---|---|
//! | Command (host → board) | 7 | 124 | 126 | one per telemetry frame |
//! | Telemetry (board → host) | 7 | 140 | 142 | every `telemetry_decimation` ticks |
//! | Diagnostics | – | 85 | 87 | every `diagnostics_decimation` ticks |
//! | HelloAck | – | 42 | 44 | once per session |
//! | Configure | 7 | 645 | 649 | once per session |
//! | Configure | 8 ([`MAX_JOINTS`]) | 731 | 735 | once per session, ≤ [`MAX_FRAME`] |
//! | Settings (board → host) | 8 | 283 | 286 | on request |
//! | SetSettings (host → board) | 8 | 274 | 277 | on request |
//!
//! Command and Telemetry take 16 bytes per joint on top of 14 and 28 ([`line`]). Below 254
//! raw bytes COBS always adds exactly one byte, so the wire size of the streamed frames does
//! not depend on their content, only on the varints' lengths.
//!
//! Line use ([`line::stream_load`]): a UART is full duplex, so commands and telemetry
//! travel on separate wires and each direction is budgeted at 50 % of its own line
//! ([`line::LINE_BUDGET`]). At the firmware's default 2 Mbaud 8N1 and 1 kHz, with
//! diagnostics every 100 ticks, a one-joint board (the B-G431B-ESC1) takes 15.0 % (host →
//! board) and 23.4 % (board → host); a 7-joint board would take 63.0 % and 71.4 %, over
//! the budget: it needs 3 Mbaud, or telemetry every second tick at 1.5 Mbaud. The robot
//! file's check (`robot::Robot::load`) refuses a `[link] baud` too slow for its boards,
//! naming the rate they need ([`line::baud_needed`]).
//!
//! # Fuzzing
//!
//! `fuzz/` (its own cargo workspace) holds a cargo-fuzz target `decoder` that feeds arbitrary
//! bytes to both decoders and checks that nothing panics and whatever is accepted re-encodes
//! to the same message; `fuzz/README.md` says what else it checks. `scripts/fuzz.sh` runs it
//! for `FUZZ_SECONDS` (default 45) as CI does. A long run:
//!
//! ```text
//! FUZZ_SECONDS=3600 scripts/fuzz.sh
//! cd fuzz && cargo +nightly fuzz run decoder corpus/decoder regressions -- -max_total_time=3600
//! cd fuzz && cargo fuzz run -s none decoder corpus/decoder regressions -- -max_total_time=3600
//! ```
#![no_std]
#![deny(missing_docs)]

mod crc32;
pub mod decoder;
pub mod frame;
pub mod line;
// Configure is ~700 bytes beside a 1-byte Stop; without alloc there is nothing to box it in,
// and a decoder holds one message at a time.
#[allow(clippy::large_enum_variant)]
pub mod message;
pub mod schema;

pub use decoder::{DecodeError, Decoder, Frame, MessageSet};
pub use frame::{encode, EncodeError, Encoder, MAX_FRAME};
pub use message::*;
pub use schema::{is_compatible, PROTOCOL_VERSION, SCHEMA_HASH};

/// CRC-32/ISO-HDLC of `bytes` (the frame CRC: poly 0x04C11DB7 reflected, init and final XOR
/// 0xFFFFFFFF); also what the firmware's stored settings block is checked with.
pub fn crc32(bytes: &[u8]) -> u32 {
    crc32::checksum(bytes)
}
