//! Phase currents, bus voltage and board temperature: OPAMP1/2/3 in PGA mode into ADC1 and
//! ADC2, injected sequences started by TIM1 (TRGO2) at the top of each PWM period.
//!
//! | ADC | rank | channel | signal | sampling |
//! |---|---|---|---|---|
//! | ADC1 | 1 | IN13 (OPAMP1 internal) | current U | 6.5 cycles |
//! | ADC1 | 2 | IN1 (PA0) | bus voltage | 24.5 cycles |
//! | ADC1 | 3 | IN5 (PB14) | NTC | 24.5 cycles |
//! | ADC2 | 1 | IN16 (OPAMP2 internal) | current V | 6.5 cycles |
//! | ADC2 | 2 | IN18 (OPAMP3 internal) | current W | 6.5 cycles |
//!
//! ADC clock HCLK/4 = 42.5 MHz; a 6.5-cycle sample plus 12.5 for conversion is 0.45 µs.
//! The current-loop interrupt is ADC2's end of injected sequence (0.9 µs after the trigger):
//! by then ADC1's rank 1 (current U) is done; ADC1's slower ranks 2 and 3 may still hold
//! the previous period's bus voltage and temperature, 50 µs old.
//!
//! Op-amp set-up as NuttX `board_foc_setup` and ST's CubeMX project for this board:
//! VINP0 input, PGA gain 16 with VINM0 as bias input (PGA_GAIN = 0b01011), high-speed mode,
//! output routed internally to the ADC.
//!
//! At boot, before the injected sequences start, the op-amps' non-inverting inputs (PA1,
//! PA7, PB0: also the over-current comparators' inputs, [`crate::over_current`]) are read
//! with software-started regular conversions (ADC1 IN2, ADC2 IN4, ADC1 IN15; 640.5-cycle
//! samples, since the pins are driven through the board's resistor network): their
//! zero-current level sets the comparator thresholds.

use crate::board::OFFSET_CALIBRATION_SAMPLES;
use crate::bounded::wait_until;
use crate::gpio::{self, Mode, Port, Pull};
use crate::scaling::{self, OFFSET_PLAUSIBLE};
use firmware::hardware::{BusVoltage, CurrentSense};
use stm32g4::stm32g431::{ADC1, ADC12_COMMON, ADC2, OPAMP, RCC};

const OPAMP_CSR: u32 = (0b10 << 5)      // VM_SEL = PGA
    | (1 << 7)                           // OPAHSM: high speed
    | (1 << 8)                           // OPAINTOEN: output to ADC internally
    | (0b01011 << 14); // PGA_GAIN: ×16, VINM0 = bias
const OPAMP_EN: u32 = 1;

const SMP_6_5: u32 = 0b001;
const SMP_24_5: u32 = 0b011;
const SMP_640_5: u32 = 0b111;
const JEXTSEL_TIM1_TRGO2: u32 = 8;
const JEXTEN_RISING: u32 = 0b01;
const ISR_ADRDY: u32 = 1 << 0;
const ISR_EOC: u32 = 1 << 2;
const ISR_JEOC: u32 = 1 << 5;
const ISR_JEOS: u32 = 1 << 6;
const IER_JEOSIE: u32 = 1 << 6;
const CR_ADEN: u32 = 1 << 0;
const CR_ADSTART: u32 = 1 << 2;
const CR_JADSTART: u32 = 1 << 3;
const CR_ADVREGEN: u32 = 1 << 28;
const CR_ADCAL: u32 = 1 << 31;

const fn jsqr(channels: &[u32]) -> u32 {
    let mut v = (channels.len() as u32 - 1) | (JEXTSEL_TIM1_TRGO2 << 2) | (JEXTEN_RISING << 7);
    let mut i = 0;
    while i < channels.len() {
        v |= channels[i] << (9 + 6 * i);
        i += 1;
    }
    v
}

