//! A board that goes silent while armed (its transport open: a board rebooting, a pty whose
//! line is dead): the pair stops both arms once the board missed the robot file's
//! `[link] missed_cycles_limit` servo cycles in a row, names the board and the cause, and
//! the time from the board's last frame to every other board reporting Stopped is measured
//! in servo cycles. Shared by the in-process and the pty-subprocess variants.

use host::bilateral::{Bilateral, EngageOptions};
use host::error::HostError;
use host::link::ArmSide;
use protocol::Mode;
use std::time::{Duration, Instant};

/// What [`expect_stop_after_missed_cycles`] measured.
#[derive(Debug, Clone, Copy)]
pub struct LossToStop {
    /// Servo ticks the other boards ran from the last cycle the silent board sent fresh
    /// telemetry in to the cycle that stopped the pair: what the host judges
    /// (`missed_cycles_limit`; on a lockstep rig a cycle is a tick).
    pub missed: u32,
    /// Servo ticks from the silent board's last frame to the cycle the pair stopped in (the
    /// error), on the other boards' ticks: `missed`, plus the ticks by which a starved host
    /// handled that last frame late.
    pub detected: u32,
    /// Servo ticks from its last frame to the last of the other boards' first frames
    /// reporting Stopped.
    pub stopped: u32,
    /// Wall time from the error until every other board was seen Stopped, ms.
    pub stop_wall_ms: f64,
}

impl LossToStop {
    /// Asserts the stop came in the `limit`-th missed cycle (or, on a loaded host, the
    /// next), never earlier in rig time, and that Stop reached the other boards within 3
    /// ticks of it.
    ///
    /// The one tick: the host counts on a servo clock of its own, each board's ticks
    /// aligned to it at the board's first frame (boards boot at different times, so their
    /// tick counts are not comparable). When a loaded host handles frames of neighbouring
    /// ticks out of step, a board's alignment can be one tick off the rig's, and the stop
    /// comes one tick later in rig time (measured once under stress-ng in the pty variant:
    /// 21 ticks of 20; counting from the board's own aligned ticks instead was tried and
    /// stopped one tick early, 19 of 20, without load).
    pub fn assert_within(&self, limit: u32) {
        assert!(
            (limit..=limit + 1).contains(&self.missed),
            "the pair stops in the limit-th missed cycle, not before, at most one tick after: {self:?}"
        );
        assert!(self.detected >= self.missed, "{self:?}");
        assert!(
            (self.detected + 1..=self.detected + 3).contains(&self.stopped),
            "Stop reaches the other boards in the next ticks: {self:?}"
        );
    }
}

/// The latest tick of every board but `arm` board `board`, the largest.
fn others_tick(pair: &Bilateral, arm: ArmSide, board: u8) -> u32 {
    pair.links
        .boards()
        .iter()
        .filter(|s| !(s.arm == arm && s.board == board))
        .filter_map(|s| s.telemetry.as_ref().map(|t| t.tick))
        .max()
        .unwrap_or(0)
}

/// Engages `pair` and runs it until `arm` board `board` (silenced by the rig) stops it;
/// asserts the error names that board and missed cycles, then cycles until every other
/// board reports Stopped, and returns the times.
pub async fn expect_stop_after_missed_cycles(
    pair: &mut Bilateral,
    arm: ArmSide,
    board: u8,
) -> LossToStop {
    // The other boards' tick (the host's servo clock) at the end of the last cycle in which
    // the board's telemetry changed, looked at after every cycle of the safe start and of
    // teleoperation: what the host counts its missed cycles from. (Counting cycles instead
    // differs under load, when a cycle closes by its deadline before the clock moved.)
    let board_tick = |pair: &Bilateral| {
        pair.links
            .boards()
            .iter()
            .find(|s| s.arm == arm && s.board == board)
            .and_then(|s| s.telemetry.as_ref().map(|t| t.tick))
    };
    let mut last_seen = None;
    let mut fresh_at = 0u32;
    let mut count = |pair: &Bilateral| {
        let tick = board_tick(pair);
        if tick != last_seen {
            last_seen = tick;
            fresh_at = others_tick(pair, arm, board);
        }
    };
    let mut err = pair
        .engage_observed(EngageOptions::default(), &mut count)
        .await
        .err();
    for _ in 0..20_000 {
        if err.is_some() {
            break;
        }
        err = pair.cycle().await.err();
        if err.is_none() {
            count(pair);
        }
    }
    let err = err.expect("the silent board must stop teleoperation");
    let missed = others_tick(pair, arm, board).wrapping_sub(fresh_at);
    let at_error = Instant::now();
    println!("stopped by: {err}");
    assert!(
        matches!(&err, HostError::LostWhileArmed { arm: a, board: b, reason }
            if *a == arm && *b == board && reason.contains("servo cycles in a row")),
        "{err}"
    );
    assert!(!pair.is_armed());
    let last = pair
        .links
        .boards()
        .iter()
        .find(|s| s.arm == arm && s.board == board)
        .and_then(|s| s.telemetry.as_ref().map(|t| t.tick))
        .expect("the board reported before it fell silent");
    let detected = others_tick(pair, arm, board).wrapping_sub(last);
    // Every event is looked at: the first frame in which each other board reports Stopped.
    let mut first_stopped: Vec<Option<u32>> = vec![None; pair.links.boards().len()];
    let all = pair
        .links
        .wait_until(Duration::from_secs(60), |l| {
            for (s, first) in l.boards().iter().zip(first_stopped.iter_mut()) {
                if first.is_none() && s.mode() == Some(Mode::Stopped) {
                    *first = s.telemetry.as_ref().map(|t| t.tick);
                }
            }
            l.boards()
                .iter()
                .zip(&first_stopped)
                .all(|(s, f)| (s.arm == arm && s.board == board) || f.is_some())
        })
        .await
        .expect("links after the stop");
    assert!(all, "the other boards did not report Stopped");
    let stopped = first_stopped
        .iter()
        .flatten()
        .map(|t| t.wrapping_sub(last))
        .max()
        .unwrap_or(0);
    LossToStop {
        missed,
        detected,
        stopped,
        stop_wall_ms: at_error.elapsed().as_secs_f64() * 1e3,
    }
}
