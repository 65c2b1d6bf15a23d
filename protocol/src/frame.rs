//! One message on the wire.
//!
//! ```text
//! raw   = version u8 | board_id u8 | seq u32 LE | postcard(message) | crc32(all before) u32 LE
//! frame = COBS(raw) | 0x00
//! ```
//!
//! The message is a postcard enum, so its first body byte is the message kind (a varint of
//! the variant index). The CRC is CRC-32/ISO-HDLC (the Ethernet / zlib CRC) over the raw bytes
//! before it; COBS removes every zero so `0x00` marks frame ends and a receiver resynchronises
//! at the next one. COBS adds one byte per started 254 raw bytes, so below 254 raw bytes a
//! frame is always raw + 2 bytes long, whatever its content.
//!
//! The worst-case size of every frame, and the line budget it uses, are tabled in the
//! [crate docs](crate#frame-sizes).
//!
//! The header carries no direction: a decoder fed frames of the other direction (an echo on a
//! half-duplex bus) rejects them only because no message of one set has the same kind *and*
//! the same body length as a message of the other; `tests/roundtrip.rs` checks this.

use crate::crc32;
use crate::schema::PROTOCOL_VERSION;
use crc::{Crc, CRC_32_ISO_HDLC};
use serde::Serialize;

/// Largest encoded frame (COBS bytes and the trailing zero included) either side sends or
/// accepts, bytes. An 8-joint Configure (735 bytes at worst) is the largest message.
pub const MAX_FRAME: usize = 1024;

/// Bytes of the raw header before the message body.
pub const HEADER_LEN: usize = 6;
/// Bytes of the CRC trailer.
pub const CRC_LEN: usize = 4;
/// Smallest raw frame: header, a one-byte message (a unit variant) and the CRC, bytes.
pub const MIN_RAW: usize = HEADER_LEN + 1 + CRC_LEN;
/// Largest raw (pre-COBS) frame that always fits in [`MAX_FRAME`] encoded bytes, whatever its
/// content, bytes.
pub const MAX_RAW: usize = max_raw_for(MAX_FRAME);

/// The CRC used on every frame. The encoder and the decoder compute the same CRC with the
/// faster `crc32` module (slice-by-8), checked against this one by its tests.
pub const CRC: Crc<u32> = Crc::<u32>::new(&CRC_32_ISO_HDLC);

/// Why a message could not be encoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EncodeError {
    /// The message does not fit in [`MAX_FRAME`] bytes, or the output buffer is too small.
    TooLarge,
}

/// Encodes `msg` from `board_id` with sequence number `seq` into `out` as a complete frame
/// (COBS bytes and the trailing `0x00`); returns the number of bytes written.
///
/// The frame is built in place in `out`: postcard writes the body behind the header at
/// `out[1..]`, the CRC runs once over the contiguous raw bytes, and COBS replaces each zero
/// in place. Below [`SHORT_RAW_MAX`] raw bytes (every streamed message: Command, Telemetry,
/// Diagnostics) COBS adds exactly one code byte, in `out[0]`; a longer frame (a Configure)
/// first moves its raw bytes right by the code bytes its 254-byte runs add. One serializer
/// for every frame length keeps one copy of the message code in a board's flash.
/// Fails with [`EncodeError::TooLarge`] if the frame would exceed `out` or [`MAX_FRAME`];
/// `out` holds garbage then.
pub fn encode<M: Serialize + ?Sized>(
    board_id: u8,
    seq: u32,
    msg: &M,
    out: &mut [u8],
) -> Result<usize, EncodeError> {
    let limit = out.len().min(MAX_FRAME);
    let out = &mut out[..limit];
    // Body bytes available: the first code byte, header, CRC and delimiter take the rest.
    let body_cap = limit
        .checked_sub(1 + HEADER_LEN + CRC_LEN + 1)
        .ok_or(EncodeError::TooLarge)?;
    let (head, rest) = out.split_at_mut(1 + HEADER_LEN);
    let seq = seq.to_le_bytes();
    head[1..].copy_from_slice(&[PROTOCOL_VERSION, board_id, seq[0], seq[1], seq[2], seq[3]]);
    let body = InPlace {
        buf: &mut rest[..body_cap],
        len: 0,
    };
    let body_len = postcard::serialize_with_flavor(msg, body).map_err(|_| EncodeError::TooLarge)?;
    let covered_end = 1 + HEADER_LEN + body_len;
    let crc = crc32::checksum(&out[1..covered_end]);
    let raw_end = covered_end + CRC_LEN;
    out[covered_end..raw_end].copy_from_slice(&crc.to_le_bytes());
    let end = if raw_end - 1 <= SHORT_RAW_MAX {
        cobs_in_place(&mut out[..raw_end]);
        raw_end
    } else {
        cobs_long_in_place(out, raw_end)?
    };
    out[end] = 0;
    Ok(end + 1)
}

