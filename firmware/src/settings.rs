//! The board's own settings ([`BoardSettings`]: id, baud, encoder, calibration) as a stored
//! block: encoding, decoding, CRC and validation, and the one capability a board provides to
//! keep it ([`SettingsStore`]).
//!
//! # Block layout ([`SETTINGS_BLOCK_LEN`] bytes, little-endian)
//!
//! ```text
//! magic u32 = SETTINGS_MAGIC | format u16 = SETTINGS_FORMAT | body_len u16
//!   | body: postcard(BoardSettings), body_len bytes | crc32 u32 over everything before
//!   | 0xFF up to SETTINGS_BLOCK_LEN
//! ```
//!
//! The padding is 0xFF, the erased state of flash, so a block is programmed once after an
//! erase. A block that is all 0xFF is an erased store: [`SettingsLoad::NeverConfigured`], the
//! board runs on [`defaults`]. Anything else that is not a valid block is refused with the
//! reason ([`SettingsFault`]): the board still runs on its defaults (it must be reachable to
//! be repaired) but says so in every HelloAck and refuses to arm until new settings are set.
//!
//! Bump [`SETTINGS_FORMAT`] whenever [`BoardSettings`] (or a type inside it) changes shape:
//! postcard carries no field names, so an old block read as a new layout would be garbage
//! with a valid CRC.

use protocol::{
    BoardSettings, CalibrationResult, JointSettings, RejectReason, SettingsFault, SettingsField,
    SettingsLoad, SettingsRejection, MAX_JOINTS,
};

use crate::config::BOARD_LEVEL;

/// Bytes of one stored settings block (a multiple of 8: the STM32G4 programs flash in 64-bit
/// double words).
pub const SETTINGS_BLOCK_LEN: usize = 512;
/// First word of a settings block ("HPMS" in ASCII, little-endian).
pub const SETTINGS_MAGIC: u32 = u32::from_le_bytes(*b"HPMS");
/// Layout version of the block's body; see the module docs.
pub const SETTINGS_FORMAT: u16 = 1;
/// Header bytes before the body: magic, format, body length.
pub const HEADER_LEN: usize = 8;
/// CRC bytes after the body.
pub const CRC_LEN: usize = 4;

/// Link rate of a never-configured board, bit/s: 2 Mbaud divides the B-G431B-ESC1's 170 MHz
/// exactly and is the robot file's default `[link] baud`.
pub const DEFAULT_BAUD: u32 = 2_000_000;
/// Encoder counts per revolution of a never-configured joint (an AS5047P's ABI output at its
/// factory 1000 pulses per revolution, in x4 quadrature).
pub const DEFAULT_ENCODER_COUNTS: u32 = 4000;
/// Lowest and highest baud rate accepted, bit/s.
pub const BAUD_RANGE: (u32, u32) = (9_600, 10_000_000);
/// Lowest and highest encoder counts per revolution accepted (a 16-bit timer counts to 65536).
pub const ENCODER_COUNTS_RANGE: (u32, u32) = (4, 65_536);
/// Largest plausible current-sense offset, A.
pub const OFFSET_MAX: f32 = 10.0;
/// Largest plausible phase resistance, Ω.
pub const RESISTANCE_MAX: f32 = 100.0;
/// Largest plausible phase inductance, H.
pub const INDUCTANCE_MAX: f32 = 1.0;

/// The one capability a board provides for its settings: read and write one block.
///
/// A real board keeps it in non-volatile memory (the B-G431B-ESC1 in its last flash page);
/// `write` replaces the whole block (erase, then program). Both may block for milliseconds:
/// call them from the background, never from the control interrupts.
pub trait SettingsStore {
    /// Why the store could not be read or written.
    type Error: core::fmt::Debug;
    /// Reads the stored block into `block` (an erased store reads as 0xFF).
    fn read(&mut self, block: &mut [u8; SETTINGS_BLOCK_LEN]) -> Result<(), Self::Error>;
    /// Replaces the stored block with `block`.
    fn write(&mut self, block: &[u8; SETTINGS_BLOCK_LEN]) -> Result<(), Self::Error>;
}

/// A store in RAM: what the emulated boards use, and a test double (it can be told to fail).
#[derive(Debug, Clone)]
pub struct MemoryStore {
    block: [u8; SETTINGS_BLOCK_LEN],
    /// Blocks written so far.
    pub writes: u32,
    /// When set, every write fails (and the block stays).
    pub fail_writes: bool,
}

