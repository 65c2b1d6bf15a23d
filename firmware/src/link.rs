//! The board's side of the link: outgoing frame queue.
//!
//! Incoming bytes go through [`protocol::Decoder`] (held by the controller); outgoing
//! messages are encoded whole into [`TxQueue`], a fixed byte ring the board's UART / USB
//! driver drains with [`TxQueue::pop_into`]. A frame that does not fit is dropped whole and
//! counted, never truncated, so the host's decoder never sees half a frame.
//!
//! This is on the servo step's path (a Telemetry frame every tick), so no byte is moved one
//! at a time: a frame is encoded straight into the ring when the free space after the tail
//! is contiguous for [`TX_FRAME_MAX`] bytes (always, while the UART keeps up: an emptied
//! ring restarts at offset 0), otherwise into a stack buffer copied in at most two pieces;
//! [`TxQueue::pop_into`] copies out the ring's (at most two) contiguous halves.

use protocol::ToHost;

/// Capacity of the outgoing byte queue, bytes (about ten 8-joint telemetry frames). A power
/// of two, so ring offsets wrap with a mask.
pub const TX_CAPACITY: usize = 2048;
const _: () = assert!(TX_CAPACITY.is_power_of_two() && TX_CAPACITY >= TX_FRAME_MAX);

/// Largest outgoing frame, bytes. Every [`ToHost`] message with up to
/// [`protocol::MAX_JOINTS`] joints fits (an 8-joint Telemetry frame is about 160 bytes).
pub const TX_FRAME_MAX: usize = 256;

/// Fixed-size FIFO of encoded outgoing frames.
pub struct TxQueue {
    buf: [u8; TX_CAPACITY],
    head: usize,
    len: usize,
    seq: u32,
    dropped: u32,
}

impl Default for TxQueue {
    fn default() -> Self {
        Self::new()
    }
}

impl TxQueue {
    /// An empty queue; the first frame gets sequence number 0.
    pub const fn new() -> Self {
        Self {
            buf: [0; TX_CAPACITY],
            head: 0,
            len: 0,
            seq: 0,
            dropped: 0,
        }
    }

    /// Encodes `msg` from `board_id` with the next sequence number and queues it; returns
    /// whether it was queued (false: no room or too large, counted in [`TxQueue::dropped`]).
    pub fn push(&mut self, board_id: u8, msg: &ToHost) -> bool {
        let free = TX_CAPACITY - self.len;
        let tail = (self.head + self.len) % TX_CAPACITY;
        let queued = if free.min(TX_CAPACITY - tail) >= TX_FRAME_MAX {
            // Room for the largest frame right after the tail: encode in place.
            let slot = &mut self.buf[tail..tail + TX_FRAME_MAX];
            match protocol::encode(board_id, self.seq, msg, slot) {
                Ok(n) => {
                    self.len += n;
                    true
                }
                Err(_) => false,
            }
        } else {
            let mut frame = [0u8; TX_FRAME_MAX];
            match protocol::encode(board_id, self.seq, msg, &mut frame) {
                Ok(n) if n <= free => {
                    self.write_at(tail, &frame[..n]);
                    self.len += n;
                    true
                }
                _ => false,
            }
        };
        // The sequence number advances for dropped frames too, so the host sees the gap.
        self.seq = self.seq.wrapping_add(1);
        if !queued {
            self.dropped = self.dropped.wrapping_add(1);
        }
        queued
    }

    /// Copies `bytes` (no more than the free space) into the ring from offset `at`, wrapping
    /// once at the end.
    fn write_at(&mut self, at: usize, bytes: &[u8]) {
        let first = bytes.len().min(TX_CAPACITY - at);
        let (before_end, after_wrap) = bytes.split_at(first);
        self.buf[at..at + first].copy_from_slice(before_end);
        if !after_wrap.is_empty() {
            self.buf[..after_wrap.len()].copy_from_slice(after_wrap);
        }
    }

    /// Moves up to `out.len()` queued bytes into `out`; returns how many.
    pub fn pop_into(&mut self, out: &mut [u8]) -> usize {
        let mut n = 0;
        // At most two contiguous pieces: up to the ring's end, then from its start.
        for _ in 0..2 {
            let piece = self.peek();
            let k = piece.len().min(out.len() - n);
            out[n..n + k].copy_from_slice(&piece[..k]);
            self.consume(k);
            n += k;
        }
        n
    }

    /// The oldest queued bytes that lie contiguous in the ring (all of them, or those up to
    /// the ring's end): what a DMA transfer sends straight from the queue, with no copy.
    /// They stay queued, and no [`TxQueue::push`] writes over them, until
    /// [`TxQueue::consume`] drops them.
    pub fn peek(&self) -> &[u8] {
        let n = self.len.min(TX_CAPACITY - self.head);
        &self.buf[self.head..self.head + n]
    }

    /// Drops the oldest `n` queued bytes (at most [`TxQueue::pending`]): they were sent.
    pub fn consume(&mut self, n: usize) {
        let n = n.min(self.len);
        self.len -= n;
        // An emptied ring starts over at offset 0, so the next frame is encoded in place.
        self.head = if self.len == 0 {
            0
        } else {
            (self.head + n) % TX_CAPACITY
        };
    }

