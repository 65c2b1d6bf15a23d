//! Test-only hardware for the core's unit tests: readings set directly, outputs recorded.
#![cfg(test)]

use protocol::MotorConfig;

use crate::hardware::{BusVoltage, CurrentSense, Encoder, EncoderError, GateDriver, PhasePwm};

/// Hardware whose readings the test sets directly; its largest duty is `DUTY_PERMILLE`/1000.
pub struct Scripted<const DUTY_PERMILLE: u32 = 1000> {
    /// Phase currents read, A.
    pub currents: [f32; 3],
    /// Bus voltage read, V.
    pub bus: f32,
    /// Encoder reading, rad.
    pub angle: Result<f32, EncoderError>,
    /// Gate-driver fault read.
    pub fault: bool,
    /// Last duties written.
    pub duties: [f32; 3],
    /// Outputs switching.
    pub enabled: bool,
    /// Low sides on.
    pub braking: bool,
    /// The stage's hardware trip is active (reported on every call while set).
    pub hardware_trip: bool,
    /// How many times the current loop asked for the hardware trip.
    pub trips_taken: u32,
}

impl Scripted {
    /// A full-duty stage at rest: 24 V bus, rotor at 0, no current.
    pub fn new() -> Self {
        Scripted::<1000>::with_duty_limit()
    }
}

impl<const D: u32> Scripted<D> {
    /// As [`Scripted::new`] with this type's duty limit.
    pub fn with_duty_limit() -> Self {
        Self {
            currents: [0.0; 3],
            bus: 24.0,
            angle: Ok(0.0),
            fault: false,
            duties: [0.5; 3],
            enabled: false,
            braking: false,
            hardware_trip: false,
            trips_taken: 0,
        }
    }
}

impl<const D: u32> PhasePwm for Scripted<D> {
    const DUTY_MAX: f32 = D as f32 / 1000.0;
    fn set_duties(&mut self, duties: [f32; 3]) {
        self.duties = duties;
    }
    fn enable(&mut self) {
        self.enabled = true;
        self.braking = false;
    }
    fn disable(&mut self) {
        self.enabled = false;
        self.braking = false;
    }
    fn brake(&mut self) {
        self.enabled = false;
        self.braking = true;
    }
    fn is_enabled(&self) -> bool {
        self.enabled
    }
    fn take_hardware_trip(&mut self) -> bool {
        self.trips_taken += 1;
        self.hardware_trip
    }
}
impl<const D: u32> CurrentSense for Scripted<D> {
    fn phase_currents(&mut self) -> [f32; 3] {
        self.currents
    }
}
impl<const D: u32> BusVoltage for Scripted<D> {
    fn bus_voltage(&mut self) -> f32 {
        self.bus
    }
}
impl<const D: u32> Encoder for Scripted<D> {
    fn angle(&mut self) -> Result<f32, EncoderError> {
        self.angle
    }
}
impl<const D: u32> GateDriver for Scripted<D> {
    fn fault(&mut self) -> bool {
        self.fault
    }
}

/// A small 7-pole-pair test motor.
pub fn motor() -> MotorConfig {
    MotorConfig {
        pole_pairs: 7,
        resistance: 0.5,
        inductance: 3e-4,
        torque_constant: 0.08,
        gear_ratio: 1.0,
        direction: 1,
        encoder_offset: 0.3,
        joint_offset: 0.0,
        current_bandwidth: 6000.0,
    }
}
