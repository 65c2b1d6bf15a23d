//! The HPM joint-controller core, `no_std` and allocation-free.
//!
//! The whole control law is generic over the small traits in [`hardware`], so the same code
//! runs in a board's interrupt handlers and in host simulation tests against `sim-board`.
//!
//! Two rates, as on a real board's two interrupt priorities:
//! - the **current loop** (20 kHz, [`CurrentLoop`]): [`math`] (fast sin/cos), [`foc`]
//!   (Clarke/Park, PI, SVPWM), [`current_loop`];
//! - the **servo** (1 kHz, [`Controller`]): [`velocity`] (pseudo-differentiation),
//!   [`observer`] (DOB, RFOB), [`bilateral`] (4-channel law), [`servo`] (per-joint law by
//!   mode), [`reference`](mod@reference) (held / interpolated commands), [`modes`], [`watchdog`],
//!   [`faults`], [`config`] (Configure validation), [`link`], [`telemetry`], [`timing`],
//!   [`joint_units`] (motor ↔ joint conversions), [`float`] (no_std float helpers),
//!   [`homing`] (the joint angle behind the gear by a hard-stop search);
//! - [`joint_stage`]: one joint's current loop with its servo-period feedback, what every
//!   board runs between two servo ticks;
//! - [`board`]: glue that owns both for simulations and single-loop boards.
#![no_std]
#![deny(missing_docs)]

pub mod hardware;

pub mod current_loop;
pub mod foc;
pub mod joint_stage;
pub mod math;

pub mod bilateral;
pub mod calibration;
pub mod config;
pub mod controller;
pub mod faults;
pub mod float;
pub mod homing;
pub mod joint_units;
pub mod link;
pub mod modes;
pub mod observer;
pub mod reference;
pub mod servo;
pub mod settings;
pub mod telemetry;
pub mod timing;
pub mod velocity;
pub mod watchdog;

pub mod board;

#[cfg(test)]
mod scripted;

pub use board::Board;
pub use controller::{BoardIdentity, Controller};
pub use current_loop::{CurrentCommand, CurrentFeedback, CurrentLoop, MotorPosition, PowerStage};
pub use joint_stage::JointStage;
pub use joint_units::JointUnits;
