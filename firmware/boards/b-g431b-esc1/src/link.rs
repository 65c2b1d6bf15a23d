//! The host link: USART2 (PB3 TX, PB4 RX, AF7) to the ST-LINK/V2-1 virtual COM port, 8N1 at
//! the stored settings' baud rate, both directions by DMA.
//!
//! - RX: DMA1 channel 1, circular, into a ring buffer; [`Link::receive`] hands over what
//!   arrived since the last call (the servo task polls it every tick, so with a 1 KiB ring
//!   and 2 Mbaud ≈ 200 bytes/ms nothing is overwritten unless the task stalls for 5 ms).
//! - TX: DMA1 channel 2, straight from the controller's transmit queue (no copy):
//!   [`Link::start`] sends a slice of it, [`Link::take_finished`] says when the transfer is
//!   over and how many bytes it sent, so the queue can drop them.
//! - DMAMUX request lines: USART2_RX = 26, USART2_TX = 27 (RM0440 table 91).

use crate::board::{usart_brr, SYSCLK_HZ};
use crate::gpio::{self, Port, Pull};
use crate::ring;
use stm32g4::stm32g431::{DMA1, DMAMUX, RCC, USART2};

/// Receive ring size, bytes.
pub const RX_LEN: usize = 1024;

const USART2_BASE: u32 = 0x4000_4400;
const USART_RDR: u32 = 0x24;
const USART_TDR: u32 = 0x28;
const DMAREQ_USART2_RX: u32 = 26;
const DMAREQ_USART2_TX: u32 = 27;

const DMA_EN: u32 = 1 << 0;
const DMA_DIR_M2P: u32 = 1 << 4;
const DMA_CIRC: u32 = 1 << 5;
const DMA_MINC: u32 = 1 << 7;
const DMA_PL_HIGH: u32 = 0b10 << 12;

/// The USART2 link with its DMA buffers.
pub struct Link {
    usart: USART2,
    dma: DMA1,
    rx: &'static mut [u8; RX_LEN],
    read: usize,
    /// Bytes of the transfer last started (0: none since the last `take_finished`).
    in_flight: usize,
    /// Bytes handed to the TX DMA in total.
    pub sent: u32,
}

impl Link {
    /// Configures USART2 at `baud` bit/s (the stored settings'), DMAMUX and DMA1 channels
    /// 1/2, and starts reception.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        baud: u32,
        usart: USART2,
        dma: DMA1,
        dmamux: &DMAMUX,
        rcc: &RCC,
        rx: &'static mut [u8; RX_LEN],
    ) -> Self {
        rcc.apb1enr1().modify(|_, w| w.usart2en().set_bit());
        rcc.ahb1enr()
            .modify(|_, w| w.dma1en().set_bit().dmamux1en().set_bit());
        let _ = rcc.ahb1enr().read();
        gpio::alternate(Port::B, 3, 7, Pull::None);
        gpio::alternate(Port::B, 4, 7, Pull::Up);
        // SAFETY: register values per RM0440 §37.8 (USART: BRR at 16× oversampling; CR3 DMAR,
        // DMAT, OVRDIS; CR1 UE, RE, TE) and §12.6/§13.6 (DMA channel and DMAMUX request).
        unsafe {
            usart.cr1().write(|w| w.bits(0));
            usart.brr().write(|w| w.bits(usart_brr(SYSCLK_HZ, baud)));
            usart
                .cr3()
                .write(|w| w.bits((1 << 6) | (1 << 7) | (1 << 12)));
            dmamux.ccr(0).write(|w| w.bits(DMAREQ_USART2_RX));
            dmamux.ccr(1).write(|w| w.bits(DMAREQ_USART2_TX));
            let ch = dma.ch(0);
            ch.cr().write(|w| w.bits(0));
            ch.par().write(|w| w.bits(USART2_BASE + USART_RDR));
            ch.mar().write(|w| w.bits(rx.as_ptr() as u32));
            ch.ndtr().write(|w| w.bits(RX_LEN as u32));
            ch.cr()
                .write(|w| w.bits(DMA_MINC | DMA_CIRC | DMA_PL_HIGH | DMA_EN));
            let ch = dma.ch(1);
            ch.cr().write(|w| w.bits(0));
            ch.par().write(|w| w.bits(USART2_BASE + USART_TDR));
            usart
                .cr1()
                .write(|w| w.bits((1 << 0) | (1 << 2) | (1 << 3)));
        }
        Self {
            usart,
            dma,
            rx,
            read: 0,
            in_flight: 0,
            sent: 0,
        }
    }

    /// Calls `sink` with the bytes received since the last call (one or two slices).
    pub fn receive(&mut self, mut sink: impl FnMut(&[u8])) {
        let remaining = self.dma.ch(0).ndtr().read().bits() as usize;
        let write = ring::write_position(RX_LEN, remaining);
        let (a, b) = ring::pending(self.read, write, RX_LEN);
        // The DMA only writes outside [read, write) until the reader moves on.
        if !a.is_empty() {
            sink(&self.rx[a]);
        }
        if !b.is_empty() {
            sink(&self.rx[b]);
        }
        self.read = write;
        // Clear framing / noise / overrun flags so reception continues after line glitches.
        // SAFETY: ICR is write-1-to-clear (PECF, FECF, NECF, ORECF).
        self.usart.icr().write(|w| unsafe { w.bits(0b1111) });
    }

    /// Whether the previous transmission has been handed to the USART completely.
    pub fn tx_idle(&self) -> bool {
        let ch = self.dma.ch(1);
        ch.cr().read().bits() & DMA_EN == 0 || ch.ndtr().read().bits() == 0
    }

    /// `None` while a transfer runs; once the transmitter is idle, how many bytes the
    /// transfer started last sent (0 if none), counted once.
    pub fn take_finished(&mut self) -> Option<usize> {
        if !self.tx_idle() {
            return None;
        }
        Some(core::mem::take(&mut self.in_flight))
    }

    /// Starts sending `bytes` by DMA (call only when [`Link::take_finished`] said the
    /// transmitter is idle); an empty slice starts nothing.
    ///
    /// # Safety
    ///
    /// `bytes` must stay where they are, unchanged, until [`Link::take_finished`] returns
    /// `Some`: the DMA reads them from memory while the caller runs on. The controller's
    /// transmit queue keeps that promise for its [`firmware::Controller::transmit_peek`]
    /// bytes until `transmit_consume` (and it is a `'static` resource, in SRAM that DMA1 can
    /// read, not CCM SRAM).
    pub unsafe fn start(&mut self, bytes: &[u8]) {
        let n = bytes.len();
        if n == 0 {
            return;
        }
        let ch = self.dma.ch(1);
        // SAFETY: channel disabled before reprogramming; the caller keeps `bytes` in place
        // until the transfer is over (NDTR 0).
        unsafe {
            ch.cr().write(|w| w.bits(0));
            // Clear channel 2's flags (CGIF2).
            self.dma.ifcr().write(|w| w.bits(1 << 4));
            ch.mar().write(|w| w.bits(bytes.as_ptr() as u32));
            ch.ndtr().write(|w| w.bits(n as u32));
            ch.cr()
                .write(|w| w.bits(DMA_MINC | DMA_DIR_M2P | DMA_PL_HIGH | DMA_EN));
        }
        self.in_flight = n;
        self.sent = self.sent.wrapping_add(n as u32);
    }
}