/// The error of a failing [`MemoryStore`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WriteRefused;

impl Default for MemoryStore {
    fn default() -> Self {
        Self::erased()
    }
}

impl MemoryStore {
    /// An erased store (never configured).
    pub const fn erased() -> Self {
        Self::with_block([0xFF; SETTINGS_BLOCK_LEN])
    }

    /// A store holding `block` as it is (valid or not).
    pub const fn with_block(block: [u8; SETTINGS_BLOCK_LEN]) -> Self {
        Self {
            block,
            writes: 0,
            fail_writes: false,
        }
    }

    /// The stored block.
    pub fn block(&self) -> &[u8; SETTINGS_BLOCK_LEN] {
        &self.block
    }

    /// The stored block, mutable (to corrupt it in tests).
    pub fn block_mut(&mut self) -> &mut [u8; SETTINGS_BLOCK_LEN] {
        &mut self.block
    }
}

impl SettingsStore for MemoryStore {
    type Error = WriteRefused;

    fn read(&mut self, block: &mut [u8; SETTINGS_BLOCK_LEN]) -> Result<(), WriteRefused> {
        block.copy_from_slice(&self.block);
        Ok(())
    }

    fn write(&mut self, block: &[u8; SETTINGS_BLOCK_LEN]) -> Result<(), WriteRefused> {
        if self.fail_writes {
            return Err(WriteRefused);
        }
        self.block.copy_from_slice(block);
        self.writes = self.writes.saturating_add(1);
        Ok(())
    }
}

/// The settings of a never-configured board: id `board_id`, [`DEFAULT_BAUD`], and
/// `joint_count` joints with [`DEFAULT_ENCODER_COUNTS`], direction +1 and no calibration.
pub fn defaults(board_id: u8, joint_count: usize) -> BoardSettings {
    let joint = JointSettings {
        encoder_counts: DEFAULT_ENCODER_COUNTS,
        encoder_direction: 1,
        calibration: None,
    };
    BoardSettings {
        board_id,
        baud: DEFAULT_BAUD,
        joints: (0..joint_count.min(MAX_JOINTS)).map(|_| joint).collect(),
    }
}

fn reject(joint: u8, field: SettingsField, reason: RejectReason) -> SettingsRejection {
    SettingsRejection {
        joint,
        field,
        reason,
    }
}

/// Checks `settings` for a board with `joint_count` joints: the first invalid field, if any.
pub fn validate(settings: &BoardSettings, joint_count: usize) -> Result<(), SettingsRejection> {
    use RejectReason::{Inconsistent, OutOfRange};
    use SettingsField as F;
    if settings.board_id == crate::controller::BROADCAST_BOARD_ID {
        return Err(reject(BOARD_LEVEL, F::BoardId, OutOfRange));
    }
    if !(BAUD_RANGE.0..=BAUD_RANGE.1).contains(&settings.baud) {
        return Err(reject(BOARD_LEVEL, F::Baud, OutOfRange));
    }
    if settings.joints.len() != joint_count {
        return Err(reject(BOARD_LEVEL, F::JointCount, Inconsistent));
    }
    for (i, joint) in settings.joints.iter().enumerate() {
        let i = i as u8;
        let counts = ENCODER_COUNTS_RANGE.0..=ENCODER_COUNTS_RANGE.1;
        if !counts.contains(&joint.encoder_counts) {
            return Err(reject(i, F::EncoderCounts, OutOfRange));
        }
        if !matches!(joint.encoder_direction, 1 | -1) {
            return Err(reject(i, F::EncoderDirection, OutOfRange));
        }
        if let Some(c) = &joint.calibration {
            validate_calibration(c).map_err(|(field, reason)| reject(i, field, reason))?;
            if c.encoder_direction != joint.encoder_direction {
                return Err(reject(i, F::EncoderDirection, Inconsistent));
            }
        }
    }
    Ok(())
}

