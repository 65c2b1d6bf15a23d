//! Emulated motor driver behind the firmware's hardware traits.
//!
//! [`SimMotor`] is one joint: a three-phase inverter (averaged over the PWM period, with
//! freewheel diodes when off), a star-connected PMSM (R, L, flux linkage, pole pairs; exact
//! exponential integration, stable for any L/R: a driven or braked period with every phase
//! connected is solved exactly in one step, freewheeling in sub-steps), a gear, the joint's mechanics (inertia,
//! viscous and Coulomb friction with stiction, gravity, external torque), and the sensors the
//! firmware reads (current-sense ADC with gain, offset, noise and quantisation; a quantised
//! absolute encoder; the bus voltage). A [`FaultPlan`] schedules encoder dropout, stuck
//! sensors, open phases, phase shorts, bus sag / over-voltage and gate-driver faults.
//!
//! Everything random comes from one seed: same seed and same calls ⇒ bit-identical results.
//! The crate is `no_std` and allocation-free so a QEMU board can link it.
//!
//! One PWM period, open loop (a firmware's `CurrentLoop::step` does the reading and writing):
//!
//! ```
//! use firmware::hardware::{CurrentSense, Encoder, PhasePwm};
//! use sim_board::{FaultKind, FaultPlan, SimMotor, SimMotorParams};
//!
//! let params = SimMotorParams::default(); // or SimMotorParams::matching(&motor, &dynamics)
//! let plan = FaultPlan::new().with(FaultKind::EncoderStuck, 0.5, 0.1); // 0.5 s to 0.6 s
//! let mut sim = SimMotor::new(params, 42).expect("valid parameters").with_fault_plan(plan);
//! sim.enable();
//! for _ in 0..20 {
//!     let _currents = sim.phase_currents(); // sampled at the end of the previous step, A
//!     let _rotor = sim.angle();             // rad in 0..2π, or an EncoderError
//!     sim.set_duties([0.55, 0.475, 0.475]); // applied during the next step
//!     sim.step(50e-6);                      // one 20 kHz period
//! }
//! assert!(sim.true_dq_currents()[0] > 0.0);
//! ```
#![no_std]
#![deny(missing_docs)]

pub mod delayed;
pub mod faults;
pub mod indexed;
pub mod inverter;
pub mod mechanics;
pub mod motor;
pub mod noise;
pub mod params;
pub mod period;
pub mod pmsm;
mod rounding;
pub mod sensors;
pub mod ziggurat;

pub use delayed::DelayedPwm;
pub use faults::{ActiveFaults, FaultKind, FaultPlan, RandomFaults, ScheduledFault};
pub use indexed::IndexedEncoder;
pub use inverter::StageState;
pub use mechanics::{Gravity, JointMechanics};
pub use motor::{EnergyLedger, SimMotor};
pub use params::{ParamError, SimMotorParams};
