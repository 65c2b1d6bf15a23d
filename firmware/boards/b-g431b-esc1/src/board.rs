//! What the B-G431B-ESC1 is: clocks, pin map, timer and link settings, in one place.
//!
//! Sources for the pin map (UM2516 is ST's user manual for the kit; the other two are public
//! board ports that drive the same pins and agree with each other):
//! - UM2516 §6 (hardware layout; the pin table of the STM32G431CB), as reproduced by
//! - Apache NuttX `boards/arm/stm32/b-g431b-esc1` (`include/board.h`, `src/stm32_foc.c`) and
//! - the FOC-Stim / SimpleFOC B-G431B-ESC1 ports (`bsp_g431b_esc1.cpp`).
//!
//! | signal | pin | peripheral |
//! |---|---|---|
//! | phase U high / low | PA8 / PC13 | TIM1_CH1 (AF6) / TIM1_CH1N (AF4) |
//! | phase V high / low | PA9 / PA12 | TIM1_CH2 (AF6) / TIM1_CH2N (AF6) |
//! | phase W high / low | PA10 / PB15 | TIM1_CH3 (AF6) / TIM1_CH3N (AF4) |
//! | current U (shunt +, −) | PA1, PA3 | OPAMP1 VINP0, VINM0 → ADC1 IN13 (internal) |
//! | current V (shunt +, −) | PA7, PA5 | OPAMP2 VINP0, VINM0 → ADC2 IN16 (internal) |
//! | current W (shunt +, −) | PB0, PB2 | OPAMP3 VINP0, VINM0 → ADC2 IN18 (internal) |
//! | bus voltage (÷ (169 k + 18 k)/18 k) | PA0 | ADC1 IN1 |
//! | board NTC (10 k, 4.7 k to GND) | PB14 | ADC1 IN5 |
//! | link to the ST-LINK virtual COM port | PB3 TX / PB4 RX | USART2 (AF7) |
//! | encoder A+ / B+ / Z+ (hall/encoder pads) | PB6 / PB7 / PB8 | TIM4 CH1 / CH2 / CH3 (AF2) |
//! | user LED (green, LD2) | PC6 | GPIO out |
//! | user button (SW1) | PC10 | GPIO in |
//!
//! The two L6387ED gate drivers have no enable and no fault pin on this board: their inputs
//! are TIM1's outputs, so "gate enable" is TIM1's main output enable (MOE) and the only
//! power-stage faults the firmware can sense are over-temperature on the NTC and a broken
//! current-sense front end (see [`crate::scaling`]).
//!
//! Not confirmed against the schematic (MB1419) from here: the NTC's B constant, the AF
//! numbers of PB6/PB7/PB8 for TIM4 (AF2 per the STM32G431 datasheet table) and whether PB8
//! (also BOOT0) has a pull-down; see docs/flashing.md.

/// Core, AHB, APB1 and APB2 clock after [`crate`] start-up, Hz (HSE 8 MHz → PLL 340 MHz / 2).
pub const SYSCLK_HZ: u32 = 170_000_000;
/// The on-board crystal (NuttX board.h: "8 MHz, Y2 on board"), Hz.
pub const HSE_HZ: u32 = 8_000_000;

/// PWM (and current-loop) frequency, Hz.
pub const PWM_HZ: u32 = 20_000;
/// TIM1 auto-reload for centre-aligned counting at [`PWM_HZ`]: the counter goes 0 → ARR → 0
/// once per period, so the period is 2·ARR timer ticks.
pub const TIM1_ARR: u16 = (SYSCLK_HZ / (2 * PWM_HZ)) as u16;
/// Dead time inserted between a phase's high- and low-side switches, ns (NuttX uses 500 ns
/// for this board's L6387ED + STL180N6F7 stage).
pub const DEAD_TIME_NS: u32 = 500;
/// How many timer ticks before the counter's top the ADC is triggered. At the top all three
/// low-side switches are on (PWM mode 1: high side on while CNT < CCR), which is where a
/// low-side shunt carries the phase current; the lead centres the 6.5-cycle sampling window
/// (6.5 ADC clocks at 42.5 MHz = 26 timer ticks) on the top.
pub const ADC_TRIGGER_LEAD_TICKS: u16 = 13;
/// Largest duty the power stage is given: the low side must stay on long enough around the
/// top for the shunt to settle and be sampled (FOC-Stim measured 1.3 µs of settling), and the
/// L6387ED's bootstrap capacitor needs the low side to recharge.
/// The current loop takes it through `PhasePwm::DUTY_MAX` and limits its voltage to
/// modulation `2·0.94 − 1 = 0.88` of the circle, reporting `voltage_limited` there.
pub const DUTY_MAX: f32 = 0.94;

