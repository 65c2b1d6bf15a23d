//! Whether the servo task is still running, as the current-loop interrupt sees it.
//!
//! The servo (priority 2) is pended by the current loop (priority 3) every `divider` PWM
//! periods and marks each tick with [`ServoHeartbeat::servo_ran`]. If it has not run for
//! [`SERVO_PERIODS_ALLOWED`] servo periods, the current loop treats the servo as stalled: it
//! holds the power stage off (the servo's command is stale) and stops feeding the
//! independent watchdog, which then resets the chip (see [`crate::watchdog`]).

/// Servo periods without a servo tick before the servo counts as stalled. One is normal
/// jitter (the tick runs late in its period), two is an overrun the servo's own loop timer
/// reports; three means it is not coming back.
pub const SERVO_PERIODS_ALLOWED: u32 = 3;

/// Current-loop periods since the servo last ran.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ServoHeartbeat {
    periods_since_servo: u32,
}

impl ServoHeartbeat {
    /// A heartbeat that has just seen the servo (the first tick is `divider` periods away).
    pub const fn new() -> Self {
        Self {
            periods_since_servo: 0,
        }
    }

    /// The servo ran a tick (call under the shared lock, from the servo task).
    #[inline(always)]
    pub fn servo_ran(&mut self) {
        self.periods_since_servo = 0;
    }

    /// Counts one current-loop period with `divider` current-loop periods per servo tick;
    /// returns whether the servo is still alive.
    #[inline(always)]
    pub fn period(&mut self, divider: u32) -> bool {
        self.periods_since_servo = self.periods_since_servo.saturating_add(1);
        let divider = if divider == 0 { 1 } else { divider };
        self.periods_since_servo <= SERVO_PERIODS_ALLOWED.saturating_mul(divider)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn alive_for_the_allowance_then_stalled_until_the_servo_runs() {
        let divider = 20;
        let mut h = ServoHeartbeat::new();
        let alive = (0..200).take_while(|_| h.period(divider)).count() as u32;
        println!("alive for {alive} periods without a servo tick (divider {divider})");
        assert_eq!(alive, SERVO_PERIODS_ALLOWED * divider);
        assert!(!h.period(divider), "stays stalled");
        h.servo_ran();
        assert!(h.period(divider));
    }

    #[test]
    fn a_servo_ticking_every_divider_periods_never_stalls() {
        let mut h = ServoHeartbeat::new();
        for divider in [1, 20, 200] {
            for k in 1..=10 * divider {
                assert!(h.period(divider), "divider {divider}, period {k}");
                if k % divider == 0 {
                    h.servo_ran();
                }
            }
        }
        // A zero divider (never configured so) behaves as 1.
        let mut h = ServoHeartbeat::new();
        assert!(h.period(0));
        for _ in 0..SERVO_PERIODS_ALLOWED {
            h.period(0);
        }
        assert!(!h.period(0));
    }
}
