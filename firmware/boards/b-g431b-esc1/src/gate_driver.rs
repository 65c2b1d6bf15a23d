//! Power-stage fault sensing. The L6387ED drivers have no fault output on this board, so what
//! the control core sees is the board's own protection: over-temperature on the NTC
//! (debounced, with hysteresis; the core's distinct OverTemperature fault) and, as the "gate
//! driver fault", a start-up check that failed (implausible current-sense offsets or
//! over-current comparator inputs, an ADC, DAC, clock or watchdog set-up that timed out).

use crate::board::{OVER_TEMPERATURE_C, OVER_TEMPERATURE_SAMPLES};
use crate::scaling;

/// Board-protection state, updated from the NTC reading every current-loop period.
pub struct PowerStageMonitor {
    trip_raw: u16,
    clear_raw: u16,
    above: u16,
    over_temperature: bool,
    start_up_failed: bool,
}

impl PowerStageMonitor {
    /// Trips at [`OVER_TEMPERATURE_C`], clears 10 °C below it.
    pub fn new() -> Self {
        Self {
            trip_raw: scaling::ntc_raw_at(OVER_TEMPERATURE_C),
            clear_raw: scaling::ntc_raw_at(OVER_TEMPERATURE_C - 10.0),
            above: 0,
            over_temperature: false,
            start_up_failed: false,
        }
    }

    /// Marks the board unusable after a failed start-up check (reported as a fault until
    /// reset).
    pub fn set_start_up_failed(&mut self) {
        self.start_up_failed = true;
    }

    /// Feeds one NTC reading (counts); returns whether the stage is over temperature.
    #[inline(always)]
    pub fn update(&mut self, ntc_raw: u16) -> bool {
        // An open NTC reads near 0 (cold); a shorted one near full scale (hot ⇒ trips).
        if ntc_raw >= self.trip_raw {
            if self.above < OVER_TEMPERATURE_SAMPLES {
                self.above += 1;
            } else {
                self.over_temperature = true;
            }
        } else {
            self.above = 0;
            if ntc_raw < self.clear_raw {
                self.over_temperature = false;
            }
        }
        self.over_temperature
    }

    /// Whether a start-up check failed (the stage must not be driven until reset).
    #[inline(always)]
    pub fn start_up_failed(&self) -> bool {
        self.start_up_failed
    }

    /// Whether the over-temperature condition is active.
    pub fn over_temperature(&self) -> bool {
        self.over_temperature
    }
}

impl Default for PowerStageMonitor {
    fn default() -> Self {
        Self::new()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trips_after_the_debounce_and_clears_with_hysteresis() {
        let mut m = PowerStageMonitor::new();
        let hot = scaling::ntc_raw_at(OVER_TEMPERATURE_C + 2.0);
        let warm = scaling::ntc_raw_at(OVER_TEMPERATURE_C - 5.0);
        let cool = scaling::ntc_raw_at(OVER_TEMPERATURE_C - 15.0);
        let mut first = None;
        for k in 0..100 {
            if m.update(hot) && first.is_none() {
                first = Some(k);
            }
        }
        println!("trip after {first:?} hot samples (debounce {OVER_TEMPERATURE_SAMPLES})");
        assert_eq!(first, Some(OVER_TEMPERATURE_SAMPLES as usize));
        assert!(
            m.update(warm),
            "inside the hysteresis band it stays tripped"
        );
        assert!(!m.update(cool));
        // A single noisy sample does not trip.
        assert!(!m.update(hot));
        assert!(!m.update(cool));
        assert!(!m.start_up_failed());
        m.set_start_up_failed();
        assert!(m.start_up_failed());
        assert!(
            !m.update(cool),
            "a failed self-check is not an over-temperature"
        );
    }
}
