//! System clock: 170 MHz from the 8 MHz crystal through the PLL, in range-1 boost mode.
//!
//! RM0440 §6.1.5 / §7.2.7: above 150 MHz the core regulator must be in boost mode, the flash
//! needs 4 wait states, and the switch to the PLL goes through AHB/2 for at least 1 µs.
//! If the crystal does not start, the 16 MHz HSI is used instead (same 170 MHz).
//!
//! Every wait is bounded ([`crate::bounded`]); a wait that runs out is a [`ClockError`], the
//! core stays on whatever clock it has (HSI16 at worst) and the caller keeps the power stage
//! off. With the crystal running, the clock security system is switched on (RM0440 Rev 4
//! §7.2.10): if the crystal fails later, the hardware switches SYSCLK to HSI16 (the PLL
//! stops), sends a clock-failure event to TIM1's break input (MOE cleared in hardware) and
//! raises the NMI, whose handler (in `main.rs`) keeps the stage off until the watchdog
//! resets the chip; the next boot finds the crystal dead and runs from HSI16 through the PLL.

use crate::bounded::{wait_until, TimedOut};
use stm32g4::stm32g431::{FLASH, PWR, RCC};

/// A clock start-up step that did not finish within its bound.
#[derive(Debug, Clone, Copy, PartialEq, Eq, defmt::Format)]
pub enum ClockError {
    /// The flash did not take the 4 wait states.
    FlashLatency,
    /// The PLL did not lock (core left on HSI16 at 16 MHz).
    PllLock,
    /// The system clock did not switch to the PLL.
    Switch,
}

/// Polls of FLASH_ACR after setting the latency (it takes effect at once; 1000 is slack).
const FLASH_POLLS: u32 = 1_000;
/// Polls of HSERDY: the crystal starts in ≈ 2 ms; 200 000 polls at 16 MHz are ≈ 60 ms.
const HSE_POLLS: u32 = 200_000;
/// Polls of PLLRDY: the PLL locks in ≈ 40 µs; 100 000 polls at 16 MHz are ≈ 30 ms.
const PLL_POLLS: u32 = 100_000;
/// Polls of SWS after selecting the PLL: a few clock cycles; 10 000 is slack.
const SWITCH_POLLS: u32 = 10_000;

/// Which oscillator feeds the PLL.
#[derive(Debug, Clone, Copy, PartialEq, Eq, defmt::Format)]
pub enum ClockSource {
    /// The 8 MHz crystal (HSE).
    Crystal,
    /// The internal 16 MHz RC oscillator (HSE failed to start).
    Internal,
}

const PLLSRC_HSI16: u32 = 0b10;
const PLLSRC_HSE: u32 = 0b11;
const SW_PLL: u32 = 0b11;
const HPRE_DIV2: u32 = 0b1000;

/// Brings the core to [`crate::board::SYSCLK_HZ`] with AHB, APB1 and APB2 undivided, and
/// turns on the clock security system when the crystal runs.
pub fn init(rcc: &RCC, pwr: &PWR, flash: &FLASH) -> Result<ClockSource, ClockError> {
    rcc.apb1enr1().modify(|_, w| w.pwren().set_bit());
    rcc.apb2enr().modify(|_, w| w.syscfgen().set_bit());
    // Flash: 4 wait states (≤ 170 MHz in boost mode), prefetch and caches on.
    flash
        .acr()
        .modify(|r, w| unsafe { w.bits((r.bits() & !0xF) | 4 | (1 << 8) | (1 << 9) | (1 << 10)) });
    wait_until(FLASH_POLLS, || flash.acr().read().bits() & 0xF == 4)
        .map_err(|TimedOut| ClockError::FlashLatency)?;
    // Range 1 boost (R1MODE = 0).
    pwr.cr5().modify(|_, w| w.r1mode().clear_bit());

    rcc.cr().modify(|_, w| w.hseon().set_bit());
    let hse_ok = wait_until(HSE_POLLS, || rcc.cr().read().hserdy().bit_is_set()).is_ok();
    let (src, m) = if hse_ok {
        (PLLSRC_HSE, 2u32)
    } else {
        rcc.cr().modify(|_, w| w.hseon().clear_bit());
        (PLLSRC_HSI16, 4u32)
    };
    // VCO input 4 MHz, × 85 = 340 MHz, R = /2 → 170 MHz.
    let pllcfgr = src | ((m - 1) << 4) | (85 << 8) | (1 << 24);
    rcc.pllcfgr().write(|w| unsafe { w.bits(pllcfgr) });
    rcc.cr().modify(|_, w| w.pllon().set_bit());
    wait_until(PLL_POLLS, || rcc.cr().read().pllrdy().bit_is_set())
        .map_err(|TimedOut| ClockError::PllLock)?;

    // Switch through AHB/2, wait ≥ 1 µs, then AHB/1.
    rcc.cfgr()
        .modify(|r, w| unsafe { w.bits((r.bits() & !0xF3) | (HPRE_DIV2 << 4) | SW_PLL) });
    wait_until(SWITCH_POLLS, || {
        (rcc.cfgr().read().bits() >> 2) & 0b11 == SW_PLL
    })
    .map_err(|TimedOut| ClockError::Switch)?;
    cortex_m::asm::delay(200);
    rcc.cfgr()
        .modify(|r, w| unsafe { w.bits(r.bits() & !(0xF << 4) & !(0x3F << 8)) });
    if hse_ok {
        rcc.cr().modify(|_, w| w.csson().set_bit());
        Ok(ClockSource::Crystal)
    } else {
        Ok(ClockSource::Internal)
    }
}

/// Acknowledges a clock-security-system event (RCC_CICR.CSSC); the NMI handler must, or the
/// NMI re-enters forever. Usable from the handler (no ownership needed).
pub fn acknowledge_clock_failure() {
    // SAFETY: RCC_CICR is write-1-to-clear; writing CSSC touches no other flag.
    unsafe { (*RCC::ptr()).cicr().write(|w| w.cssc().set_bit()) };
}