/// Why the current-sense front end is not usable.
#[derive(Debug, Clone, Copy, PartialEq, Eq, defmt::Format)]
pub enum FrontEndError {
    /// A phase's zero-current offset is outside [`OFFSET_PLAUSIBLE`] (phase index).
    OffsetImplausible(u8),
    /// An ADC's self-calibration (ADCAL) did not finish (ADC number, 1 or 2).
    CalibrationTimeout(u8),
    /// An ADC did not become ready after enabling (ADC number).
    ReadyTimeout(u8),
    /// No injected sequence finished within [`SAMPLE_POLLS`] polls during the offset
    /// measurement (TIM1 trigger or ADC not running).
    NoSamples,
    /// A regular conversion of a comparator input did not finish (ADC number).
    ConversionTimeout(u8),
}

/// Polls of ADCAL / ADRDY. Calibration takes ≈ 116 ADC clocks (3 µs) and enabling a few;
/// 100 000 polls are over 2 ms at 170 MHz.
const ADC_POLLS: u32 = 100_000;
/// Polls for one injected sequence during the offset measurement: a sequence comes every
/// 50 µs (8500 cycles); 20 000 polls of at least 4 cycles are ≥ 9 periods.
pub const SAMPLE_POLLS: u32 = 20_000;

/// Regular conversions averaged per comparator input at boot (each 15.4 µs).
pub const BIAS_SAMPLES: u32 = 64;

/// The two ADCs and three op-amps, with the zero-current offsets measured at boot.
pub struct AdcCurrentSense {
    adc1: ADC1,
    adc2: ADC2,
    offsets: [f32; 3],
    comparator_bias: Result<[f32; 3], FrontEndError>,
    startup: Result<(), FrontEndError>,
}

fn set_sample_time(adc: &stm32g4::stm32g431::adc1::RegisterBlock, channel: u32, smp: u32) {
    // SAFETY: 3-bit SMP fields, SMPR1 for channels 0–9 and SMPR2 for 10–18.
    unsafe {
        if channel < 10 {
            adc.smpr1()
                .modify(|r, w| w.bits((r.bits() & !(7 << (3 * channel))) | (smp << (3 * channel))));
        } else {
            let c = channel - 10;
            adc.smpr2()
                .modify(|r, w| w.bits((r.bits() & !(7 << (3 * c))) | (smp << (3 * c))));
        }
    }
}

fn power_up(adc: &stm32g4::stm32g431::adc1::RegisterBlock, n: u8) -> Result<(), FrontEndError> {
    // SAFETY: RM0440 §21.4.6–9 sequence: leave deep power-down, regulator on (20 µs),
    // single-ended calibration, enable.
    unsafe {
        adc.cr().write(|w| w.bits(0));
        adc.cr().write(|w| w.bits(CR_ADVREGEN));
        cortex_m::asm::delay(170 * 25);
        adc.cr().write(|w| w.bits(CR_ADVREGEN | CR_ADCAL));
        wait_until(ADC_POLLS, || adc.cr().read().bits() & CR_ADCAL == 0)
            .map_err(|_| FrontEndError::CalibrationTimeout(n))?;
        cortex_m::asm::delay(170);
        adc.isr().write(|w| w.bits(ISR_ADRDY));
        adc.cr().write(|w| w.bits(CR_ADVREGEN | CR_ADEN));
        wait_until(ADC_POLLS, || adc.isr().read().bits() & ISR_ADRDY != 0)
            .map_err(|_| FrontEndError::ReadyTimeout(n))?;
    }
    Ok(())
}

/// Sum of `samples` software-started regular conversions of `channel` (ADC `n`; the ADC is
/// enabled, no regular conversion running).
fn regular_sum(
    adc: &stm32g4::stm32g431::adc1::RegisterBlock,
    n: u8,
    channel: u32,
    samples: u32,
) -> Result<u32, FrontEndError> {
    set_sample_time(adc, channel, SMP_640_5);
    // SAFETY: SQR1 with L = 0 (one conversion) and SQ1 = channel (bits 10:6), RM0440
    // §21.7.11; ADSTART starts it (software trigger: CFGR.EXTEN = 0 at reset); EOC is
    // write-1-to-clear.
    unsafe {
        adc.sqr1().write(|w| w.bits(channel << 6));
    }
    let mut sum = 0;
    for _ in 0..samples {
        // SAFETY: as above.
        unsafe {
            adc.isr().write(|w| w.bits(ISR_EOC));
            adc.cr().modify(|r, w| w.bits(r.bits() | CR_ADSTART));
        }
        wait_until(ADC_POLLS, || adc.isr().read().bits() & ISR_EOC != 0)
            .map_err(|_| FrontEndError::ConversionTimeout(n))?;
        sum += adc.dr().read().bits() & 0xFFF;
    }
    Ok(sum)
}

