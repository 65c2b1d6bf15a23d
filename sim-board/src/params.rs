//! The physical parameters of one emulated joint: motor, inverter, sensors and mechanics.

use protocol::{JointDynamics, MotorConfig};

/// Everything that defines one emulated joint. Angles in rad, currents in A, voltages in V,
/// resistances in Ω, inductances in H, inertias in kg·m², torques in N·m, times in s.
///
/// The defaults ([`SimMotorParams::default`]) describe a small PMSM on a B-G431B-ESC1-class
/// driver behind a 100:1 gear: 24 V bus, R = 0.5 Ω, L = 0.3 mH (L/R = 0.6 ms), 7 pole pairs,
/// λ = 1 mWb, so the torque constant is 1.5·7·0.001 = 10.5 mN·m/A and the joint sees
/// 1.05 N·m per amp of q current (≈ 4 N·m at 3.8 A, 10 N·m at 9.5 A). The no-load speed at
/// 24 V is about 1980 rad/s at the rotor, 19.8 rad/s at the joint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimMotorParams {
    /// Pole pairs p.
    pub pole_pairs: u8,
    /// Phase resistance R, Ω (> 0).
    pub resistance: f32,
    /// Phase inductance L = Ld = Lq, H (> 0).
    pub inductance: f32,
    /// Permanent-magnet flux linkage λ (phase peak), Wb. Torque constant = 1.5·p·λ.
    pub flux_linkage: f32,
    /// Motor turns per joint turn (≥ 1).
    pub gear_ratio: f32,
    /// +1 or −1: sign between the rotor angle (the encoder's) and the joint angle.
    pub direction: i8,
    /// The true electrical angle at encoder zero, rad: the rotor's d axis lies at electrical
    /// angle `p·encoder_angle + encoder_offset` from phase a (as `protocol::MotorConfig` defines it). A firmware configured with the
    /// same `encoder_offset` is aligned; any other value is a calibration error.
    pub encoder_offset: f32,
    /// Joint angle at encoder zero (rotor angle 0, turn 0), rad.
    pub joint_offset: f32,
    /// Inertia of the link at the joint, kg·m² (rotor inertia excluded).
    pub load_inertia: f32,
    /// Rotor inertia at the motor shaft, kg·m²; it adds `gear_ratio²·rotor_inertia` at the joint.
    pub rotor_inertia: f32,
    /// Viscous friction at the joint, N·m/(rad/s).
    pub viscous: f32,
    /// Coulomb (sliding) friction at the joint, N·m.
    pub coulomb: f32,
    /// Static friction (break-away torque) at the joint, N·m; applies inside the stiction band.
    pub static_friction: f32,
    /// Stiction band: below this joint speed, rad/s, friction up to `static_friction` holds.
    pub stiction_velocity: f32,
    /// Nominal DC bus voltage, V.
    pub bus_voltage: f32,
    /// Standard deviation of the bus-voltage measurement noise, V.
    pub bus_noise_std: f32,
    /// Current-sense ADC resolution, bits (1..=24).
    pub adc_bits: u8,
    /// Current-sense full scale: readings saturate at ±`adc_range`, A.
    pub adc_range: f32,
    /// Per-phase current-sense gain (1.0 = exact).
    pub adc_gain: [f32; 3],
    /// Per-phase current-sense offset, A.
    pub adc_offset: [f32; 3],
    /// Standard deviation of the current-sense noise, A (before quantisation).
    pub adc_noise_std: f32,
    /// Encoder resolution, bits per turn (1..=24; 14 for an AS5047P).
    pub encoder_bits: u8,
    /// Longest electrical integration sub-step, s, where sub-steps are used: with the power
    /// stage off or a phase open (freewheel diodes, open-phase faults) each `step(dt)` is
    /// split into `ceil(dt / electrical_max_substep)` exactly discretised sub-steps. Driving
    /// or braking with every phase connected, a step is solved exactly as one whole period
    /// ([`crate::period`]) whatever this is.
    pub electrical_max_substep: f32,
    /// A shorted phase leg makes the gate driver report a fault when its short current is at
    /// least this, A.
    pub gate_trip_current: f32,
}