/// TIM1_BDTR.BK2F, the digital filter on break input 2 (the comparator over-current trip):
/// 0b1000 samples at f_DTS/8 and needs 6 equal samples, 282 ns at 170 MHz (CKD = 0, so
/// f_DTS is the timer clock; [`break_filter_ns`]). Long enough to ride through the ringing
/// of a switching edge, short next to the 500 ns dead time; not tuned on hardware.
pub const BREAK2_FILTER: u8 = 0b1000;

/// How long a break input must stay active before it acts, for a BKF / BK2F `code` at
/// `timer_hz` (f_DTS = timer clock), ns; 0 for no filter (RM0440 §28.6.20, TIMx_BDTR).
pub const fn break_filter_ns(code: u8, timer_hz: u32) -> u32 {
    // (divider of f_DTS, samples) for codes 0..=15.
    const TABLE: [(u32, u32); 16] = [
        (1, 0),
        (1, 2),
        (1, 4),
        (1, 8),
        (2, 6),
        (2, 8),
        (4, 6),
        (4, 8),
        (8, 6),
        (8, 8),
        (16, 5),
        (16, 6),
        (16, 8),
        (32, 5),
        (32, 6),
        (32, 8),
    ];
    let (div, n) = TABLE[(code & 0xF) as usize];
    ((div as u64 * n as u64 * 1_000_000_000) / timer_hz as u64) as u32
}

/// Servo (joint controller) rate the board starts with, Hz; Configure may change it.
pub const SERVO_HZ_DEFAULT: u32 = 1_000;

/// The board id of a never-configured board (stored settings replace it; see
/// `firmware::settings`). The link baud rate, encoder counts and direction come from the
/// stored settings too (`firmware::settings::DEFAULT_BAUD`, `DEFAULT_ENCODER_COUNTS`, +1).
pub const FACTORY_BOARD_ID: u8 = 1;
/// Counts of slack allowed between successive index pulses before the encoder is declared
/// broken (edge jitter between Z and A/B is one or two counts).
pub const ENCODER_INDEX_TOLERANCE: u32 = 4;

/// Board over-temperature threshold on the NTC, °C.
pub const OVER_TEMPERATURE_C: f32 = 85.0;
/// How many consecutive current-loop samples above the threshold trip the fault (1 ms).
pub const OVER_TEMPERATURE_SAMPLES: u16 = 20;

/// Current-loop periods averaged for the current-sense offsets at boot (power stage off).
pub const OFFSET_CALIBRATION_SAMPLES: u32 = 2048;

/// The TIM1 dead-time generator value (BDTR.DTG) for `ns` nanoseconds at `timer_hz`, rounded
/// up, using the four ranges of RM0440 §28.6.20; saturates at the longest dead time.
pub const fn dead_time_dtg(ns: u32, timer_hz: u32) -> u8 {
    // ticks of t_DTS (= timer clock, CKD = 0), rounded up.
    let ticks = (ns as u64 * timer_hz as u64).div_ceil(1_000_000_000);
    let ticks = ticks as u32;
    if ticks <= 127 {
        ticks as u8
    } else if ticks <= 2 * (64 + 63) {
        // DTG = 10xx_xxxx: (64 + DTG[5:0]) · 2 · t_DTS
        let n = ticks.div_ceil(2) - 64;
        0b1000_0000 | n as u8
    } else if ticks <= 8 * (32 + 31) {
        // DTG = 110x_xxxx: (32 + DTG[4:0]) · 8 · t_DTS
        let n = ticks.div_ceil(8);
        let n = n.saturating_sub(32);
        0b1100_0000 | n as u8
    } else if ticks <= 16 * (32 + 31) {
        // DTG = 111x_xxxx: (32 + DTG[4:0]) · 16 · t_DTS
        let n = ticks.div_ceil(16);
        let n = n.saturating_sub(32);
        0b1110_0000 | n as u8
    } else {
        0xFF
    }
}

