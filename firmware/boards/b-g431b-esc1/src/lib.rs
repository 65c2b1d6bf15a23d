//! The B-G431B-ESC1 board support: one file per peripheral, plus what needs no register and
//! so also builds and is tested on the host: the board's arithmetic (scaling, calibration,
//! dead time, baud, the over-current trip's DAC codes) and the control glue of both loops
//! ([`glue`]; `control` is its thin ARM side).
//!
//! Why RTIC 2 over the stm32g4 PAC (and not Embassy): the two loops are interrupt-driven,
//! not async. RTIC 2 binds the current loop straight to the ADC end-of-injected-sequence
//! interrupt at the highest priority and the 1 kHz servo to a lower-priority interrupt, and
//! checks at compile time that the one resource they share (the feedback / command exchange)
//! is only touched under its priority-ceiling lock (BASEPRI, so unrelated interrupts stay
//! live). Neither HAL covers TIM1 centre-aligned complementary PWM with an OC4-derived ADC
//! trigger, injected ADC sequences on two ADCs and the op-amps in PGA mode without fighting
//! it, so those are set up through the PAC, register by register, with RM0440 field names.
#![cfg_attr(not(test), no_std)]
#![deny(missing_docs)]

pub mod board;
pub mod bounded;
pub mod calibration;
#[cfg(target_arch = "arm")]
pub mod control;
pub mod flash_store;
pub mod gate_driver;
pub mod glue;
pub mod heartbeat;
pub mod over_current;
pub mod ring;
pub mod scaling;
pub mod watchdog;

#[cfg(target_arch = "arm")]
pub mod ccm;
#[cfg(target_arch = "arm")]
pub mod clocks;
#[cfg(target_arch = "arm")]
pub mod comparator_trip;
#[cfg(target_arch = "arm")]
pub mod current_sense;
#[cfg(target_arch = "arm")]
pub mod cycle_counter;
#[cfg(target_arch = "arm")]
pub mod encoder;
#[cfg(target_arch = "arm")]
pub mod fail_safe;
#[cfg(target_arch = "arm")]
pub mod gpio;
#[cfg(target_arch = "arm")]
pub mod link;
#[cfg(target_arch = "arm")]
pub mod motor;
#[cfg(target_arch = "arm")]
pub mod pwm;
#[cfg(target_arch = "arm")]
pub mod reset_cause;
