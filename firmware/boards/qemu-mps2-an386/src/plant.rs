//! The emulated joint the firmware servos inside QEMU.
//!
//! sim-board's [`SimMotor`] with its default parameters ([`SimMotorParams::default`]: a
//! 7-pole-pair PMSM, 0.5 Ω, 0.3 mH, 1.05 N·m/A at the joint behind a 100:1 gear, 24 V bus,
//! 0.012 kg·m² link, viscous 0.05 N·m·s/rad, Coulomb 0.02 N·m, 12-bit current sense, 14-bit
//! encoder), no gravity, seeded with [`SEED`] and starting at rest at [`START_ANGLE`]. A host
//! configures the firmware to match with `SimMotorParams::default().motor_config(..)` and
//! `.joint_dynamics()`.
//!
//! One change from the defaults: one electrical sub-step per PWM period
//! ([`ELECTRICAL_SUBSTEP`]) instead of four. sim-board integrates the windings exactly for a
//! constant applied voltage, so this only coarsens how the back-EMF is followed within a
//! 50 µs period, and it halves the emulation cost: sim-board computes in f64, which the
//! Cortex-M4F does in software, so the plant dominates what QEMU executes (measured: 2 s of
//! device time took 7.0 s of wall time with four sub-steps, 3.75 s with one).
//!
//! The bridge switches only while the power stage's output enable
//! ([`crate::power_stage::OutputEnable`], a register of the emulated machine) is set: the
//! firmware's `enable` / `brake` set it and `disable` clears it, and every period the plant
//! reads it back, so a fault path that clears it turns the bridge off (every switch off, the
//! motor coasting on its freewheel diodes) without the firmware's PWM driver being involved.

use crate::power_stage::OutputEnable;
use firmware::hardware::{BusVoltage, CurrentSense, Encoder, EncoderError, GateDriver, PhasePwm};
use sim_board::{DelayedPwm, ParamError, SimMotor, SimMotorParams};

/// Seed of the emulated joint's noise (current sense, bus voltage): same seed, same run.
pub const SEED: u64 = 0x5eed_0386;
/// Longest electrical integration step of the plant, s: one 20 kHz PWM period.
pub const ELECTRICAL_SUBSTEP: f32 = 50e-6;
/// Joint angle at power-up, rad. Within one motor turn (2π/100 rad) above the joint offset,
/// so the firmware's turn counter, which starts at zero, gives the absolute angle.
pub const START_ANGLE: f64 = 0.01;

/// What the firmware last asked of the bridge.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Asked {
    /// Every switch off.
    Off,
    /// Low sides on (windings shorted).
    Brake,
    /// Switching at the duties.
    Drive,
}

/// The emulated joint: sim-board's [`DelayedPwm`] (duties take effect one PWM period after
/// the firmware writes them, as a timer's preload registers apply them) behind the power
/// stage's output enable.
pub struct SimJoint {
    pwm: DelayedPwm,
    enable: OutputEnable,
    asked: Asked,
}

impl SimJoint {
    /// `pwm` behind the output enable `enable`, which is switched off.
    pub fn new(pwm: DelayedPwm, mut enable: OutputEnable) -> Self {
        enable.set(false);
        let mut joint = Self {
            pwm,
            enable,
            asked: Asked::Off,
        };
        joint.apply();
        joint
    }

    /// Advances the motor by one PWM period `dt` (s), with the bridge in the state the output
    /// enable allows now.
    pub fn step(&mut self, dt: f32) {
        self.apply();
        self.pwm.step(dt);
    }

    /// Whether the power stage's outputs are enabled (the register, as it reads now).
    pub fn output_enabled(&self) -> bool {
        self.enable.is_on()
    }

    /// The emulated motor (true state).
    pub fn sim(&self) -> &SimMotor {
        self.pwm.sim()
    }

    /// What the bridge does: what the firmware asked while the outputs are enabled,
    /// every switch off when they are not.
    fn apply(&mut self) {
        match (self.enable.is_on(), self.asked) {
            (true, Asked::Drive) => self.pwm.enable(),
            (true, Asked::Brake) => self.pwm.brake(),
            _ => self.pwm.disable(),
        }
    }
}

impl PhasePwm for SimJoint {
    const DUTY_MAX: f32 = <DelayedPwm as PhasePwm>::DUTY_MAX;

    fn set_duties(&mut self, duties: [f32; 3]) {
        self.pwm.set_duties(duties);
    }
    fn enable(&mut self) {
        self.asked = Asked::Drive;
        self.enable.set(true);
        self.apply();
    }
    fn disable(&mut self) {
        self.asked = Asked::Off;
        self.enable.set(false);
        self.apply();
    }
    fn brake(&mut self) {
        self.asked = Asked::Brake;
        self.enable.set(true);
        self.apply();
    }
    /// Switching: asked to drive, and the outputs enabled.
    fn is_enabled(&self) -> bool {
        self.asked == Asked::Drive && self.enable.is_on()
    }
}

impl CurrentSense for SimJoint {
    fn phase_currents(&mut self) -> [f32; 3] {
        self.pwm.phase_currents()
    }
}

impl BusVoltage for SimJoint {
    fn bus_voltage(&mut self) -> f32 {
        self.pwm.bus_voltage()
    }
}

impl Encoder for SimJoint {
    fn angle(&mut self) -> Result<f32, EncoderError> {
        self.pwm.angle()
    }
}

impl GateDriver for SimJoint {
    fn fault(&mut self) -> bool {
        self.pwm.fault()
    }
    fn over_temperature(&mut self) -> bool {
        self.pwm.over_temperature()
    }
}

/// The emulated joint: default parameters but [`ELECTRICAL_SUBSTEP`], [`SEED`],
/// [`START_ANGLE`], behind the output enable `enable`.
pub fn new_joint(enable: OutputEnable) -> Result<SimJoint, ParamError> {
    let params = SimMotorParams {
        electrical_max_substep: ELECTRICAL_SUBSTEP,
        ..SimMotorParams::default()
    };
    let mut sim = SimMotor::new(params, SEED)?;
    sim.set_joint_state(START_ANGLE, 0.0);
    Ok(SimJoint::new(DelayedPwm::new(sim), enable))
}

#[cfg(test)]
mod tests {
    use super::*;
    use sim_board::StageState;

    #[test]
    fn the_bridge_switches_only_while_the_output_enable_is_set() {
        let mut joint = new_joint(OutputEnable::in_memory()).expect("default parameters");
        assert!(!joint.output_enabled());
        joint.enable();
        joint.step(50e-6);
        assert!(joint.output_enabled() && joint.is_enabled());
        assert_eq!(joint.sim().stage(), StageState::Drive);
        // A fault path clears the register behind the driver's back: the bridge is off from
        // the next period on, and the driver sees it.
        // SAFETY: the test's own word, as fail_safe::power_stage_off stores to the register.
        let mut same = unsafe { OutputEnable::new(joint.enable.address()) };
        same.set(false);
        joint.step(50e-6);
        assert_eq!(joint.sim().stage(), StageState::Off);
        assert!(!joint.is_enabled());
        joint.brake();
        joint.step(50e-6);
        assert_eq!(joint.sim().stage(), StageState::Brake);
        joint.disable();
        joint.step(50e-6);
        assert_eq!(joint.sim().stage(), StageState::Off);
        assert!(!joint.output_enabled());
    }
}
