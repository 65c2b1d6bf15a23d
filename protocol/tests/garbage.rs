//! Arbitrary input never panics the decoder, it recovers the first good frame after a
//! `0x00`, and each kind of rejection is counted in its own counter.

mod common;

use common::*;
use proptest::prelude::*;
use protocol::frame::MIN_RAW;
use protocol::*;

/// Sum of the rejection counters.
fn rejected(c: &LinkCounters) -> u32 {
    c.cobs + c.crc + c.oversize + c.version + c.unknown_kind + c.malformed
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    /// Garbage, then a delimiter, then a good frame: no panic, every outcome counted, and the
    /// good frame is the last outcome.
    #[test]
    fn any_garbage_then_a_good_frame_is_recovered(
        garbage in prop::collection::vec(any::<u8>(), 0..2500),
        msg in to_board(),
        seq: u32,
    ) {
        let mut dec = Decoder::<ToBoard>::new();
        let mut outcomes = decode_all(&mut dec, &garbage);
        let before = dec.counters();
        prop_assert_eq!((before.ok + rejected(&before)) as usize, outcomes.len());
        outcomes.extend(decode_all(&mut dec, &[0]));
        outcomes.extend(decode_all(&mut dec, &frame_of(5, seq, &msg)));
        let last = outcomes.pop();
        let expected = Frame { board_id: 5, seq, msg };
        match last {
            Some(Ok(f)) => prop_assert!(same_frame(&f, &expected), "{f:?} != {expected:?}"),
            other => prop_assert!(false, "good frame not recovered: {other:?}"),
        }
        let after = dec.counters();
        prop_assert_eq!(after.ok, before.ok + 1);
    }

    /// Garbage mostly made of zeros and small code bytes (COBS-like), into both decoders and
    /// a small decoder that overflows often.
    #[test]
    fn cobs_like_garbage_never_panics(
        garbage in prop::collection::vec(prop_oneof![Just(0u8), 1u8..8, any::<u8>()], 0..600),
    ) {
        let mut down = Decoder::<ToBoard>::new();
        let mut up = Decoder::<ToHost>::new();
        let mut small = Decoder::<ToHost, 16>::new();
        let (mut n_down, mut n_up, mut n_small) = (0u32, 0u32, 0u32);
        down.feed_slice(&garbage, |_| n_down += 1);
        up.feed_slice(&garbage, |_| n_up += 1);
        small.feed_slice(&garbage, |_| n_small += 1);
        for (dec_counters, n) in [(down.counters(), n_down), (up.counters(), n_up), (small.counters(), n_small)] {
            prop_assert_eq!(dec_counters.ok + rejected(&dec_counters), n);
        }
    }
}

#[test]
fn version_mismatch_is_counted_as_version() {
    let body = body_bytes(&ToBoard::Stop);
    let mut dec = Decoder::<ToBoard>::new();
    for version in [0u8, 2, 0xFF] {
        let wire = cobs_frame(&raw_frame(version, 1, 1, &body));
        assert_eq!(
            decode_all(&mut dec, &wire),
            vec![Err(DecodeError::Version(version))]
        );
    }
    assert_eq!(
        dec.counters(),
        LinkCounters {
            version: 3,
            ..LinkCounters::default()
        }
    );
}

#[test]
fn unknown_kinds_are_counted_as_unknown_kind() {
    let mut dec = Decoder::<ToBoard>::new();
    // Kind 11 (one past Home), 200 (a two-byte varint) and u32::MAX (five bytes).
    let kinds: [&[u8]; 3] = [&[11], &[0xC8, 0x01], &[0xFF, 0xFF, 0xFF, 0xFF, 0x0F]];
    for (kind, value) in kinds.iter().zip([11u32, 200, u32::MAX]) {
        let wire = cobs_frame(&raw_frame(PROTOCOL_VERSION, 1, 1, kind));
        assert_eq!(
            decode_all(&mut dec, &wire),
            vec![Err(DecodeError::UnknownKind(value))]
        );
    }
    let mut up = Decoder::<ToHost>::new();
    let wire = cobs_frame(&raw_frame(PROTOCOL_VERSION, 1, 1, &[8]));
    assert_eq!(
        decode_all(&mut up, &wire),
        vec![Err(DecodeError::UnknownKind(8))]
    );
    assert_eq!(
        dec.counters(),
        LinkCounters {
            unknown_kind: 3,
            ..LinkCounters::default()
        }
    );
    assert_eq!(up.counters().unknown_kind, 1);
}

