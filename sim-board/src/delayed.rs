//! A [`SimMotor`] whose PWM duties take effect one period after the firmware writes them.
//!
//! On a real board the timer's preload registers apply new duties at the next PWM update, so
//! the current loop's output acts one period late; [`SimMotor`] itself applies duties at its
//! next `step`. Wrapping it in [`DelayedPwm`] adds that one-period computation delay; enable,
//! disable and brake still act at once, as a gate driver's enable does.

use crate::SimMotor;
use firmware::hardware::{BusVoltage, CurrentSense, Encoder, EncoderError, GateDriver, PhasePwm};

/// [`SimMotor`] with one PWM period of duty delay (see the module docs).
pub struct DelayedPwm {
    sim: SimMotor,
    pending: [f32; 3],
}

impl DelayedPwm {
    /// Wraps `sim`; the duties pending for the first period are 0.5 (zero voltage).
    pub fn new(sim: SimMotor) -> Self {
        Self {
            sim,
            pending: [0.5; 3],
        }
    }

    /// Advances the motor by one PWM period `dt` (s), then latches the duties written
    /// during it.
    pub fn step(&mut self, dt: f32) {
        self.sim.step(dt);
        self.sim.set_duties(self.pending);
    }

    /// As [`DelayedPwm::step`], with the joint moving at `velocity` (rad/s) through the
    /// period instead of by its own mechanics ([`SimMotor::step_electrical`] from the present
    /// angle, as a rig that integrates the joints itself drives it). Returns the motor's mean
    /// joint torque over the period, N·m.
    pub fn step_at_speed(&mut self, dt: f32, velocity: f64) -> f64 {
        let angle = self.sim.joint_angle();
        let torque = self.sim.step_electrical(dt, angle, velocity);
        self.sim.set_duties(self.pending);
        torque
    }

    /// The emulated motor (true state).
    pub fn sim(&self) -> &SimMotor {
        &self.sim
    }

    /// The emulated motor, to set loads, faults or the joint state.
    pub fn sim_mut(&mut self) -> &mut SimMotor {
        &mut self.sim
    }
}

impl PhasePwm for DelayedPwm {
    fn set_duties(&mut self, duties: [f32; 3]) {
        self.pending = duties;
    }
    fn enable(&mut self) {
        self.sim.enable();
    }
    fn disable(&mut self) {
        self.sim.disable();
    }
    fn brake(&mut self) {
        self.sim.brake();
    }
    fn is_enabled(&self) -> bool {
        self.sim.is_enabled()
    }
}

impl CurrentSense for DelayedPwm {
    fn phase_currents(&mut self) -> [f32; 3] {
        self.sim.phase_currents()
    }
}

impl BusVoltage for DelayedPwm {
    fn bus_voltage(&mut self) -> f32 {
        self.sim.bus_voltage()
    }
}

impl Encoder for DelayedPwm {
    fn angle(&mut self) -> Result<f32, EncoderError> {
        self.sim.angle()
    }
}

impl GateDriver for DelayedPwm {
    fn fault(&mut self) -> bool {
        self.sim.fault()
    }
}