    /// Bytes waiting to be sent.
    pub fn pending(&self) -> usize {
        self.len
    }

    /// Frames dropped because the queue was full.
    pub fn dropped(&self) -> u32 {
        self.dropped
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use protocol::{Decoder, Pong, ToHost};
    use std::println;

    #[test]
    fn frames_come_out_whole_and_in_order() {
        let mut q = TxQueue::new();
        for nonce in 0..3 {
            assert!(q.push(7, &ToHost::Pong(Pong { nonce, tick: 1 })));
        }
        let mut dec: Decoder<ToHost> = Decoder::new();
        let mut chunk = [0u8; 5];
        let mut seen = [0u32; 3];
        let mut count = 0;
        loop {
            let n = q.pop_into(&mut chunk);
            if n == 0 {
                break;
            }
            dec.feed_slice(&chunk[..n], |r| {
                if let Ok(f) = r {
                    if let ToHost::Pong(p) = f.msg {
                        seen[count] = p.nonce;
                        count += 1;
                        assert_eq!(f.board_id, 7);
                        assert_eq!(f.seq, p.nonce);
                    }
                }
            });
        }
        assert_eq!(count, 3);
        assert_eq!(seen, [0, 1, 2]);
    }

    #[test]
    fn a_full_queue_drops_whole_frames() {
        let mut q = TxQueue::new();
        let mut pushed = 0;
        while q.push(1, &ToHost::Pong(Pong { nonce: 1, tick: 2 })) {
            pushed += 1;
        }
        assert!(pushed > 0);
        assert_eq!(q.dropped(), 1);
        assert!(q.pending() <= TX_CAPACITY);
    }

    /// The ring never empties here, so frames straddle its end and both the in-place and
    /// the stack-buffer paths run; every frame still comes out whole and in order.
    #[test]
    fn frames_survive_wrapping_around_the_ring() {
        let mut q = TxQueue::new();
        let mut dec: Decoder<ToHost> = Decoder::new();
        let mut chunk = [0u8; 37];
        let mut next_nonce = 0u32;
        let mut seen = 0u32;
        let mut wrapped = 0;
        for round in 0..400u32 {
            // Keep roughly 300..1800 bytes queued: push two, pop one chunk (or more).
            for _ in 0..2 {
                if q.pending() < 1800 {
                    assert!(q.push(
                        3,
                        &ToHost::Pong(Pong {
                            nonce: next_nonce,
                            tick: round
                        })
                    ));
                    next_nonce += 1;
                }
            }
            let head_before = q.head;
            let n = q.pop_into(&mut chunk[..(round as usize % 37) + 1]);
            if q.head < head_before && q.pending() > 0 {
                wrapped += 1;
            }
            dec.feed_slice(&chunk[..n], |r| {
                let f = r.expect("a queued frame decodes");
                let ToHost::Pong(p) = f.msg else {
                    panic!("not a Pong: {:?}", f.msg);
                };
                assert_eq!((p.nonce, f.seq), (seen, seen));
                seen += 1;
            });
        }
        while let n @ 1.. = q.pop_into(&mut chunk) {
            dec.feed_slice(&chunk[..n], |r| {
                assert!(r.is_ok());
                seen += 1;
            });
        }
        println!("{seen} frames in order, head wrapped {wrapped} times (want > 0)");
        assert_eq!(seen, next_nonce);
        assert_eq!(q.dropped(), 0);
        assert!(wrapped > 0);
    }

    /// A zero-copy transfer (what the B-G431B-ESC1's DMA does): the peeked bytes stay as
    /// they were while frames keep being pushed, until they are consumed, around the ring's
    /// end too; every frame arrives whole and in order.
    #[test]
    fn peeked_bytes_stay_untouched_until_consumed() {
        let mut q = TxQueue::new();
        let mut dec: Decoder<ToHost> = Decoder::new();
        let (mut next, mut seen, mut partial_peeks) = (0u32, 0u32, 0);
        for round in 0..300u32 {
            let in_flight = std::vec::Vec::from(q.peek());
            if in_flight.len() < q.pending() {
                partial_peeks += 1; // the queued bytes wrap: the rest goes next time
            }
            // While the "DMA" reads, the servo pushes more (so the ring never empties and
            // its head goes round).
            for _ in 0..1 + round % 2 {
                if q.push(
                    5,
                    &ToHost::Pong(Pong {
                        nonce: next,
                        tick: round,
                    }),
                ) {
                    next += 1;
                }
            }
            assert_eq!(
                &q.peek()[..in_flight.len()],
                &in_flight[..],
                "round {round}"
            );
            q.consume(in_flight.len());
            dec.feed_slice(&in_flight, |r| {
                let ToHost::Pong(p) = r.expect("a queued frame decodes").msg else {
                    panic!("not a Pong");
                };
                assert_eq!(p.nonce, seen);
                seen += 1;
            });
        }
        while !q.peek().is_empty() {
            let n = q.peek().len();
            dec.feed_slice(q.peek(), |r| {
                assert!(r.is_ok());
                seen += 1;
            });
            q.consume(n);
        }
        println!("{seen} frames, {partial_peeks} peeks stopped at the ring's end");
        assert_eq!(seen, next);
        assert_eq!(q.dropped(), 0);
        assert!(partial_peeks > 0);
    }
}