impl Default for SimMotorParams {
    fn default() -> Self {
        Self {
            pole_pairs: 7,
            resistance: 0.5,
            inductance: 0.3e-3,
            flux_linkage: 1.0e-3,
            gear_ratio: 100.0,
            direction: 1,
            encoder_offset: 0.0,
            joint_offset: 0.0,
            load_inertia: 0.012,
            rotor_inertia: 0.0,
            viscous: 0.05,
            coulomb: 0.02,
            static_friction: 0.03,
            stiction_velocity: 1.0e-3,
            bus_voltage: 24.0,
            bus_noise_std: 0.05,
            adc_bits: 12,
            adc_range: 25.0,
            adc_gain: [1.0; 3],
            adc_offset: [0.0; 3],
            adc_noise_std: 0.02,
            encoder_bits: 14,
            electrical_max_substep: 12.5e-6,
            gate_trip_current: 40.0,
        }
    }
}

/// A parameter [`SimMotorParams::validate`] refused, named by its field.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ParamError {
    /// `pole_pairs` is 0.
    PolePairs,
    /// `resistance` not finite and > 0.
    Resistance,
    /// `inductance` not finite and > 0.
    Inductance,
    /// `flux_linkage` not finite and ≥ 0.
    FluxLinkage,
    /// `gear_ratio` not finite and ≥ 1.
    GearRatio,
    /// `direction` neither +1 nor −1.
    Direction,
    /// `encoder_offset` or `joint_offset` not finite.
    Offset,
    /// Inertias not finite and ≥ 0, or the total joint inertia is not > 0.
    Inertia,
    /// Friction values not finite and ≥ 0, or `static_friction` < `coulomb`.
    Friction,
    /// `bus_voltage` not finite and > 0, or `bus_noise_std` not finite and ≥ 0.
    Bus,
    /// ADC bits outside 1..=24, range not > 0, or gain/offset/noise not finite.
    Adc,
    /// `encoder_bits` outside 1..=24.
    Encoder,
    /// `electrical_max_substep` not finite and > 0.
    Substep,
    /// `gate_trip_current` not finite and > 0.
    GateTrip,
}

impl core::fmt::Display for ParamError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "invalid simulation parameter: {self:?}")
    }
}

impl core::error::Error for ParamError {}

impl SimMotorParams {
    /// Parameters consistent with a firmware configured with `motor` and `dynamics`:
    /// the same pole pairs, R, L, gear, direction and offsets, λ = torque_constant / (1.5·p),
    /// the joint's inertia as `load_inertia` (rotor inertia 0, so the total equals Jn),
    /// viscous and Coulomb friction as given (static friction = Coulomb); everything else
    /// (bus, sensors) from [`SimMotorParams::default`].
    pub fn matching(motor: &MotorConfig, dynamics: &JointDynamics) -> Self {
        let pole_pairs = motor.pole_pairs.max(1);
        Self {
            pole_pairs,
            resistance: motor.resistance,
            inductance: motor.inductance,
            flux_linkage: motor.torque_constant / (1.5 * pole_pairs as f32),
            gear_ratio: motor.gear_ratio,
            direction: if motor.direction < 0 { -1 } else { 1 },
            encoder_offset: motor.encoder_offset,
            joint_offset: motor.joint_offset,
            load_inertia: dynamics.inertia,
            rotor_inertia: 0.0,
            viscous: dynamics.viscous,
            coulomb: dynamics.coulomb,
            static_friction: dynamics.coulomb,
            ..Self::default()
        }
    }

    /// A [`MotorConfig`] describing this motor, for configuring the firmware consistently.
    /// `current_bandwidth` is the current-loop bandwidth to put in it, rad/s.
    pub fn motor_config(&self, current_bandwidth: f32) -> MotorConfig {
        MotorConfig {
            pole_pairs: self.pole_pairs,
            resistance: self.resistance,
            inductance: self.inductance,
            torque_constant: self.torque_constant(),
            gear_ratio: self.gear_ratio,
            direction: self.direction,
            encoder_offset: self.encoder_offset,
            joint_offset: self.joint_offset,
            current_bandwidth,
        }
    }

    /// A [`JointDynamics`] describing this joint (total inertia, viscous, Coulomb).
    pub fn joint_dynamics(&self) -> JointDynamics {
        JointDynamics {
            inertia: self.joint_inertia() as f32,
            viscous: self.viscous,
            coulomb: self.coulomb,
        }
    }

    /// Motor torque constant 1.5·p·λ, N·m/A (q-axis current).
    pub fn torque_constant(&self) -> f32 {
        1.5 * self.pole_pairs as f32 * self.flux_linkage
    }

    /// Total inertia seen at the joint, `load_inertia + gear_ratio²·rotor_inertia`, kg·m².
    pub fn joint_inertia(&self) -> f64 {
        let n = self.gear_ratio as f64;
        self.load_inertia as f64 + n * n * self.rotor_inertia as f64
    }

