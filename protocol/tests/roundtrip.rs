//! Every message round-trips through `encode` and the streaming decoder, bit for bit.

mod common;

use common::*;
use proptest::prelude::*;
use protocol::*;

/// Encodes `msg`, decodes it byte by byte and as one slice, and checks both give the same
/// frame back. Also checks the frame's shape: only its last byte is zero, and it matches the
/// reference one-shot COBS encoding of the raw bytes.
fn round_trip<M>(board_id: u8, seq: u32, msg: M) -> Result<(), TestCaseError>
where
    M: MessageSet + serde::Serialize + core::fmt::Debug,
{
    let wire = frame_of(board_id, seq, &msg);
    prop_assert!(wire.len() <= MAX_FRAME);
    prop_assert_eq!(wire.last(), Some(&0));
    prop_assert!(wire[..wire.len() - 1].iter().all(|&b| b != 0));
    let raw = raw_frame(PROTOCOL_VERSION, board_id, seq, &body_bytes(&msg));
    prop_assert_eq!(
        &wire,
        &cobs_frame(&raw),
        "streamed encoding differs from the reference"
    );

    let expected = Frame { board_id, seq, msg };
    let mut dec = Decoder::<M>::new();
    let mut got = Vec::new();
    for &b in &wire {
        if let Some(r) = dec.feed(b) {
            got.push(r);
        }
    }
    dec.feed_slice(&wire, |r| got.push(r));
    prop_assert_eq!(got.len(), 2);
    for r in got {
        match r {
            Ok(f) => prop_assert!(same_frame(&f, &expected), "{f:?} != {expected:?}"),
            Err(e) => prop_assert!(false, "rejected with {e:?}: {expected:?}"),
        }
    }
    prop_assert_eq!(
        dec.counters(),
        LinkCounters {
            ok: 2,
            ..LinkCounters::default()
        }
    );
    Ok(())
}

proptest! {
    #[test]
    fn every_to_board_message_round_trips(board_id: u8, seq: u32, msg in to_board()) {
        round_trip(board_id, seq, msg)?;
    }

    #[test]
    fn every_to_host_message_round_trips(board_id: u8, seq: u32, msg in to_host()) {
        round_trip(board_id, seq, msg)?;
    }

    /// The header carries no direction: a frame of one direction fed to the other
    /// direction's decoder (an echo) must be rejected by kind or body.
    #[test]
    fn frames_of_the_other_direction_are_rejected(down in to_board(), up in to_host()) {
        let mut board_side = Decoder::<ToBoard>::new();
        let echo = decode_all(&mut board_side, &frame_of(1, 2, &up));
        prop_assert!(echo.iter().all(Result::is_err), "{up:?} decoded as {echo:?}");
        let mut host_side = Decoder::<ToHost>::new();
        let echo = decode_all(&mut host_side, &frame_of(1, 2, &down));
        prop_assert!(echo.iter().all(Result::is_err), "{down:?} decoded as {echo:?}");
    }

    /// Frames back to back, cut into arbitrary chunks, all come out in order.
    #[test]
    fn a_stream_of_frames_survives_any_chunking(
        msgs in prop::collection::vec(to_host(), 1..8),
        cuts in prop::collection::vec(1usize..64, 1..16),
    ) {
        let mut enc = Encoder::new(9, u32::MAX - 2);
        let mut wire = Vec::new();
        let mut buf = [0u8; MAX_FRAME];
        for m in &msgs {
            let (n, _) = enc.encode(m, &mut buf).expect("fits");
            wire.extend_from_slice(&buf[..n]);
        }
        let mut dec = Decoder::<ToHost>::new();
        let mut got = Vec::new();
        let mut rest = &wire[..];
        for &cut in cuts.iter().cycle() {
            if rest.is_empty() {
                break;
            }
            let (chunk, tail) = rest.split_at(cut.min(rest.len()));
            dec.feed_slice(chunk, |r| got.push(r));
            rest = tail;
        }
        let got = accepted(got);
        prop_assert_eq!(got.len(), msgs.len());
        for (i, (f, m)) in got.iter().zip(&msgs).enumerate() {
            prop_assert_eq!(f.seq, (u32::MAX - 2).wrapping_add(i as u32), "seq wraps");
            prop_assert_eq!(f.board_id, 9);
            prop_assert_eq!(body_bytes(&f.msg), body_bytes(m));
        }
    }
}

#[test]
fn encoder_numbers_frames_and_keeps_the_number_on_failure() {
    let mut enc = Encoder::new(4, 10);
    let mut buf = [0u8; MAX_FRAME];
    assert_eq!(enc.encode(&ToBoard::Stop, &mut buf).map(|(_, s)| s), Ok(10));
    let mut tiny = [0u8; 8];
    assert_eq!(
        enc.encode(&ToBoard::Stop, &mut tiny),
        Err(EncodeError::TooLarge)
    );
    assert_eq!(
        enc.next_seq(),
        11,
        "a failed encode does not use up a sequence number"
    );
    assert_eq!(enc.encode(&ToBoard::Stop, &mut buf).map(|(_, s)| s), Ok(11));
    assert_eq!(enc.board_id(), 4);
}

