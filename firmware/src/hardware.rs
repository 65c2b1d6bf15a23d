//! The hardware the control core needs, one small trait per capability.
//!
//! A board crate implements these over its chip's peripherals; `sim-board` implements them
//! over an emulated motor driver. The control core depends on nothing else, so the very code
//! that runs in the interrupt handlers also runs in host tests.
//!
//! The traits are deliberately narrow and infallible where the hardware is: a PWM timer
//! cannot fail to take a duty, while an encoder can stop answering.

/// A three-phase inverter driven by centre-aligned PWM.
pub trait PhasePwm {
    /// The largest duty the inverter can be given, fraction of the period (`0.5..=1.0`). A
    /// stage with low-side shunts needs the low side on for a while each period, so its
    /// limit is below 1. The current loop limits its voltage vector so that no duty exceeds
    /// it (see [`crate::current_loop::modulation_limit`]) and reports that as
    /// `voltage_limited`: a board must never have to clip a duty itself.
    const DUTY_MAX: f32 = 1.0;

    /// Sets the three phase duties, each in `0.0..=DUTY_MAX` (fraction of the period the
    /// high-side switch is on). The three are latched together at the next PWM period.
    fn set_duties(&mut self, duties: [f32; 3]);
    /// Enables the power stage (gate driver on, outputs switching).
    fn enable(&mut self);
    /// Disables the power stage: every switch off, the motor coasts.
    fn disable(&mut self);
    /// Brakes: all low-side switches on, shorting the windings.
    fn brake(&mut self);
    /// Whether the outputs are switching.
    fn is_enabled(&self) -> bool;
    /// Whether the stage's own hardware protection has cut the outputs since the last call
    /// (for example comparators on the phase currents wired to the PWM timer's break input),
    /// acknowledging it. The current loop latches it as its over-current trip, exactly like a
    /// sampled phase current above `current_max`; a protection that is still active reports
    /// `true` again on the next call. Called once per current-loop period. Default: the stage
    /// has no hardware trip.
    #[inline(always)]
    fn take_hardware_trip(&mut self) -> bool {
        false
    }
}

/// Phase-current sensing, sampled at the PWM centre.
pub trait CurrentSense {
    /// The three phase currents of the latest sample, A (positive into the motor).
    fn phase_currents(&mut self) -> [f32; 3];
}

/// DC bus voltage sensing.
pub trait BusVoltage {
    /// The DC bus voltage, V.
    fn bus_voltage(&mut self) -> f32;
}

/// Why an encoder read failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EncoderError {
    /// No answer (cable off, sensor unpowered).
    NoResponse,
    /// An answer that failed its own check (parity, magnet out of range).
    BadData,
}

/// Absolute single-turn rotor position sensor on the motor shaft.
pub trait Encoder {
    /// Mechanical rotor angle in `0.0..TAU`, rad.
    fn angle(&mut self) -> Result<f32, EncoderError>;
}

/// The gate driver's fault output, and the power stage's temperature protection.
pub trait GateDriver {
    /// Whether the gate driver reports a fault (short, supply, a failed board self-check).
    fn fault(&mut self) -> bool;
    /// Whether the power stage is over its temperature limit (a distinct fault,
    /// [`protocol::FaultCode::OverTemperature`]). Called right after [`GateDriver::fault`] in
    /// each period. Default: the stage has no temperature protection.
    #[inline(always)]
    fn over_temperature(&mut self) -> bool {
        false
    }
}

/// A free-running CPU cycle counter, for measuring loop timing.
pub trait CycleCounter {
    /// Cycles since an arbitrary origin; wraps. Returns 0 where there is none (QEMU).
    fn cycles(&self) -> u32;
}

/// Everything one joint's motor stage provides. Blanket-implemented.
pub trait MotorHardware: PhasePwm + CurrentSense + BusVoltage + Encoder + GateDriver {}

impl<T: PhasePwm + CurrentSense + BusVoltage + Encoder + GateDriver> MotorHardware for T {}
