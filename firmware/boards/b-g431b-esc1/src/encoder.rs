//! The rotor encoder: an ABZ (quadrature + index) encoder on the board's hall/encoder pads,
//! counted by TIM4 in x4 encoder mode. Intended sensor: an AS5047P in ABI mode (factory
//! setting 1000 pulses/rev = 4000 counts), A+ → PB6 (TIM4_CH1), B+ → PB7 (TIM4_CH2),
//! Z+ → PB8 (TIM4_CH3, input capture of the count at the index edge).
//!
//! Why ABZ and not the AS5047P's SPI: this board brings out no free SPI. SPI1/SPI3's pins
//! PB3/PB4/PB5 are shared with the USART2 link to the ST-LINK, SPI2's PB13–PB15 with the
//! W-phase low side (PB15 = TIM1_CH3N), and PA4–PA7 with the op-amp inputs.
//!
//! The angle is absolute once the index has been seen (so the encoder offset is stable across
//! power cycles); before that [`Encoder::angle`] answers `NoResponse`. Every later index
//! pulse must land within [`ENCODER_INDEX_TOLERANCE`] counts of the first, else counts were
//! lost (noise, cable) and the encoder answers `BadData` from then on.

use crate::board::ENCODER_INDEX_TOLERANCE;
use crate::gpio::{self, Port, Pull};
use core::f32::consts::TAU;
use firmware::hardware::{Encoder, EncoderError};
use stm32g4::stm32g431::{RCC, TIM4};

const SR_CC3IF: u32 = 1 << 3;
const SR_CC3OF: u32 = 1 << 11;
const CCER_CC1P: u32 = 1 << 1;
const CCER_CC3E: u32 = 1 << 8;
const FILTER_N8: u32 = 0b0011;

/// TIM4 in encoder mode with index capture.
pub struct AbzEncoder {
    tim: TIM4,
    index: Option<u32>,
    broken: bool,
    reversed: bool,
    cpr: u32,
}

/// Circular distance between two counts of a `cpr`-count encoder, in counts.
fn circular_distance(a: u32, b: u32, cpr: u32) -> u32 {
    let d = (a + cpr - b) % cpr;
    if d > cpr / 2 {
        cpr - d
    } else {
        d
    }
}

impl AbzEncoder {
    /// Configures TIM4 and PB6/PB7/PB8 (AF2) for an encoder of `cpr` counts per revolution
    /// (x4 quadrature, 4..=65536: the stored settings' `encoder_counts`); `reversed` inverts
    /// the counting direction (`encoder_direction` −1).
    pub fn new(tim: TIM4, rcc: &RCC, reversed: bool, cpr: u32) -> Self {
        let cpr = cpr.clamp(4, 65_536);
        rcc.apb1enr1().modify(|_, w| w.tim4en().set_bit());
        let _ = rcc.apb1enr1().read();
        gpio::alternate(Port::B, 6, 2, Pull::None);
        gpio::alternate(Port::B, 7, 2, Pull::None);
        gpio::alternate(Port::B, 8, 2, Pull::None);
        // SAFETY: RM0440 §29.4 field layouts: CCxS = 01 (ICx on TIx), ICxF = N8 filter;
        // SMS = 011 (encoder mode 3, both edges of both inputs); ARR = CPR − 1.
        unsafe {
            tim.cr1().write(|w| w.bits(0));
            tim.ccmr1_input()
                .write(|w| w.bits(0b01 | (FILTER_N8 << 4) | (0b01 << 8) | (FILTER_N8 << 12)));
            tim.ccmr2_input().write(|w| w.bits(0b01 | (FILTER_N8 << 4)));
            tim.ccer()
                .write(|w| w.bits(CCER_CC3E | if reversed { CCER_CC1P } else { 0 }));
            tim.smcr().write(|w| w.bits(0b011));
            tim.arr().write(|w| w.bits(cpr - 1));
            tim.cnt().write(|w| w.bits(0));
            tim.sr().write(|w| w.bits(0));
            tim.cr1().write(|w| w.bits(1));
        }
        Self {
            tim,
            index: None,
            broken: false,
            reversed,
            cpr,
        }
    }

    /// The raw counter, 0..CPR (relative to power-on, not to the index).
    #[inline(always)]
    pub fn raw_count(&self) -> u32 {
        self.tim.cnt().read().bits() & 0xFFFF
    }

    /// Whether the index has been seen (the angle is absolute).
    pub fn is_indexed(&self) -> bool {
        self.index.is_some()
    }

    /// Inverts the counting direction and forgets the index (the calibration found the
    /// encoder counting against the field).
    pub fn reverse(&mut self) {
        self.reversed = !self.reversed;
        let flip = self.reversed;
        // SAFETY: toggles only CC1P.
        self.tim.ccer().modify(|r, w| unsafe {
            w.bits(if flip {
                r.bits() | CCER_CC1P
            } else {
                r.bits() & !CCER_CC1P
            })
        });
        self.index = None;
        self.broken = false;
    }

    /// Whether the counting direction is inverted.
    pub fn is_reversed(&self) -> bool {
        self.reversed
    }

    #[inline(always)]
    fn poll_index(&mut self) {
        let sr = self.tim.sr().read().bits();
        if sr & SR_CC3IF != 0 {
            // Reading CCR3 clears CC3IF; a second edge before we looked sets CC3OF.
            let captured = self.tim.ccr(2).read().bits() & 0xFFFF;
            if sr & SR_CC3OF != 0 {
                // SAFETY: rc_w0 flag: writing 0 clears it, 1s leave the others alone.
                self.tim.sr().write(|w| unsafe { w.bits(!SR_CC3OF) });
            }
            match self.index {
                None => self.index = Some(captured),
                Some(first) => {
                    if circular_distance(captured, first, self.cpr) > ENCODER_INDEX_TOLERANCE {
                        self.broken = true;
                    }
                }
            }
        }
    }
}

impl Encoder for AbzEncoder {
    #[inline(always)]
    fn angle(&mut self) -> Result<f32, EncoderError> {
        self.poll_index();
        if self.broken {
            return Err(EncoderError::BadData);
        }
        let Some(index) = self.index else {
            return Err(EncoderError::NoResponse);
        };
        let rel = (self.raw_count() + self.cpr - index) % self.cpr;
        Ok(rel as f32 * (TAU / self.cpr as f32))
    }
}
