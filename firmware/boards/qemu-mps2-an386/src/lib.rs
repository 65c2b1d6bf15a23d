//! The HPM joint-controller firmware on QEMU's `mps2-an386` machine (Cortex-M4F).
//!
//! The real control core ([`firmware::Board`]: FOC current loop, servo, modes, watchdog,
//! link handling) runs on the emulated core against sim-board's emulated motor, which is
//! linked into the binary behind the same hardware traits a real board implements. The link
//! to the host is the machine's CMSDK UART0, which QEMU connects to a TCP socket, so the
//! host's real link code talks to the real firmware binary.
//!
//! - [`uart`]: the CMSDK APB UART as an `embedded-hal-nb` serial port;
//! - [`plant`]: the emulated joint (a [`sim_board::SimMotor`] whose PWM duties latch one
//!   period late, as a timer's preload does, behind the power stage's output enable) and its
//!   fixed parameters;
//! - [`app`]: the main loop: receive, one current-loop period, transmit; and when to stop;
//! - [`exit`]: the semihosting exit codes;
//! - the fail-safe (as on the B-G431B-ESC1): [`power_stage`] (the bridge's output enable, a
//!   register of the emulated machine), [`fail_safe`] (what every fault handler does first),
//!   [`watchdog`] (the CMSDK watchdog the loop feeds), [`reset_cause`] (the record a watchdog
//!   expiry leaves for the next start), [`fault_injection`] (`inject=` on the semihosting
//!   command line, to test them);
//! - [`settings_store`]: the settings block (id, baud, encoder, calibration) in block RAM,
//!   which survives a reset within one QEMU run.
//!
//! QEMU's timers are not accurate and it models no cycle counter, so the firmware is not
//! paced by a timer: every loop iteration is one nominal current-loop period of device time,
//! the plant advances by exactly that period, and the servo tick in every Telemetry frame is
//! the time base the host judges by. Device time runs as fast as QEMU executes.
#![cfg_attr(not(test), no_std)]
#![deny(missing_docs)]

pub mod app;
pub mod exit;
pub mod fail_safe;
pub mod fault_injection;
pub mod plant;
pub mod power_stage;
pub mod reset_cause;
pub mod settings_store;
pub mod uart;
pub mod watchdog;

pub use app::{App, FIRST_FRAME_S, IDENTITY, IDLE_EXIT_S};
pub use exit::ExitReason;
pub use plant::{new_joint, SimJoint};
pub use uart::CmsdkUart;