/// The zero-current levels of the three comparator inputs (PA1, PA7, PB0), counts.
fn measure_comparator_bias(
    adc1: &stm32g4::stm32g431::adc1::RegisterBlock,
    adc2: &stm32g4::stm32g431::adc1::RegisterBlock,
) -> Result<[f32; 3], FrontEndError> {
    let u = regular_sum(adc1, 1, 2, BIAS_SAMPLES)?;
    let v = regular_sum(adc2, 2, 4, BIAS_SAMPLES)?;
    let w = regular_sum(adc1, 1, 15, BIAS_SAMPLES)?;
    Ok([u, v, w].map(|sum| scaling::offset_from_sum(sum, BIAS_SAMPLES)))
}

impl AdcCurrentSense {
    /// Configures the op-amps, both ADCs and their pins, and arms the injected sequences on
    /// TIM1's trigger (TIM1 must already be counting). Offsets start at mid-scale; call
    /// [`AdcCurrentSense::calibrate_offsets`] with the power stage off.
    pub fn new(adc1: ADC1, adc2: ADC2, common: &ADC12_COMMON, opamp: &OPAMP, rcc: &RCC) -> Self {
        for (port, pin) in [
            (Port::A, 0),
            (Port::A, 1),
            (Port::A, 2),
            (Port::A, 3),
            (Port::A, 5),
            (Port::A, 6),
            (Port::A, 7),
            (Port::B, 0),
            (Port::B, 1),
            (Port::B, 2),
            (Port::B, 14),
        ] {
            gpio::configure(port, pin, Mode::Analog, Pull::None);
        }
        // SAFETY: field values per RM0440 (RCC_CCIPR ADC12SEL = system clock; ADC12_CCR
        // CKMODE = HCLK/4, independent mode; OPAMPx_CSR as documented above).
        unsafe {
            rcc.ccipr()
                .modify(|r, w| w.bits((r.bits() & !(0b11 << 28)) | (0b10 << 28)));
            rcc.ahb2enr().modify(|_, w| w.adc12en().set_bit());
            let _ = rcc.ahb2enr().read();
            common.ccr().write(|w| w.bits(0b11 << 16));
            opamp.opamp1_csr().write(|w| w.bits(OPAMP_CSR));
            opamp.opamp2_csr().write(|w| w.bits(OPAMP_CSR));
            opamp.opamp3_csr().write(|w| w.bits(OPAMP_CSR));
            opamp.opamp1_csr().write(|w| w.bits(OPAMP_CSR | OPAMP_EN));
            opamp.opamp2_csr().write(|w| w.bits(OPAMP_CSR | OPAMP_EN));
            opamp.opamp3_csr().write(|w| w.bits(OPAMP_CSR | OPAMP_EN));
        }
        let startup = power_up(&adc1, 1).and(power_up(&adc2, 2));
        // The power stage is off (TIM1 idle): no shunt current.
        let comparator_bias = startup.and_then(|()| measure_comparator_bias(&adc1, &adc2));
        set_sample_time(&adc1, 13, SMP_6_5);
        set_sample_time(&adc1, 1, SMP_24_5);
        set_sample_time(&adc1, 5, SMP_24_5);
        set_sample_time(&adc2, 16, SMP_6_5);
        set_sample_time(&adc2, 18, SMP_6_5);
        // SAFETY: JSQR layouts per RM0440 §21.7.16; JQDIS (reset value 1) keeps the queue off.
        unsafe {
            adc1.jsqr().write(|w| w.bits(jsqr(&[13, 1, 5])));
            adc2.jsqr().write(|w| w.bits(jsqr(&[16, 18])));
            adc2.isr().write(|w| w.bits(ISR_JEOC | ISR_JEOS));
            adc1.cr().modify(|r, w| w.bits(r.bits() | CR_JADSTART));
            adc2.cr().modify(|r, w| w.bits(r.bits() | CR_JADSTART));
        }
        Self {
            adc1,
            adc2,
            offsets: [2048.0; 3],
            comparator_bias,
            startup,
        }
    }