/// Largest raw frame (header, body, CRC) whose COBS encoding is the raw bytes behind one code
/// byte, bytes. Below 254 raw bytes no COBS run can reach 254, so COBS adds exactly one code
/// byte in front and the raw bytes keep their offsets (shifted by one).
pub const SHORT_RAW_MAX: usize = 253;

/// COBS-encodes in place the raw bytes `out[1..raw_end]` (any number of them) the way the
/// `cobs` crate does; returns the encoding's end (where the delimiter goes), or
/// [`EncodeError::TooLarge`] if the encoding and the delimiter do not fit in `out`.
///
/// Every 254 bytes without a zero end a block of their own (code 0xFF) and the next block
/// needs a code byte of its own (unless the frame ends there): so first count those blocks,
/// move the raw bytes right by as many bytes, then encode forward from `out[0]`, which
/// never writes past the byte it reads.
#[cold]
#[inline(never)]
fn cobs_long_in_place(out: &mut [u8], raw_end: usize) -> Result<usize, EncodeError> {
    let raw_len = raw_end - 1;
    let mut run = 0;
    let mut extra = 0;
    for (k, &b) in out[1..raw_end].iter().enumerate() {
        run = if b == 0 { 0 } else { run + 1 };
        if run == 254 {
            run = 0;
            // A new code byte only if more bytes follow.
            extra += usize::from(k + 1 < raw_len);
        }
    }
    let end = 1 + raw_len + extra;
    if end >= out.len() {
        return Err(EncodeError::TooLarge);
    }
    out.copy_within(1..raw_end, 1 + extra);
    let mut code_at = 0;
    let mut code = 1u8;
    let mut dest = 1;
    for read in 1 + extra..end {
        let b = out[read];
        if b == 0 {
            out[code_at] = code;
            code_at = dest;
            dest += 1;
            code = 1;
        } else {
            out[dest] = b;
            dest += 1;
            code += 1;
            if code == 0xFF && read + 1 < end {
                out[code_at] = code;
                code_at = dest;
                dest += 1;
                code = 1;
            }
        }
    }
    out[code_at] = code;
    debug_assert_eq!(dest, end);
    Ok(end)
}

/// COBS-encodes in place the raw bytes `buf[1..]` (fewer than 254 of them), `buf[0]` being
/// the spare slot for the first code byte: every zero becomes the distance to the next zero
/// (or to the end), and `buf[0]` the distance to the first.
///
/// Four bytes at a time: a word with no zero byte (the common case in float-heavy frames) is
/// skipped with one test, and in a word with zeros only the zeros are visited.
fn cobs_in_place(buf: &mut [u8]) {
    debug_assert!(buf.len() <= SHORT_RAW_MAX + 1);
    let len = buf.len();
    let mut code_at = 0;
    let mut i = 1;
    while let Some(Ok(bytes)) = buf.get(i..i + 4).map(<[u8; 4]>::try_from) {
        let word = u32::from_le_bytes(bytes);
        // Bit 7 of each zero byte of `word` and no other bit (no carry crosses a byte).
        let mut zeros = !(((word & 0x7F7F_7F7F) + 0x7F7F_7F7F) | word | 0x7F7F_7F7F);
        while zeros != 0 {
            let j = i + (zeros.trailing_zeros() / 8) as usize;
            buf[code_at] = (j - code_at) as u8;
            code_at = j;
            zeros &= zeros - 1;
        }
        i += 4;
    }
    for j in i..len {
        if buf[j] == 0 {
            buf[code_at] = (j - code_at) as u8;
            code_at = j;
        }
    }
    buf[code_at] = (len - code_at) as u8;
}

/// postcard output flavor of the in-place path: a plain slice, but short writes (varints,
/// floats: 1 to 5 bytes) are stored with fixed-size copies rather than a `memcpy` call.
struct InPlace<'a> {
    buf: &'a mut [u8],
    len: usize,
}

