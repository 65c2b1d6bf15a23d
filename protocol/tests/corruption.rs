//! Corrupted frames are rejected, never mistaken for another message, and the decoder
//! recovers the next good frame.
//!
//! Each trial sends `P | X' | G1 | G2`: good frames P, G1, G2 around a corrupted copy X' of a
//! sample frame X. The decoder must accept exactly P, G1, G2, bit for bit, and nothing from
//! X'. If the corruption turned X's closing `0x00` into another byte, X' runs into G1 and
//! both are one bad frame: then exactly P and G2 must come through. A corruption that turns
//! a byte into `0x00` splits X' into two bad frames; both must be rejected.

mod common;

use common::*;
use protocol::*;
use serde::Serialize;

/// What a batch of trials did.
#[derive(Default)]
struct Tally {
    tried: u64,
    rejected: u64,
    /// Trials whose corruption hit the delimiter (so G1 was lost with X').
    delimiter_hit: u64,
    /// Counters summed over every trial.
    counters: LinkCounters,
}

impl Tally {
    fn add_counters(&mut self, c: LinkCounters) {
        let t = &mut self.counters;
        t.ok += c.ok;
        t.cobs += c.cobs;
        t.crc += c.crc;
        t.oversize += c.oversize;
        t.version += c.version;
        t.unknown_kind += c.unknown_kind;
        t.malformed += c.malformed;
    }

    fn report(&self, what: &str) {
        let c = &self.counters;
        println!(
            "{what}: {} tried, {} rejected ({} hit the delimiter); rejected frames (pieces included) by cause: \
             crc {}, cobs/short {}, malformed {}, unknown kind {}, version {}, oversize {}",
            self.tried,
            self.rejected,
            self.delimiter_hit,
            c.crc,
            c.cobs,
            c.malformed,
            c.unknown_kind,
            c.version,
            c.oversize
        );
    }
}

/// Runs one trial: `corrupted` is a corrupted copy of a frame, fed between good frames.
fn trial<M>(tally: &mut Tally, corrupted: &[u8], good: &[Frame<M>; 3])
where
    M: MessageSet + Serialize + core::fmt::Debug,
{
    let wires: Vec<Vec<u8>> = good
        .iter()
        .map(|f| frame_of(f.board_id, f.seq, &f.msg))
        .collect();
    let mut stream = wires[0].clone();
    stream.extend_from_slice(corrupted);
    stream.extend_from_slice(&wires[1]);
    stream.extend_from_slice(&wires[2]);

    let delimiter_intact = corrupted.last() == Some(&0);
    let expected: Vec<&Frame<M>> = if delimiter_intact {
        good.iter().collect()
    } else {
        vec![&good[0], &good[2]]
    };

    let mut dec = Decoder::<M>::new();
    let got = accepted(decode_all(&mut dec, &stream));
    let as_expected =
        got.len() == expected.len() && got.iter().zip(&expected).all(|(g, e)| same_frame(g, e));
    assert!(
        as_expected,
        "corrupted frame {corrupted:02x?}\naccepted {got:?}\nexpected {expected:?}"
    );
    let c = dec.counters();
    assert_eq!(c.ok as usize, expected.len());
    assert!(
        c.cobs + c.crc + c.malformed + c.unknown_kind + c.version + c.oversize >= 1,
        "the corrupted frame was not counted as rejected: {c:?}"
    );
    tally.tried += 1;
    tally.rejected += 1;
    tally.delimiter_hit += u64::from(!delimiter_intact);
    tally.add_counters(LinkCounters { ok: 0, ..c });
}

/// The good frames around every trial: two copies of `a` and one of `b`, with sequence
/// numbers of their own so that none can be mistaken for another.
fn neighbours<M: Clone>(a: &M, b: &M) -> [Frame<M>; 3] {
    [
        Frame {
            board_id: 1,
            seq: 100,
            msg: a.clone(),
        },
        Frame {
            board_id: 1,
            seq: 101,
            msg: b.clone(),
        },
        Frame {
            board_id: 1,
            seq: 102,
            msg: a.clone(),
        },
    ]
}