#[test]
fn oversize_frames_are_counted_as_oversize_and_the_next_frame_decodes() {
    let mut dec = Decoder::<ToBoard>::new();
    let good = frame_of(1, 2, &ToBoard::Ping(3));
    // MAX_FRAME COBS bytes fit the buffer (a CRC error); one more is oversize.
    let mut stream = cobs_frame(&[0x55u8; 1019]);
    assert_eq!(stream.len(), MAX_FRAME + 1);
    stream.extend(std::iter::repeat_n(0x55u8, MAX_FRAME + 1));
    stream.push(0);
    stream.extend(std::iter::repeat_n(0xAAu8, 10 * MAX_FRAME));
    stream.push(0);
    stream.extend_from_slice(&good);
    let outcomes = decode_all(&mut dec, &stream);
    assert_eq!(outcomes.len(), 4, "{outcomes:?}");
    assert_eq!(outcomes[0], Err(DecodeError::Crc));
    assert_eq!(outcomes[1], Err(DecodeError::Oversize));
    assert_eq!(outcomes[2], Err(DecodeError::Oversize));
    assert_eq!(
        outcomes[3],
        Ok(Frame {
            board_id: 1,
            seq: 2,
            msg: ToBoard::Ping(3)
        })
    );
    assert_eq!(
        dec.counters(),
        LinkCounters {
            ok: 1,
            crc: 1,
            oversize: 2,
            ..LinkCounters::default()
        }
    );
}

#[test]
fn malformed_bodies_are_counted_as_malformed() {
    let mut dec = Decoder::<ToBoard>::new();
    let mut ping = body_bytes(&ToBoard::Ping(300));
    let bodies: Vec<Vec<u8>> = vec![
        // Trailing byte after a complete message.
        [body_bytes(&ToBoard::Stop), vec![0]].concat(),
        // Truncated message.
        {
            ping.pop();
            ping
        },
        // Command claiming 9 joints (more than MAX_JOINTS), with their bytes present.
        [vec![4, 9], vec![0x11; 9 * 16]].concat(),
        // Arm with a mode index past the last ArmMode.
        vec![2, 4],
        // A kind that is no valid u32 varint.
        vec![0x80, 0x80, 0x80, 0x80, 0x10],
    ];
    for body in &bodies {
        let wire = cobs_frame(&raw_frame(PROTOCOL_VERSION, 1, 1, body));
        assert_eq!(
            decode_all(&mut dec, &wire),
            vec![Err(DecodeError::Malformed)],
            "{body:02x?}"
        );
    }
    assert_eq!(
        dec.counters(),
        LinkCounters {
            malformed: bodies.len() as u32,
            ..LinkCounters::default()
        }
    );
}

#[test]
fn short_and_invalid_cobs_frames_are_counted_as_cobs() {
    let mut dec = Decoder::<ToHost>::new();
    // A code byte pointing past the end of the frame.
    assert_eq!(
        decode_all(&mut dec, &[0x05, 1, 2, 0]),
        vec![Err(DecodeError::Cobs)]
    );
    // Well-formed COBS, CRC right, but one byte too short for header + kind + CRC.
    let short = raw_frame(PROTOCOL_VERSION, 1, 1, &[]);
    assert_eq!(short.len(), MIN_RAW - 1);
    assert_eq!(
        decode_all(&mut dec, &cobs_frame(&short)),
        vec![Err(DecodeError::Cobs)]
    );
    // Every length below MIN_RAW, whatever the bytes.
    for len in 1..MIN_RAW {
        assert_eq!(
            decode_all(&mut dec, &cobs_frame(&vec![7u8; len])),
            vec![Err(DecodeError::Cobs)]
        );
    }
    assert_eq!(
        dec.counters(),
        LinkCounters {
            cobs: 2 + (MIN_RAW as u32 - 1),
            ..LinkCounters::default()
        }
    );
    // Empty frames (delimiters in a row) are not counted at all.
    assert!(decode_all(&mut dec, &[0, 0, 0]).is_empty());
    assert_eq!(rejected(&dec.counters()), 2 + (MIN_RAW as u32 - 1));
}

#[test]
fn reset_drops_a_partial_frame_but_keeps_the_counters() {
    let mut dec = Decoder::<ToBoard>::new();
    let good = frame_of(1, 1, &ToBoard::Stop);
    decode_all(&mut dec, &good);
    decode_all(&mut dec, &good[..5]);
    dec.reset();
    let got = decode_all(&mut dec, &good);
    assert_eq!(
        got,
        vec![Ok(Frame {
            board_id: 1,
            seq: 1,
            msg: ToBoard::Stop
        })]
    );
    assert_eq!(
        dec.counters(),
        LinkCounters {
            ok: 2,
            ..LinkCounters::default()
        }
    );
}