    /// Electrical time constant L/R, s.
    pub fn electrical_time_constant(&self) -> f32 {
        self.inductance / self.resistance
    }

    /// Checks every field; the first bad one is returned.
    pub fn validate(&self) -> Result<(), ParamError> {
        let pos = |x: f32| x.is_finite() && x > 0.0;
        let nonneg = |x: f32| x.is_finite() && x >= 0.0;
        if self.pole_pairs == 0 {
            return Err(ParamError::PolePairs);
        }
        if !pos(self.resistance) {
            return Err(ParamError::Resistance);
        }
        if !pos(self.inductance) {
            return Err(ParamError::Inductance);
        }
        if !nonneg(self.flux_linkage) {
            return Err(ParamError::FluxLinkage);
        }
        if !(self.gear_ratio.is_finite() && self.gear_ratio >= 1.0) {
            return Err(ParamError::GearRatio);
        }
        if self.direction != 1 && self.direction != -1 {
            return Err(ParamError::Direction);
        }
        if !(self.encoder_offset.is_finite() && self.joint_offset.is_finite()) {
            return Err(ParamError::Offset);
        }
        let total = self.joint_inertia();
        let inertia_ok = nonneg(self.load_inertia)
            && nonneg(self.rotor_inertia)
            && total.is_finite()
            && total > 0.0;
        if !inertia_ok {
            return Err(ParamError::Inertia);
        }
        if !(nonneg(self.viscous)
            && nonneg(self.coulomb)
            && nonneg(self.static_friction)
            && nonneg(self.stiction_velocity))
            || self.static_friction < self.coulomb
        {
            return Err(ParamError::Friction);
        }
        if !(pos(self.bus_voltage) && nonneg(self.bus_noise_std)) {
            return Err(ParamError::Bus);
        }
        let finite3 = |a: [f32; 3]| a.iter().all(|x| x.is_finite());
        if !(1..=24).contains(&self.adc_bits)
            || !pos(self.adc_range)
            || !finite3(self.adc_gain)
            || !finite3(self.adc_offset)
            || !nonneg(self.adc_noise_std)
        {
            return Err(ParamError::Adc);
        }
        if !(1..=24).contains(&self.encoder_bits) {
            return Err(ParamError::Encoder);
        }
        if !pos(self.electrical_max_substep) {
            return Err(ParamError::Substep);
        }
        if !pos(self.gate_trip_current) {
            return Err(ParamError::GateTrip);
        }
        Ok(())
    }

    /// These parameters with every sensor made ideal-but-quantised: no ADC noise, gain error or
    /// offset, no bus noise. Handy for plant checks.
    pub fn noiseless(self) -> Self {
        Self {
            adc_gain: [1.0; 3],
            adc_offset: [0.0; 3],
            adc_noise_std: 0.0,
            bus_noise_std: 0.0,
            ..self
        }
    }

    /// These parameters without friction (viscous, Coulomb and static all 0).
    pub fn frictionless(self) -> Self {
        Self {
            viscous: 0.0,
            coulomb: 0.0,
            static_friction: 0.0,
            ..self
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_give_the_documented_torque() {
        let p = SimMotorParams::default();
        assert_eq!(p.validate(), Ok(()));
        let joint_torque_per_amp = p.torque_constant() * p.gear_ratio;
        assert!(
            (joint_torque_per_amp - 1.05).abs() < 1e-4,
            "{joint_torque_per_amp}"
        );
    }

    #[test]
    fn matching_round_trips_the_motor_config() {
        let p = SimMotorParams {
            direction: -1,
            encoder_offset: 0.3,
            joint_offset: -0.2,
            ..SimMotorParams::default()
        };
        let cfg = p.motor_config(2000.0);
        let q = SimMotorParams::matching(&cfg, &p.joint_dynamics());
        assert_eq!(q.validate(), Ok(()));
        assert!((q.flux_linkage - p.flux_linkage).abs() < 1e-9);
        assert_eq!(q.direction, -1);
        assert_eq!(q.encoder_offset, 0.3);
        assert_eq!(q.joint_offset, -0.2);
        assert!((q.joint_inertia() - p.joint_inertia()).abs() < 1e-9);
    }

    #[test]
    fn bad_fields_are_named() {
        let bad = SimMotorParams {
            resistance: 0.0,
            ..SimMotorParams::default()
        };
        assert_eq!(bad.validate(), Err(ParamError::Resistance));
        let bad = SimMotorParams {
            static_friction: 0.001,
            ..SimMotorParams::default()
        };
        assert_eq!(bad.validate(), Err(ParamError::Friction));
    }
}