fn flip_every_bit<M>(tally: &mut Tally, samples: &[M])
where
    M: MessageSet + Serialize + Clone + core::fmt::Debug,
{
    for (i, msg) in samples.iter().enumerate() {
        let wire = frame_of(3, 7, msg);
        let good = neighbours(msg, &samples[(i + 1) % samples.len()]);
        for bit in 0..wire.len() * 8 {
            let mut corrupted = wire.clone();
            corrupted[bit / 8] ^= 1 << (bit % 8);
            trial(tally, &corrupted, &good);
        }
    }
}

#[test]
fn every_single_bit_flip_is_rejected() {
    let mut tally = Tally::default();
    flip_every_bit(&mut tally, &to_board_samples());
    flip_every_bit(&mut tally, &to_host_samples());
    tally.report("single-bit flips (every bit of one frame per variant, delimiter included)");
    let bits: usize = to_board_samples()
        .iter()
        .map(|m| frame_of(3, 7, m).len() * 8)
        .sum::<usize>()
        + to_host_samples()
            .iter()
            .map(|m| frame_of(3, 7, m).len() * 8)
            .sum::<usize>();
    assert_eq!(tally.tried, bits as u64);
    assert_eq!(tally.rejected, tally.tried);
}

/// A burst of `len_bits` bits starting at `start_bit`, first and last bit flipped, the bits
/// between random (the usual definition of a burst error).
fn burst(rng: &mut SplitMix64, wire: &mut [u8], start_bit: usize, len_bits: usize) {
    for k in 0..len_bits {
        let flip = k == 0 || k == len_bits - 1 || rng.next_u64() & 1 == 1;
        if flip {
            let bit = start_bit + k;
            wire[bit / 8] ^= 1 << (bit % 8);
        }
    }
}

fn random_bursts<M>(tally: &mut Tally, samples: &[M], rng: &mut SplitMix64, per_frame: usize)
where
    M: MessageSet + Serialize + Clone + core::fmt::Debug,
{
    for (i, msg) in samples.iter().enumerate() {
        let wire = frame_of(3, 7, msg);
        let good = neighbours(msg, &samples[(i + 1) % samples.len()]);
        let bits = wire.len() * 8;
        for _ in 0..per_frame {
            let mut corrupted = wire.clone();
            let len_bits = rng.range(2, 64.min(bits));
            let start = rng.range(0, bits - len_bits);
            burst(rng, &mut corrupted, start, len_bits);
            trial(tally, &corrupted, &good);
        }
    }
}

#[test]
fn random_burst_errors_are_rejected() {
    let mut rng = SplitMix64(0x4850_4D5F_4255_5253); // seed: "HPM_BURS"
    let mut tally = Tally::default();
    random_bursts(&mut tally, &to_board_samples(), &mut rng, 2000);
    random_bursts(&mut tally, &to_host_samples(), &mut rng, 2000);
    tally.report("random bursts of 2..=64 bits (seeded)");
    assert_eq!(tally.tried, 19 * 2000);
    assert_eq!(tally.rejected, tally.tried);
}

/// A run of bytes replaced by random bytes (a line glitch, a collision on a shared bus).
#[test]
fn random_byte_overwrites_are_rejected() {
    let mut rng = SplitMix64(0x4850_4D5F_4259_5445); // seed: "HPM_BYTE"
    let mut tally = Tally::default();
    let mut run = |tally: &mut Tally, wire: Vec<u8>, check: &mut dyn FnMut(&mut Tally, &[u8])| {
        for _ in 0..1000 {
            let mut corrupted = wire.clone();
            let n = rng.range(1, 16.min(wire.len()));
            let at = rng.range(0, wire.len() - n);
            for b in &mut corrupted[at..at + n] {
                *b = rng.next_u64() as u8;
            }
            if corrupted != wire {
                check(tally, &corrupted);
            }
        }
    };
    let board = to_board_samples();
    for (i, msg) in board.iter().enumerate() {
        let good = neighbours(msg, &board[(i + 1) % board.len()]);
        run(&mut tally, frame_of(3, 7, msg), &mut |t, c| {
            trial(t, c, &good)
        });
    }
    let host = to_host_samples();
    for (i, msg) in host.iter().enumerate() {
        let good = neighbours(msg, &host[(i + 1) % host.len()]);
        run(&mut tally, frame_of(3, 7, msg), &mut |t, c| {
            trial(t, c, &good)
        });
    }
    tally.report("random overwrites of 1..=16 bytes (seeded)");
    assert!(tally.tried > 10_000);
    assert_eq!(tally.rejected, tally.tried);
}