/// Checks one calibration result: the first invalid field and why.
pub fn validate_calibration(c: &CalibrationResult) -> Result<(), (SettingsField, RejectReason)> {
    use RejectReason::{NotFinite, OutOfRange};
    use SettingsField as F;
    let range = |x: f32, lo: f32, hi: f32, field: SettingsField| {
        if !x.is_finite() {
            Err((field, NotFinite))
        } else if !(lo..=hi).contains(&x) {
            Err((field, OutOfRange))
        } else {
            Ok(())
        }
    };
    for &o in &c.current_offsets {
        range(o, -OFFSET_MAX, OFFSET_MAX, F::CurrentOffsets)?;
    }
    range(
        c.encoder_offset,
        0.0,
        core::f32::consts::TAU,
        F::EncoderOffset,
    )?;
    if !matches!(c.encoder_direction, 1 | -1) {
        return Err((F::EncoderDirection, OutOfRange));
    }
    range(c.resistance, 1e-4, RESISTANCE_MAX, F::Resistance)?;
    range(c.inductance, 1e-8, INDUCTANCE_MAX, F::Inductance)?;
    Ok(())
}

/// Why a block could not be encoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EncodeError {
    /// The settings are invalid (this field).
    Invalid(SettingsRejection),
    /// The body does not fit the block (cannot happen for valid settings of
    /// [`MAX_JOINTS`] joints; a test checks it).
    TooLong,
}

/// Encodes valid `settings` (for a board of `joint_count` joints) into `block`.
pub fn encode(
    settings: &BoardSettings,
    joint_count: usize,
    block: &mut [u8; SETTINGS_BLOCK_LEN],
) -> Result<(), EncodeError> {
    validate(settings, joint_count).map_err(EncodeError::Invalid)?;
    block.fill(0xFF);
    let body_room = &mut block[HEADER_LEN..SETTINGS_BLOCK_LEN - CRC_LEN];
    let body_len = postcard::to_slice(settings, body_room)
        .map_err(|_| EncodeError::TooLong)?
        .len();
    block[0..4].copy_from_slice(&SETTINGS_MAGIC.to_le_bytes());
    block[4..6].copy_from_slice(&SETTINGS_FORMAT.to_le_bytes());
    block[6..8].copy_from_slice(&(body_len as u16).to_le_bytes());
    let end = HEADER_LEN + body_len;
    let crc = protocol::crc32(&block[..end]);
    block[end..end + CRC_LEN].copy_from_slice(&crc.to_le_bytes());
    Ok(())
}

/// Decodes and validates a stored `block` for a board of `joint_count` joints:
/// `Ok(None)` for an erased block, `Ok(Some(settings))` for a valid one, else why it is
/// refused. Checked in order: magic, format version, length, CRC, body, fields.
pub fn decode(
    block: &[u8; SETTINGS_BLOCK_LEN],
    joint_count: usize,
) -> Result<Option<BoardSettings>, SettingsFault> {
    if block.iter().all(|&b| b == 0xFF) {
        return Ok(None);
    }
    let word = |i: usize| u16::from_le_bytes([block[i], block[i + 1]]);
    let magic = u32::from_le_bytes([block[0], block[1], block[2], block[3]]);
    if magic != SETTINGS_MAGIC {
        return Err(SettingsFault::BadMagic);
    }
    let format = word(4);
    if format != SETTINGS_FORMAT {
        return Err(SettingsFault::WrongVersion(format));
    }
    let body_len = word(6);
    let end = HEADER_LEN + usize::from(body_len);
    if end + CRC_LEN > SETTINGS_BLOCK_LEN {
        return Err(SettingsFault::BadLength(body_len));
    }
    let stored_crc =
        u32::from_le_bytes([block[end], block[end + 1], block[end + 2], block[end + 3]]);
    if protocol::crc32(&block[..end]) != stored_crc {
        return Err(SettingsFault::BadCrc);
    }
    let settings = match postcard::from_bytes::<BoardSettings>(&block[HEADER_LEN..end]) {
        Ok(s) => s,
        Err(_) => return Err(SettingsFault::Malformed),
    };
    // postcard ignores trailing bytes: a body shorter than its length is malformed too.
    let mut check = [0u8; SETTINGS_BLOCK_LEN];
    match postcard::to_slice(&settings, &mut check) {
        Ok(bytes) if bytes.len() == usize::from(body_len) => {}
        _ => return Err(SettingsFault::Malformed),
    }
    validate(&settings, joint_count).map_err(SettingsFault::Invalid)?;
    Ok(Some(settings))
}

