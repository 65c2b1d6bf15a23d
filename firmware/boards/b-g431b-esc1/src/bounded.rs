//! Bounded busy-waits for start-up: every wait on a hardware flag (flash latency, PLL lock,
//! clock switch, ADC calibration and ready, the first current-sense samples) gives up after a
//! stated number of polls and returns [`TimedOut`], which the caller turns into a reported
//! fault (power stage kept off) instead of hanging with the watchdog not yet running.
//!
//! Polls, not time: the clock is what some of these waits bring up, so no timer can be
//! trusted yet. Each caller states the poll bound and what it is at the slowest clock.

/// A bounded wait ran out of polls before its condition held.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(target_arch = "arm", derive(defmt::Format))]
pub struct TimedOut;

/// Polls `ready` up to `polls` times; `Ok(n)` with the number of polls it took (≥ 1), or
/// [`TimedOut`] when it never held. `polls = 0` fails without polling.
#[inline]
pub fn wait_until(polls: u32, mut ready: impl FnMut() -> bool) -> Result<u32, TimedOut> {
    let mut n = 0;
    while n < polls {
        n += 1;
        if ready() {
            return Ok(n);
        }
    }
    Err(TimedOut)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn returns_at_the_poll_the_condition_holds() {
        let mut k = 0;
        let got = wait_until(100, || {
            k += 1;
            k == 7
        });
        assert_eq!(got, Ok(7));
    }

    #[test]
    fn gives_up_after_exactly_the_bound() {
        let mut polled = 0u32;
        let got = wait_until(1000, || {
            polled += 1;
            false
        });
        assert_eq!(got, Err(TimedOut));
        assert_eq!(polled, 1000, "polls the condition exactly `polls` times");
        assert_eq!(wait_until(0, || true), Err(TimedOut));
    }
}