#[test]
fn encode_refuses_short_buffers_without_panicking() {
    let msg = ToBoard::Configure(board_config_sample(8));
    let full = frame_of(1, 1, &msg);
    let mut buf = vec![0u8; full.len()];
    for len in 0..full.len() {
        assert_eq!(
            encode(1, 1, &msg, &mut buf[..len]),
            Err(EncodeError::TooLarge),
            "len {len}"
        );
    }
    assert_eq!(encode(1, 1, &msg, &mut buf), Ok(full.len()));
    assert_eq!(buf, full);
    println!(
        "encode refused every buffer of 0..{} bytes, accepted {}",
        full.len(),
        full.len()
    );
}

#[test]
fn kinds_match_the_message_enums() {
    assert_eq!(<ToBoard as MessageSet>::KINDS, 11);
    assert_eq!(<ToHost as MessageSet>::KINDS, 8);
    assert_eq!(to_board_samples().len(), 11);
    assert_eq!(to_host_samples().len(), 8);
}

/// A message of `len` raw bytes 0xAA (postcard writes a tuple of u8 as the bytes).
struct Blob(usize);

impl serde::Serialize for Blob {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeTuple;
        let mut t = s.serialize_tuple(self.0)?;
        for _ in 0..self.0 {
            t.serialize_element(&0xAAu8)?;
        }
        t.end()
    }
}

/// Raw bytes as postcard writes a tuple of u8: the body verbatim.
struct Bytes(Vec<u8>);

impl serde::Serialize for Bytes {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeTuple;
        let mut t = s.serialize_tuple(self.0.len())?;
        for b in &self.0 {
            t.serialize_element(b)?;
        }
        t.end()
    }
}

proptest! {
    /// Any body, short or long, zero-heavy or zero-free: the frame is exactly the `cobs`
    /// crate's encoding of the raw frame (the in-place encoder's long path moves the raw
    /// bytes and encodes forward over them).
    #[test]
    fn encode_matches_the_reference_for_any_body(
        body in proptest::collection::vec(
            prop_oneof![Just(0u8), 1u8..=255, 1u8..=255, 1u8..=255], 0..1000),
        seq: u32,
    ) {
        let reference = cobs_frame(&raw_frame(PROTOCOL_VERSION, 7, seq, &body));
        let mut out = vec![0x55u8; MAX_FRAME];
        match encode(7, seq, &Bytes(body.clone()), &mut out) {
            Ok(n) => prop_assert_eq!(&out[..n], &reference[..]),
            Err(EncodeError::TooLarge) => prop_assert!(reference.len() > MAX_FRAME),
        }
    }
}

/// Around the MAX_FRAME limit, with raw frames that end in a zero byte (the CRC's last byte)
/// and with an output buffer larger than MAX_FRAME: the frame is either refused or exactly
/// the reference encoding, and never longer than MAX_FRAME.
#[test]
fn encode_never_exceeds_max_frame() {
    let mut out = vec![0u8; 2 * MAX_FRAME];
    let (mut refused, mut fitted) = (0, 0);
    for len in MAX_FRAME - 30..MAX_FRAME {
        let body = vec![0xAA; len];
        // A sequence number whose CRC ends in 0x00, so the raw frame ends in a zero.
        let seq = (0x0101_0101u32..)
            .find(|&s| {
                let raw = raw_frame(PROTOCOL_VERSION, 1, s, &body);
                raw[raw.len() - 1] == 0 && s.to_le_bytes().iter().all(|&b| b != 0)
            })
            .expect("one in 256 sequence numbers qualifies");
        let reference = cobs_frame(&raw_frame(PROTOCOL_VERSION, 1, seq, &body));
        match encode(1, seq, &Blob(len), &mut out) {
            Ok(n) => {
                assert!(n <= MAX_FRAME, "raw {len}: {n} bytes");
                assert_eq!(&out[..n], &reference[..], "raw body {len}");
                fitted += 1;
            }
            Err(EncodeError::TooLarge) => {
                assert!(
                    reference.len() > MAX_FRAME,
                    "body {len} fits but was refused"
                );
                refused += 1;
            }
        }
    }
    println!("near MAX_FRAME: {fitted} frames fitted, {refused} refused (all > {MAX_FRAME} bytes)");
    assert!(fitted > 0 && refused > 0);
}

/// Raw frames with no zero byte across several full 254-byte COBS runs, into an output buffer
/// full of stale bytes: the frame is exactly the reference encoding and ends in its delimiter
/// (the COBS encoder writes a spare code byte past a run that ends the frame).
#[test]
fn encode_handles_full_cobs_runs_over_stale_buffers() {
    let mut checked = 0;
    for len in 230..800 {
        let body = vec![0xAA; len];
        let Some(seq) = (0x0101_0101u32..0x0101_0201).find(|&s| {
            raw_frame(PROTOCOL_VERSION, 1, s, &body)
                .iter()
                .all(|&b| b != 0)
        }) else {
            continue;
        };
        let reference = cobs_frame(&raw_frame(PROTOCOL_VERSION, 1, seq, &body));
        let mut out = vec![0xEE; MAX_FRAME];
        let n = encode(1, seq, &Blob(len), &mut out).expect("fits");
        assert_eq!(&out[..n], &reference[..], "raw body {len}");
        checked += 1;
    }
    println!("{checked} zero-free frames of 240..810 raw bytes matched the reference encoding");
    assert!(checked > 500);
}