/// Reads `store` at boot for a board of `joint_count` joints whose factory id is
/// `default_id`: the settings to run on and what was found. Erased or refused: [`defaults`].
pub fn load<S: SettingsStore>(
    store: &mut S,
    default_id: u8,
    joint_count: usize,
) -> (BoardSettings, SettingsLoad) {
    let mut block = [0u8; SETTINGS_BLOCK_LEN];
    let found = match store.read(&mut block) {
        Ok(()) => decode(&block, joint_count),
        Err(_) => Err(SettingsFault::ReadFailed),
    };
    match found {
        Ok(Some(settings)) => (settings, SettingsLoad::Stored),
        Ok(None) => (
            defaults(default_id, joint_count),
            SettingsLoad::NeverConfigured,
        ),
        Err(fault) => (
            defaults(default_id, joint_count),
            SettingsLoad::Refused(fault),
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn calibrated(n: usize) -> BoardSettings {
        let mut s = defaults(4, n);
        s.baud = 3_000_000;
        s.joints[0].encoder_direction = -1;
        s.joints[0].calibration = Some(CalibrationResult {
            current_offsets: [0.01, -0.02, 0.0],
            encoder_offset: 2.5,
            encoder_direction: -1,
            resistance: 0.5,
            inductance: 3e-4,
        });
        s
    }

    fn block_of(s: &BoardSettings) -> [u8; SETTINGS_BLOCK_LEN] {
        let mut block = [0u8; SETTINGS_BLOCK_LEN];
        encode(s, s.joints.len(), &mut block).expect("valid settings encode");
        block
    }

    #[test]
    fn settings_round_trip_through_a_block() {
        for n in [1, 3, MAX_JOINTS] {
            let s = calibrated(n);
            let block = block_of(&s);
            assert_eq!(&block[0..4], b"HPMS");
            assert_eq!(decode(&block, n), Ok(Some(s)));
        }
    }

    #[test]
    fn the_largest_settings_fit_the_block() {
        let mut s = calibrated(MAX_JOINTS);
        for j in s.joints.iter_mut() {
            j.encoder_counts = ENCODER_COUNTS_RANGE.1;
            j.encoder_direction = -1;
            j.calibration = s_cal();
        }
        s.baud = BAUD_RANGE.1;
        let block = block_of(&s);
        let body_len = usize::from(u16::from_le_bytes([block[6], block[7]]));
        assert!(
            HEADER_LEN + body_len + CRC_LEN <= SETTINGS_BLOCK_LEN,
            "{body_len}"
        );
    }

    fn s_cal() -> Option<CalibrationResult> {
        calibrated(1).joints[0].calibration
    }

    #[test]
    fn an_erased_block_is_never_configured_and_loads_defaults() {
        let mut store = MemoryStore::erased();
        let (s, loaded) = load(&mut store, 9, 2);
        assert_eq!(loaded, SettingsLoad::NeverConfigured);
        assert_eq!(s, defaults(9, 2));
        assert_eq!((s.board_id, s.baud), (9, DEFAULT_BAUD));
    }

    #[test]
    fn every_single_bit_flip_is_refused() {
        let s = calibrated(2);
        let block = block_of(&s);
        let used = HEADER_LEN + usize::from(u16::from_le_bytes([block[6], block[7]])) + CRC_LEN;
        for bit in 0..used * 8 {
            let mut bad = block;
            bad[bit / 8] ^= 1 << (bit % 8);
            let got = decode(&bad, 2);
            assert!(got.is_err(), "bit {bit}: {got:?}");
        }
    }

    #[test]
    fn refusals_name_their_reason() {
        let s = calibrated(1);
        let good = block_of(&s);
        let mut bad = good;
        bad[0] ^= 1;
        assert_eq!(decode(&bad, 1), Err(SettingsFault::BadMagic));
        let mut bad = good;
        bad[4..6].copy_from_slice(&2u16.to_le_bytes());
        assert_eq!(decode(&bad, 1), Err(SettingsFault::WrongVersion(2)));
        let mut bad = good;
        bad[6..8].copy_from_slice(&600u16.to_le_bytes());
        assert_eq!(decode(&bad, 1), Err(SettingsFault::BadLength(600)));
        let mut bad = good;
        bad[HEADER_LEN] ^= 0x40;
        assert_eq!(decode(&bad, 1), Err(SettingsFault::BadCrc));
        // A valid block for another joint count is refused by validation.
        assert_eq!(
            decode(&good, 2),
            Err(SettingsFault::Invalid(SettingsRejection {
                joint: BOARD_LEVEL,
                field: SettingsField::JointCount,
                reason: RejectReason::Inconsistent,
            }))
        );
        let mut store = MemoryStore::with_block(bad);
        let (loaded_settings, loaded) = load(&mut store, 3, 1);
        assert_eq!(loaded, SettingsLoad::Refused(SettingsFault::BadCrc));
        assert_eq!(loaded_settings, defaults(3, 1));
    }

    #[test]
    fn a_body_with_a_valid_crc_but_bad_fields_is_refused_as_invalid() {
        // Hand-build a block whose body has a NaN resistance and fix up its CRC.
        let mut s = calibrated(1);
        if let Some(c) = s.joints[0].calibration.as_mut() {
            c.resistance = f32::NAN;
        }
        let mut block = [0xFFu8; SETTINGS_BLOCK_LEN];
        let body = postcard::to_slice(&s, &mut block[HEADER_LEN..])
            .unwrap()
            .len();
        block[0..4].copy_from_slice(&SETTINGS_MAGIC.to_le_bytes());
        block[4..6].copy_from_slice(&SETTINGS_FORMAT.to_le_bytes());
        block[6..8].copy_from_slice(&(body as u16).to_le_bytes());
        let crc = protocol::crc32(&block[..HEADER_LEN + body]);
        block[HEADER_LEN + body..HEADER_LEN + body + 4].copy_from_slice(&crc.to_le_bytes());
        assert_eq!(
            decode(&block, 1),
            Err(SettingsFault::Invalid(SettingsRejection {
                joint: 0,
                field: SettingsField::Resistance,
                reason: RejectReason::NotFinite,
            }))
        );
        // A shorter body than its stated length (trailing bytes inside the CRC) is malformed.
        let mut long = block_of(&calibrated(1));
        let len = usize::from(u16::from_le_bytes([long[6], long[7]]));
        long[6..8].copy_from_slice(&((len + 1) as u16).to_le_bytes());
        long[HEADER_LEN + len] = 0;
        let crc = protocol::crc32(&long[..HEADER_LEN + len + 1]);
        long[HEADER_LEN + len + 1..HEADER_LEN + len + 5].copy_from_slice(&crc.to_le_bytes());
        assert_eq!(decode(&long, 1), Err(SettingsFault::Malformed));
    }

    #[test]
    fn validation_names_the_field() {
        let check = |f: &dyn Fn(&mut BoardSettings), joint: u8, field, reason| {
            let mut s = calibrated(2);
            f(&mut s);
            assert_eq!(
                validate(&s, 2),
                Err(SettingsRejection {
                    joint,
                    field,
                    reason
                })
            );
            let mut block = [0u8; SETTINGS_BLOCK_LEN];
            assert!(
                encode(&s, 2, &mut block).is_err(),
                "invalid settings never stored"
            );
        };
        use RejectReason::*;
        use SettingsField as F;
        check(&|s| s.board_id = 255, 255, F::BoardId, OutOfRange);
        check(&|s| s.baud = 300, 255, F::Baud, OutOfRange);
        check(
            &|s| s.joints[1].encoder_counts = 2,
            1,
            F::EncoderCounts,
            OutOfRange,
        );
        check(
            &|s| s.joints[1].encoder_direction = 0,
            1,
            F::EncoderDirection,
            OutOfRange,
        );
        check(
            &|s| s.joints[0].encoder_direction = 1,
            0,
            F::EncoderDirection,
            Inconsistent,
        );
        check(
            &|s| s.joints[0].calibration.as_mut().unwrap().encoder_offset = 7.0,
            0,
            F::EncoderOffset,
            OutOfRange,
        );
        check(
            &|s| s.joints[0].calibration.as_mut().unwrap().current_offsets[2] = f32::INFINITY,
            0,
            F::CurrentOffsets,
            NotFinite,
        );
        check(
            &|s| s.joints[0].calibration.as_mut().unwrap().inductance = 0.0,
            0,
            F::Inductance,
            OutOfRange,
        );
        assert_eq!(validate(&calibrated(2), 2), Ok(()));
    }

    #[test]
    fn a_failing_store_keeps_its_block() {
        let mut store = MemoryStore::erased();
        store.fail_writes = true;
        assert_eq!(store.write(&block_of(&calibrated(1))), Err(WriteRefused));
        assert_eq!(load(&mut store, 1, 1).1, SettingsLoad::NeverConfigured);
        store.fail_writes = false;
        store.write(&block_of(&calibrated(1))).unwrap();
        assert_eq!(
            load(&mut store, 1, 1),
            (calibrated(1), SettingsLoad::Stored)
        );
        assert_eq!(store.writes, 1);
    }
}