    /// Averages [`OFFSET_CALIBRATION_SAMPLES`] injected sequences (blocking, interrupts not yet
    /// enabled, power stage off) into the zero-current offsets, and checks them. Fails at
    /// once if an ADC did not start, and when a sequence does not arrive in time.
    pub fn calibrate_offsets(&mut self) -> Result<[f32; 3], FrontEndError> {
        self.startup?;
        let mut sums = [0u32; 3];
        for _ in 0..OFFSET_CALIBRATION_SAMPLES {
            wait_until(SAMPLE_POLLS, || self.sequence_done())
                .map_err(|_| FrontEndError::NoSamples)?;
            self.acknowledge();
            let raw = self.raw_currents();
            for (sum, r) in sums.iter_mut().zip(raw) {
                *sum += r as u32;
            }
        }
        for (offset, sum) in self.offsets.iter_mut().zip(sums) {
            *offset = scaling::offset_from_sum(sum, OFFSET_CALIBRATION_SAMPLES);
        }
        for (k, o) in self.offsets.iter().enumerate() {
            if !OFFSET_PLAUSIBLE.contains(o) {
                return Err(FrontEndError::OffsetImplausible(k as u8));
            }
        }
        Ok(self.offsets)
    }

    /// Enables the end-of-injected-sequence interrupt (the current-loop interrupt, ADC1_2).
    pub fn listen(&mut self) {
        // SAFETY: sets only JEOSIE.
        self.adc2
            .ier()
            .modify(|r, w| unsafe { w.bits(r.bits() | IER_JEOSIE) });
    }

    /// Whether this period's sequence has finished (ADC2 JEOS).
    #[inline(always)]
    pub fn sequence_done(&self) -> bool {
        self.adc2.isr().read().bits() & ISR_JEOS != 0
    }

    /// Clears the end-of-sequence flags (first thing in the interrupt).
    #[inline(always)]
    pub fn acknowledge(&mut self) {
        // SAFETY: write-1-to-clear flags.
        self.adc2
            .isr()
            .write(|w| unsafe { w.bits(ISR_JEOC | ISR_JEOS) });
    }

    /// Raw readings of the three current channels, counts.
    #[inline(always)]
    pub fn raw_currents(&self) -> [u16; 3] {
        [
            self.adc1.jdr(0).read().bits() as u16,
            self.adc2.jdr(0).read().bits() as u16,
            self.adc2.jdr(1).read().bits() as u16,
        ]
    }

    /// Raw NTC reading, counts (rises with temperature).
    #[inline(always)]
    pub fn ntc_raw(&self) -> u16 {
        self.adc1.jdr(2).read().bits() as u16
    }

    /// The over-current comparators' zero-current inputs (U, V, W) measured at boot, ADC
    /// counts, or why they could not be measured.
    pub fn comparator_bias(&self) -> Result<[f32; 3], FrontEndError> {
        self.comparator_bias
    }

    /// The zero-current offsets in use, counts.
    pub fn offsets(&self) -> [f32; 3] {
        self.offsets
    }
}

impl CurrentSense for AdcCurrentSense {
    #[inline(always)]
    fn phase_currents(&mut self) -> [f32; 3] {
        let raw = self.raw_currents();
        [
            scaling::phase_current(raw[0], self.offsets[0]),
            scaling::phase_current(raw[1], self.offsets[1]),
            scaling::phase_current(raw[2], self.offsets[2]),
        ]
    }
}

impl BusVoltage for AdcCurrentSense {
    #[inline(always)]
    fn bus_voltage(&mut self) -> f32 {
        scaling::bus_voltage(self.adc1.jdr(1).read().bits() as u16)
    }
}
