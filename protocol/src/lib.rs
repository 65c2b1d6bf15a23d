//! The wire contract between the HPM host and its joint-controller boards.
//!
//! `no_std`, no allocation: the same crate runs in the firmware's link handler and in the
//! host's link tasks.
//!
//! - [`message`]: every message, host → board ([`ToBoard`]) and board → host ([`ToHost`]);
//! - [`frame`]: how one message becomes bytes on the wire (header, postcard, CRC-32, COBS);
//! - [`decoder`]: the streaming decoder both sides use, which resynchronises after garbage and
//!   counts what it rejects;
//! - [`schema`]: the protocol version and the schema hash that make mismatched builds refuse
//!   to talk.
//!
//! # Frame sizes
//!
//! Worst case (every varint at its longest, the largest enum discriminants, no zero byte),
//! measured by `tests/sizes.rs`, which also checks the line budget. Line use is of one
//! direction's wire of a 3 Mbaud 8N1 UART (10 bits a byte, so 300 bytes per 1 ms tick):
//!
//! | frame | joints | raw bytes | bytes on the wire | line use at 1 kHz, 3 Mbaud 8N1 |
//! |---|---|---|---|---|
//! | Command (host → board) | 7 | 124 | 126 | 42.0 % |
//! | Telemetry (board → host) | 7 | 140 | 142 | 47.3 % |
//! | Diagnostics (every 10 ticks by default) | – | 85 | 87 | 2.9 % |
//! | HelloAck | – | 42 | 44 | once per session |
//! | Configure | 7 | 645 | 649 | once per session |
//! | Configure | 8 ([`MAX_JOINTS`]) | 731 | 735 | once per session, ≤ [`MAX_FRAME`] |
//! | Settings (board → host) | 8 | 283 | 286 | on request |
//! | SetSettings (host → board) | 8 | 274 | 277 | on request |
//!
//! A UART is full duplex: commands and telemetry travel on separate wires, so each direction
//! is budgeted against its own line, at most 50 % each (both together would be 89.3 % of one
//! line). Below 254 raw bytes COBS always adds exactly one byte, so the wire size of the
//! streamed frames does not depend on their content, only on the varints' lengths.
//!
//! Diagnostics share the board → host wire with Telemetry: every 10 ticks they bring it to
//! 50.23 % in the worst case, every 11 ticks or rarer keeps it within 50 %. A board driving
//! [`MAX_JOINTS`] = 8 joints sends 158-byte Telemetry (52.7 %): over the budget at 1 kHz on
//! 3 Mbaud, so such a board needs a faster line or `telemetry_decimation` 2.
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