/// The dead time a DTG value really gives at `timer_hz`, ns (the inverse of [`dead_time_dtg`]).
pub const fn dead_time_ns(dtg: u8, timer_hz: u32) -> u32 {
    let ticks = if dtg & 0x80 == 0 {
        dtg as u32
    } else if dtg & 0xC0 == 0x80 {
        (64 + (dtg & 0x3F) as u32) * 2
    } else if dtg & 0xE0 == 0xC0 {
        (32 + (dtg & 0x1F) as u32) * 8
    } else {
        (32 + (dtg & 0x1F) as u32) * 16
    };
    ((ticks as u64 * 1_000_000_000) / timer_hz as u64) as u32
}

/// USART BRR for `baud` at `clock_hz` with 16× oversampling, rounded to nearest.
pub const fn usart_brr(clock_hz: u32, baud: u32) -> u32 {
    (clock_hz + baud / 2) / baud
}

/// Relative baud-rate error of [`usart_brr`], parts per million.
pub const fn usart_baud_error_ppm(clock_hz: u32, baud: u32) -> u32 {
    let actual = clock_hz / usart_brr(clock_hz, baud);
    let diff = actual.abs_diff(baud);
    ((diff as u64 * 1_000_000) / baud as u64) as u32
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pwm_period_is_20_khz() {
        let hz = SYSCLK_HZ as f64 / (2.0 * TIM1_ARR as f64);
        println!("TIM1 ARR {TIM1_ARR}, PWM {hz} Hz (want 20000)");
        assert!((hz - 20_000.0).abs() < 1.0);
    }

    #[test]
    fn dead_time_is_at_least_the_request_and_close_to_it() {
        for ns in [100, 300, 500, 800, 1500, 3000, 5000] {
            let dtg = dead_time_dtg(ns, SYSCLK_HZ);
            let got = dead_time_ns(dtg, SYSCLK_HZ);
            println!("{ns} ns → DTG {dtg:#04x} → {got} ns");
            assert!(got + 1 >= ns, "{got} < {ns}");
            assert!(got <= ns + 100, "{got} ≫ {ns}");
        }
        assert_eq!(dead_time_dtg(500, SYSCLK_HZ), 85);
    }

    #[test]
    fn break_filter_rides_through_edges_and_stays_short() {
        let ns = break_filter_ns(BREAK2_FILTER, SYSCLK_HZ);
        println!("BK2F {BREAK2_FILTER:#06b}: {ns} ns");
        assert_eq!(ns, 282);
        assert!(ns < DEAD_TIME_NS);
        assert_eq!(break_filter_ns(0, SYSCLK_HZ), 0);
        assert_eq!(break_filter_ns(0b1111, SYSCLK_HZ), 1505);
        assert!(break_filter_ns(0b1001, SYSCLK_HZ) > ns);
    }

    #[test]
    fn the_default_link_baud_divides_exactly() {
        let baud = firmware::settings::DEFAULT_BAUD;
        let brr = usart_brr(SYSCLK_HZ, baud);
        let err = usart_baud_error_ppm(SYSCLK_HZ, baud);
        println!("BRR {brr}, error {err} ppm (bound 10000)");
        assert_eq!(brr, 85);
        assert_eq!(err, 0);
        assert!(usart_baud_error_ppm(SYSCLK_HZ, 3_000_000) < 10_000);
    }

    #[test]
    fn adc_trigger_is_inside_the_period() {
        const { assert!(ADC_TRIGGER_LEAD_TICKS < TIM1_ARR / 10) };
        // The low-side on-time around the top at DUTY_MAX must cover the lead + sampling.
        let low_side_ticks = (1.0 - DUTY_MAX) * TIM1_ARR as f32;
        println!("low-side ticks each side of the top at DUTY_MAX: {low_side_ticks} (need > 26 + dead time)");
        let dead_ticks = DEAD_TIME_NS as f32 * 1e-9 * SYSCLK_HZ as f32;
        assert!(low_side_ticks > 26.0 + dead_ticks + ADC_TRIGGER_LEAD_TICKS as f32);
    }
}