impl postcard::ser_flavors::Flavor for InPlace<'_> {
    type Output = usize;

    #[inline(always)]
    fn try_push(&mut self, data: u8) -> postcard::Result<()> {
        let slot = self
            .buf
            .get_mut(self.len)
            .ok_or(postcard::Error::SerializeBufferFull)?;
        *slot = data;
        self.len += 1;
        Ok(())
    }

    #[inline(always)]
    fn try_extend(&mut self, data: &[u8]) -> postcard::Result<()> {
        let end = self.len + data.len();
        let dst = self
            .buf
            .get_mut(self.len..end)
            .ok_or(postcard::Error::SerializeBufferFull)?;
        match data.len() {
            1 => copy_n::<1>(dst, data),
            2 => copy_n::<2>(dst, data),
            3 => copy_n::<3>(dst, data),
            4 => copy_n::<4>(dst, data),
            5 => copy_n::<5>(dst, data),
            _ => dst.copy_from_slice(data),
        }
        self.len = end;
        Ok(())
    }

    fn finalize(self) -> postcard::Result<usize> {
        Ok(self.len)
    }
}

/// Copies the first `N` bytes of `src` to `dst` (both at least `N` long) with a copy of
/// known size, which compiles to a few loads and stores.
#[inline(always)]
fn copy_n<const N: usize>(dst: &mut [u8], src: &[u8]) {
    dst[..N].copy_from_slice(&src[..N]);
}

/// Encodes frames for one board id and numbers them: the sequence number starts at the
/// value given and goes up by one (wrapping) for every frame that was encoded.
#[derive(Debug, Clone)]
pub struct Encoder {
    board_id: u8,
    next_seq: u32,
}

impl Encoder {
    /// An encoder for frames from (or to) `board_id` whose first frame has sequence number
    /// `first_seq`.
    pub const fn new(board_id: u8, first_seq: u32) -> Self {
        Self {
            board_id,
            next_seq: first_seq,
        }
    }

    /// The board id in every header this encoder writes.
    pub const fn board_id(&self) -> u8 {
        self.board_id
    }

    /// The sequence number the next encoded frame will carry.
    pub const fn next_seq(&self) -> u32 {
        self.next_seq
    }

    /// Encodes `msg` into `out` with the next sequence number (see [`encode`]); the number
    /// is used up only if encoding succeeded. Returns the frame length in bytes and the
    /// sequence number it carries.
    pub fn encode<M: Serialize + ?Sized>(
        &mut self,
        msg: &M,
        out: &mut [u8],
    ) -> Result<(usize, u32), EncodeError> {
        let seq = self.next_seq;
        let n = encode(self.board_id, seq, msg, out)?;
        self.next_seq = seq.wrapping_add(1);
        Ok((n, seq))
    }
}

/// Largest COBS encoding of `n` raw bytes (without the delimiter).
pub const fn cobs_max_len(n: usize) -> usize {
    cobs::max_encoding_length(n)
}

/// Largest raw length whose worst-case COBS encoding plus the delimiter fits in `frame`
/// bytes (0 if none does).
pub const fn max_raw_for(frame: usize) -> usize {
    if frame < 2 {
        return 0;
    }
    // COBS adds one code byte per started 254 raw bytes: frame - 1 >= r + ceil(r / 254).
    let budget = frame - 1;
    // A first guess within a byte or two of the answer, then exact.
    let mut raw = budget - budget.div_ceil(255);
    while raw > 0 && cobs_max_len(raw) > budget {
        raw -= 1;
    }
    while cobs_max_len(raw + 1) <= budget {
        raw += 1;
    }
    raw
}

#[cfg(test)]
mod tests {
    use super::{cobs_in_place, SHORT_RAW_MAX};
    use proptest::prelude::*;

    proptest! {
        /// The in-place encoder gives the `cobs` crate's bytes for every raw frame it takes,
        /// zero-heavy and zero-free ones included.
        #[test]
        fn in_place_cobs_matches_the_cobs_crate(
            raw in proptest::collection::vec(prop_oneof![Just(0u8), any::<u8>(), 1u8..], 0..=SHORT_RAW_MAX)
        ) {
            let mut reference = [0u8; SHORT_RAW_MAX + 2];
            let n = cobs::encode(&raw, &mut reference);
            let mut buf = [0u8; SHORT_RAW_MAX + 1];
            buf[1..=raw.len()].copy_from_slice(&raw);
            cobs_in_place(&mut buf[..=raw.len()]);
            prop_assert_eq!(n, raw.len() + 1);
            prop_assert_eq!(&buf[..=raw.len()], &reference[..n]);
        }
    }
}
