//! The command watchdog: no valid Command for `watchdog_timeout_ms` while energised ⇒ Timeout.
//!
//! Counted in servo ticks, so it is exact in simulation and on QEMU's slow clock alike. A
//! command seen before servo tick `N` makes tick `N + T` the first that expires, where
//! `T = ceil(timeout_ms · servo_hz / 1000)`: Timeout comes at most one servo tick after the
//! timeout has elapsed since the last command.

/// Watchdog state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Watchdog {
    timeout_ticks: u32,
    ticks_since_feed: u32,
}

impl Watchdog {
    /// A watchdog that expires after `timeout_ms` at `servo_hz` (at least one tick).
    pub fn new(timeout_ms: u16, servo_hz: u32) -> Self {
        Self {
            timeout_ticks: timeout_ticks(timeout_ms, servo_hz).max(1),
            ticks_since_feed: 0,
        }
    }

    /// The timeout in servo ticks.
    pub fn timeout_ticks(&self) -> u32 {
        self.timeout_ticks
    }

    /// A valid command (or Arm) arrived.
    pub fn feed(&mut self) {
        self.ticks_since_feed = 0;
    }

    /// One servo tick; returns whether the watchdog has expired.
    pub fn tick(&mut self) -> bool {
        if self.ticks_since_feed >= self.timeout_ticks {
            return true;
        }
        self.ticks_since_feed += 1;
        false
    }
}

/// `ceil(timeout_ms · servo_hz / 1000)` servo ticks, saturating at `u32::MAX`, in 32-bit
/// arithmetic: `servo_hz = 1000·k + r` splits it into `timeout_ms·k` plus
/// `ceil(timeout_ms·r / 1000)`, whose product stays below 2³² (a `u64` division would link
/// the 64-bit division routine, ≈ 1 KB on the Cortex-M4).
fn timeout_ticks(timeout_ms: u16, servo_hz: u32) -> u32 {
    let t = u32::from(timeout_ms);
    let whole = t.saturating_mul(servo_hz / 1000);
    whole.saturating_add((t * (servo_hz % 1000)).div_ceil(1000))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn timeout_ticks_is_the_exact_ceiling() {
        let reference = |t: u16, hz: u32| {
            let exact = (u64::from(t) * u64::from(hz)).div_ceil(1000);
            u32::try_from(exact).unwrap_or(u32::MAX)
        };
        for t in [0, 1, 7, 99, 100, 250, 999, 1000, 1001, 30_000, u16::MAX] {
            for hz in [
                0,
                1,
                333,
                999,
                1000,
                1001,
                2500,
                20_000,
                65_537,
                1 << 31,
                u32::MAX,
            ] {
                assert_eq!(timeout_ticks(t, hz), reference(t, hz), "{t} ms at {hz} Hz");
            }
        }
        assert_eq!(timeout_ticks(u16::MAX, u32::MAX), u32::MAX, "saturates");
    }

    #[test]
    fn expires_exactly_after_the_timeout() {
        let mut w = Watchdog::new(100, 1000);
        assert_eq!(w.timeout_ticks(), 100);
        w.feed();
        let mut first = None;
        for k in 0..200u32 {
            if w.tick() {
                first = Some(k);
                break;
            }
        }
        assert_eq!(first, Some(100));
    }

    #[test]
    fn rounds_up_to_whole_ticks() {
        assert_eq!(Watchdog::new(1, 300).timeout_ticks(), 1);
        assert_eq!(Watchdog::new(10, 150).timeout_ticks(), 2);
    }
}
