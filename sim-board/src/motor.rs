//! [`SimMotor`]: one emulated joint (driver, PMSM, gear, sensors) behind the firmware's
//! hardware traits.

use core::f64::consts::TAU;

/// 2π as f32.
const TAU_F32: f32 = core::f32::consts::TAU;

use firmware::hardware::{
    BusVoltage, CurrentSense, CycleCounter, Encoder, EncoderError, GateDriver, PhasePwm,
};
use firmware::math;

use crate::faults::{ActiveFaults, FaultPlan};
use crate::inverter::{self, StageState};
use crate::mechanics::{Gravity, JointMechanics};
use crate::noise::NoiseSource;
use crate::params::{ParamError, SimMotorParams};
use crate::period::{ConnectedPeriod, PeriodOutcome};
use crate::pmsm::{clarke, inverse_clarke, park, Discretisation, PmsmElectrical, SubstepOutcome};
use crate::rounding;
use crate::sensors::{AdcConverter, CurrentAdc, EncoderCounts};

/// Most electrical sub-steps one call integrates (bounds the work of a huge `dt`).
const MAX_SUBSTEPS: f64 = (1u32 << 20) as f64;

/// Noise stream numbers, one per consumer (see [`NoiseSource::new`]).
const STREAM_ADC: u64 = 1;
const STREAM_BUS: u64 = 2;
const STREAM_FAULTS: u64 = 3;

/// Cumulative energy flows since construction, J.
///
/// Electrically `bus = copper_loss + electromechanical + cut_off + Δ(magnetic energy)`, up to
/// rounding in connected periods (solved exactly) and to the sub-step quadrature of the copper
/// loss in freewheel/open-phase sub-steps.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EnergyLedger {
    /// Drawn from the DC bus (negative = returned to it), J.
    pub bus: f64,
    /// Dissipated in the winding resistance, J.
    pub copper_loss: f64,
    /// Converted from electrical to mechanical (work of the motor torque on the rotor), J.
    pub electromechanical: f64,
    /// Dissipated by joint friction (viscous + Coulomb), J (internal mechanics only).
    pub friction_loss: f64,
    /// Magnetic energy dropped when a current was cut off at once (an open-phase fault, the
    /// residue of a diode's current zero inside a sub-step), J.
    pub cut_off: f64,
}

/// One emulated joint: inverter, PMSM, gear, joint mechanics, current/bus/encoder sensors
/// and scheduled faults. Implements every trait of [`firmware::hardware`].
///
/// Use: the firmware (or a test) reads the sensors and writes duties through the traits,
/// then calls [`SimMotor::step`] once per PWM period. Duties and stage changes take effect
/// at the next step; the sensor readings are sampled at the end of each step (the next PWM
/// centre), so reading them twice gives the same values.
///
/// Conventions (the firmware's): rotor angle φ = direction·gear_ratio·(θ − joint_offset),
/// the encoder reads φ mod 2π; the electrical angle the firmware computes is
/// `p·encoder_angle + encoder_offset`, and the true d axis is at `p·φ + params.encoder_offset`;
/// joint torque = gear_ratio·torque_constant·iq·direction. A firmware unwraps the
/// single-turn encoder from turn 0 at its first reading, so its joint angle equals
/// [`SimMotor::joint_angle`] only if the rotor starts within turn 0 (rotor angle in `0..2π`).
///
/// Two ways to run the mechanics:
/// - [`SimMotor::step`]: the joint is integrated here (inertia, friction, [`Gravity`],
///   external torque);
/// - [`SimMotor::step_electrical`]: a caller integrating coupled dynamics (a whole arm)
///   passes the joint state in and gets the motor's joint torque back.
#[derive(Debug, Clone)]
pub struct SimMotor {
    params: SimMotorParams,
    mechanics: JointMechanics,
    adc: [AdcConverter; 3],
    encoder: EncoderCounts,
    electrical: PmsmElectrical,
    discretisation: Discretisation,
    discretised_dt: f32,
    substeps: u32,
    /// The latest sub-step angle increment ωe·h, rad, and its `(sin, cos)`.
    rotation: (f32, (f32, f32)),
    /// The exact whole-period constants for the latest connected period's length and speed.
    period: ConnectedPeriod,
    stage: StageState,
    duties: [f32; 3],
    pending_duties: [f32; 3],
    angle: f64,
    velocity: f64,
    time: f64,
    external_torque: f64,
    gravity: Gravity,
    bus_nominal: f32,
    plan: FaultPlan,
    active: ActiveFaults,
    adc_noise: NoiseSource,
    bus_noise: NoiseSource,
    fault_noise: NoiseSource,
    current_reading: [f32; 3],
    bus_reading: f32,
    encoder_failure: Option<EncoderError>,
    encoder_frozen: Option<f32>,
    last_encoder: f32,
    /// The joint angle `last_encoder` was read at, rad (NaN: none yet).
    last_encoder_at: f64,
    motor_torque: f64,
    energy: EnergyLedger,
}

impl SimMotor {
    /// A joint at rest at joint angle `params.joint_offset` (rotor angle 0), power stage off,
    /// duties 0.5, no faults, noise drawn from `seed`. Fails if `params` does not validate.
    pub fn new(params: SimMotorParams, seed: u64) -> Result<Self, ParamError> {
        params.validate()?;
        let adc = core::array::from_fn(|k| {
            CurrentAdc {
                gain: params.adc_gain[k],
                offset: params.adc_offset[k],
                noise_std: params.adc_noise_std,
                bits: params.adc_bits,
                range: params.adc_range,
            }
            .converter()
        });
        let mechanics = JointMechanics {
            inertia: params.joint_inertia(),
            viscous: params.viscous as f64,
            coulomb: params.coulomb as f64,
            static_friction: params.static_friction as f64,
            stiction_velocity: params.stiction_velocity as f64,
        };
        let h = params.electrical_max_substep;
        let mut motor = Self {
            params,
            mechanics,
            adc,
            encoder: EncoderCounts::new(params.encoder_bits),
            electrical: PmsmElectrical::default(),
            discretisation: Discretisation::new(params.resistance, params.inductance, h),
            discretised_dt: h,
            substeps: 1,
            rotation: (0.0, (0.0, 1.0)),
            period: ConnectedPeriod::new(
                params.resistance,
                params.inductance,
                params.flux_linkage,
                h,
                0.0,
            ),
            stage: StageState::Off,
            duties: [0.5; 3],
            pending_duties: [0.5; 3],
            angle: params.joint_offset as f64,
            velocity: 0.0,
            time: 0.0,
            external_torque: 0.0,
            gravity: Gravity::None,
            bus_nominal: params.bus_voltage,
            plan: FaultPlan::new(),
            active: ActiveFaults::default(),
            adc_noise: NoiseSource::new(seed, STREAM_ADC),
            bus_noise: NoiseSource::new(seed, STREAM_BUS),
            fault_noise: NoiseSource::new(seed, STREAM_FAULTS),
            current_reading: [0.0; 3],
            bus_reading: params.bus_voltage,
            encoder_failure: None,
            encoder_frozen: None,
            last_encoder: 0.0,
            last_encoder_at: f64::NAN,
            motor_torque: 0.0,
            energy: EnergyLedger::default(),
        };
        motor.sample_sensors();
        Ok(motor)
    }

    /// This motor with fault schedule `plan` (times are simulation time, s).
    pub fn with_fault_plan(mut self, plan: FaultPlan) -> Self {
        self.set_fault_plan(plan);
        self
    }

    /// Replaces the fault schedule; it applies from the next step.
    pub fn set_fault_plan(&mut self, plan: FaultPlan) {
        self.plan = plan;
    }

    /// Restarts every noise stream (ADC, bus, fault draws) from `seed`, as [`SimMotor::new`]
    /// seeded them: a simulation that idled for a varying time before an episode can make the
    /// episode's noise independent of that time.
    pub fn reseed(&mut self, seed: u64) {
        self.adc_noise = NoiseSource::new(seed, STREAM_ADC);
        self.bus_noise = NoiseSource::new(seed, STREAM_BUS);
        self.fault_noise = NoiseSource::new(seed, STREAM_FAULTS);
    }

    /// The fault schedule.
    pub fn fault_plan(&self) -> &FaultPlan {
        &self.plan
    }

    /// The faults active at the latest sensor sample.
    pub fn active_faults(&self) -> &ActiveFaults {
        &self.active
    }

    /// The parameters this motor was built with.
    pub fn params(&self) -> &SimMotorParams {
        &self.params
    }

    /// Advances everything by `dt`, s (normally one PWM period), integrating the joint
    /// mechanics here. Non-positive or non-finite `dt` does nothing.
    pub fn step(&mut self, dt: f32) {
        if !(dt > 0.0 && dt.is_finite()) {
            return;
        }
        let joint_torque = self.advance_electrical(dt);
        let dt64 = dt as f64;
        let applied = joint_torque + self.gravity.torque(self.angle) + self.external_torque;
        let s = self
            .mechanics
            .step(self.angle, self.velocity, applied, dt64);
        self.energy.friction_loss += s.friction_torque * (s.angle - self.angle);
        self.angle = s.angle;
        self.velocity = s.velocity;
        self.time += dt64;
        self.sample_sensors();
    }

    /// Advances the driver and motor by `dt`, s, for a caller that integrates the joint
    /// mechanics itself (e.g. a whole arm with coupled dynamics).
    ///
    /// The joint is taken to be at `joint_angle` (rad) moving at `joint_velocity` (rad/s),
    /// and to move at that constant velocity through the step. Returns the motor's mean
    /// torque at the joint over the step, N·m (gear and direction applied:
    /// `gear_ratio·1.5·p·λ·iq·direction`); the joint's own inertia, friction, gravity and
    /// external torque here are not used. Afterwards the joint state is
    /// `(joint_angle + joint_velocity·dt, joint_velocity)` and the sensors are sampled there;
    /// call [`SimMotor::set_joint_state`] with the integrated state before the firmware next
    /// reads the encoder if it differs. Non-positive or non-finite `dt` returns 0 and only
    /// sets the state.
    pub fn step_electrical(&mut self, dt: f32, joint_angle: f64, joint_velocity: f64) -> f64 {
        self.set_joint_state(joint_angle, joint_velocity);
        if !(dt > 0.0 && dt.is_finite()) {
            return 0.0;
        }
        let joint_torque = self.advance_electrical(dt);
        let dt64 = dt as f64;
        self.angle += self.velocity * dt64;
        self.time += dt64;
        self.sample_sensors();
        joint_torque
    }

    /// Sets the joint angle (rad) and velocity (rad/s). Non-finite values are ignored.
    pub fn set_joint_state(&mut self, joint_angle: f64, joint_velocity: f64) {
        if joint_angle.is_finite() && joint_velocity.is_finite() {
            self.angle = joint_angle;
            self.velocity = joint_velocity;
        }
    }

    /// Sets the external torque applied to the joint (contact, operator), N·m.
    pub fn set_external_torque(&mut self, torque: f64) {
        if torque.is_finite() {
            self.external_torque = torque;
        }
    }

    /// The external torque on the joint, N·m.
    pub fn external_torque(&self) -> f64 {
        self.external_torque
    }

    /// Sets the gravity (position-dependent) load.
    pub fn set_gravity(&mut self, gravity: Gravity) {
        self.gravity = gravity;
    }

    /// Sets the nominal DC bus voltage, V (faults add to it). Non-finite or negative is ignored.
    pub fn set_bus_voltage(&mut self, volts: f32) {
        if volts.is_finite() && volts >= 0.0 {
            self.bus_nominal = volts;
        }
    }

    /// The true DC bus voltage at the latest sample (nominal plus active faults), V.
    pub fn true_bus_voltage(&self) -> f32 {
        (self.bus_nominal + self.active.bus_offset).max(0.0)
    }

    /// Simulation time, s.
    pub fn time(&self) -> f64 {
        self.time
    }

    /// Joint angle, rad.
    pub fn joint_angle(&self) -> f64 {
        self.angle
    }

    /// Joint velocity, rad/s.
    pub fn joint_velocity(&self) -> f64 {
        self.velocity
    }

    /// Unwrapped mechanical rotor angle φ = direction·gear_ratio·(θ − joint_offset), rad.
    pub fn rotor_angle(&self) -> f64 {
        self.rotor_angle_at(self.angle)
    }

    /// Rotor speed, rad/s.
    pub fn rotor_velocity(&self) -> f64 {
        self.params.direction as f64 * self.params.gear_ratio as f64 * self.velocity
    }

    /// The true electrical angle of the rotor's d axis from phase a, `p·φ + encoder_offset`,
    /// in `0..2π`, rad.
    pub fn electrical_angle(&self) -> f32 {
        self.electrical_angle_at(self.angle)
    }

    /// The true phase currents, A (positive into the motor).
    pub fn true_phase_currents(&self) -> [f32; 3] {
        self.electrical.phase_currents()
    }

    /// The true `[id, iq]` in the rotor's true dq frame, A.
    pub fn true_dq_currents(&self) -> [f32; 2] {
        let (s, c) = libm::sincosf(self.electrical_angle());
        park(self.electrical.current, s, c)
    }

    /// The motor's mean torque at the joint over the latest step, N·m.
    pub fn motor_torque(&self) -> f64 {
        self.motor_torque
    }

    /// The power-stage state.
    pub fn stage(&self) -> StageState {
        self.stage
    }

    /// The duties in effect during the latest step.
    pub fn duties(&self) -> [f32; 3] {
        self.duties
    }

    /// Cumulative energy flows since construction.
    pub fn energy(&self) -> &EnergyLedger {
        &self.energy
    }

    /// Magnetic energy stored in the windings now, J.
    pub fn magnetic_energy(&self) -> f64 {
        self.electrical.magnetic_energy(self.params.inductance) as f64
    }

    /// Kinetic energy of the joint now (total joint inertia), J.
    pub fn kinetic_energy(&self) -> f64 {
        self.mechanics.kinetic_energy(self.velocity)
    }

    fn rotor_angle_at(&self, joint_angle: f64) -> f64 {
        self.params.direction as f64
            * self.params.gear_ratio as f64
            * (joint_angle - self.params.joint_offset as f64)
    }

    fn electrical_angle_at(&self, joint_angle: f64) -> f32 {
        let theta = self.params.pole_pairs as f64 * self.rotor_angle_at(joint_angle)
            + self.params.encoder_offset as f64;
        // Turns by a multiply (no division on the per-period path); at a whole turn its
        // rounding can leave the result a hair below 0, which the clamp removes.
        let wrapped = theta - TAU * rounding::floor(theta * (1.0 / TAU));
        (wrapped as f32).clamp(0.0, TAU_F32)
    }

    /// Recomputes the sub-step constants when `dt` changes.
    fn discretise(&mut self, dt: f32) {
        if dt == self.discretised_dt {
            return;
        }
        let n = libm::ceil(dt as f64 / self.params.electrical_max_substep as f64)
            .clamp(1.0, MAX_SUBSTEPS);
        self.substeps = n as u32;
        self.discretisation = Discretisation::new(
            self.params.resistance,
            self.params.inductance,
            (dt as f64 / n) as f32,
        );
        self.discretised_dt = dt;
    }

    /// Latches the duties and integrates the windings over `dt` with the rotor moving at the
    /// current velocity; returns the mean motor torque at the joint, N·m.
    fn advance_electrical(&mut self, dt: f32) -> f64 {
        // The duties are used from this copy, not read back from `self.duties`: reading 12
        // bytes just stored in two parts stalls store forwarding.
        let duties = self.pending_duties;
        self.duties = duties;
        self.discretise(dt);
        let plant = self.plan.active_at(self.time);
        let bus = (self.bus_nominal + plant.bus_offset).max(0.0);
        let p = &self.params;
        let lambda = p.flux_linkage;
        let omega_e = (p.pole_pairs as f64 * self.rotor_velocity()) as f32;
        let connected = !plant.open_phase.iter().any(|&open| open);
        let torque_impulse = if connected && self.stage != StageState::Off {
            // Driving or braking with every phase connected: the terminal voltages hold over
            // the whole period (no diode can change state), so the period is solved exactly
            // in one step (crate::period).
            let terminal = match self.stage {
                StageState::Drive => duties.map(|d| d * bus),
                _ => [0.0; 3],
            };
            let v = clarke(terminal);
            if self.period.h.to_bits() != dt.to_bits()
                || self.period.omega.to_bits() != omega_e.to_bits()
            {
                self.period = ConnectedPeriod::new(p.resistance, p.inductance, lambda, dt, omega_e);
            }
            let start = math::sin_cos(self.electrical_angle_at(self.angle));
            let out = self.period.step(&mut self.electrical, v, start);
            self.book_period(&out)
        } else {
            self.substepped(bus, omega_e, plant.open_phase)
        };
        let rotor_torque = torque_impulse / dt as f64;
        self.motor_torque =
            self.params.direction as f64 * self.params.gear_ratio as f64 * rotor_torque;
        self.motor_torque
    }

    /// Integrates the period in sub-steps of the discretised length, with the back-EMF held
    /// at each sub-step's midpoint angle and the legs chosen afresh each sub-step (freewheel
    /// diodes, open phases); returns the torque impulse on the rotor, N·m·s.
    fn substepped(&mut self, bus: f32, omega_e: f32, open: [bool; 3]) -> f64 {
        let lambda = self.params.flux_linkage;
        let discretisation = self.discretisation;
        let h = discretisation.h;
        // The rotor turns at constant speed through the step: the electrical angle at each
        // sub-step's midpoint is the first one turned by ωe·h per sub-step, so one sincos of
        // the first midpoint and one of the increment (kept while ωe·h stays the same) replace
        // one per sub-step.
        let t_mid = 0.5 * h as f64;
        let (mut s, mut c) =
            math::sin_cos(self.electrical_angle_at(self.angle + self.velocity * t_mid));
        let (ds, dc) = if self.substeps > 1 {
            self.substep_rotation(omega_e * h)
        } else {
            (0.0, 1.0)
        };
        let mut torque_impulse = 0.0f64;
        for _ in 0..self.substeps {
            let emf = [-omega_e * lambda * s, omega_e * lambda * c];
            torque_impulse += self.electrical_substep(bus, emf, (s, c), open, &discretisation);
            (s, c) = (s * dc + c * ds, c * dc - s * ds);
        }
        torque_impulse
    }

    /// `(sin, cos)` of the electrical angle `increment` the rotor turns per sub-step, rad;
    /// computed again only when the increment changes (the rig holds the joint speed over a
    /// servo period, so it mostly does not).
    fn substep_rotation(&mut self, increment: f32) -> (f32, f32) {
        if increment.to_bits() != self.rotation.0.to_bits() {
            self.rotation = (increment, libm::sincosf(increment));
        }
        self.rotation.1
    }

    /// One electrical sub-step with back-EMF `emf` (αβ, V) at electrical angle `(sin, cos)`;
    /// returns the torque impulse on the rotor, N·m·s. With the switches off, a diode whose
    /// current would reverse inside the sub-step stops conducting at the (interpolated)
    /// crossing and the rest of the sub-step runs with that phase open.
    fn electrical_substep(
        &mut self,
        bus: f32,
        emf: [f32; 2],
        (s, c): (f32, f32),
        open: [bool; 3],
        d: &Discretisation,
    ) -> f64 {
        let (r, l) = (self.params.resistance, self.params.inductance);
        let mut impulse = 0.0;
        let part = |motor: &mut Self, d: &Discretisation| {
            let legs = inverter::legs(
                motor.stage,
                motor.duties,
                bus,
                motor.electrical.phase_currents(),
                inverse_clarke(emf),
                open,
            );
            let start = motor.electrical.current;
            let out = motor.electrical.substep(&legs, bus, emf, r, d);
            (legs, start, out)
        };
        let (legs, start, out) = part(self, d);
        let reversal = if self.stage == StageState::Off {
            self.electrical.diode_reversal(&legs, start)
        } else {
            None
        };
        let Some((fraction, phase)) = reversal else {
            impulse += self.book(&out, s, c);
            return impulse;
        };
        // Redo the sub-step in two parts around the diode's current zero.
        self.electrical.current = start;
        let first = Discretisation::new(r, l, fraction * d.h);
        let (_, _, out) = part(self, &first);
        impulse += self.book(&out, s, c);
        self.energy.cut_off += self.electrical.cut_phase(phase, l) as f64;
        let rest = Discretisation::new(r, l, (1.0 - fraction) * d.h);
        let (legs, start, out) = part(self, &rest);
        impulse += self.book(&out, s, c);
        // A second reversal within the same sub-step is cut at its end.
        if let Some((_, phase)) = self.electrical.diode_reversal(&legs, start) {
            self.energy.cut_off += self.electrical.cut_phase(phase, l) as f64;
        }
        impulse
    }

    /// Adds a sub-step's energy flows to the ledger; returns its rotor torque impulse, N·m·s.
    fn book(&mut self, out: &SubstepOutcome, s: f32, c: f32) -> f64 {
        self.energy.bus += out.bus_energy as f64;
        self.energy.copper_loss += out.copper_loss as f64;
        self.energy.electromechanical += out.converted as f64;
        self.energy.cut_off += out.cut_off as f64;
        let iq = park(out.mean_current, s, c)[1];
        let kt = 1.5 * self.params.pole_pairs as f32 * self.params.flux_linkage;
        (kt * iq * out.duration) as f64
    }

    /// Adds an exactly solved period's energy flows to the ledger; returns its rotor torque
    /// impulse, N·m·s.
    fn book_period(&mut self, out: &PeriodOutcome) -> f64 {
        self.energy.bus += out.bus_energy as f64;
        self.energy.copper_loss += out.copper_loss as f64;
        self.energy.electromechanical += out.converted as f64;
        let kt = 1.5 * self.params.pole_pairs as f32 * self.params.flux_linkage;
        (kt * out.mean_dq[1] * out.duration) as f64
    }

    /// Samples the current, bus and encoder readings for the present state and time.
    fn sample_sensors(&mut self) {
        self.active = self.plan.active_at(self.time);
        // A phase that opens at this instant loses its current before it is sampled.
        let dropped = self
            .electrical
            .open_phases(self.active.open_phase, self.params.inductance);
        self.energy.cut_off += dropped as f64;
        let currents = self.electrical.phase_currents();
        for (k, &current) in currents.iter().enumerate() {
            let short = if self.stage == StageState::Drive {
                self.active.short_current[k]
            } else {
                0.0
            };
            // Drawn even when stuck, so a fault does not shift later noise.
            let reading = self.adc[k].sample(current + short, &mut self.adc_noise);
            if !self.active.current_sensor_stuck[k] {
                self.current_reading[k] = reading;
            }
        }
        let noise = self.params.bus_noise_std * self.bus_noise.gaussian();
        self.bus_reading = self.true_bus_voltage() + noise;

        self.encoder_failure = None;
        let p = self.active.encoder_dropout_probability;
        if p > 0.0 && self.fault_noise.uniform() < p {
            self.encoder_failure = Some(self.active.encoder_error);
        }
        if self.active.encoder_stuck {
            if self.encoder_frozen.is_none() {
                self.encoder_frozen = Some(self.last_encoder);
            }
        } else {
            self.encoder_frozen = None;
            self.last_encoder = self.encoder.reading(self.rotor_angle());
            self.last_encoder_at = self.angle;
        }
    }
}

impl PhasePwm for SimMotor {
    /// Stores the duties for the next step, each clamped to `0..=1` (a non-finite duty
    /// becomes 0.5, zero voltage).
    fn set_duties(&mut self, duties: [f32; 3]) {
        self.pending_duties = duties.map(|d| {
            if d.is_finite() {
                d.clamp(0.0, 1.0)
            } else {
                0.5
            }
        });
    }

    fn enable(&mut self) {
        self.stage = StageState::Drive;
    }

    fn disable(&mut self) {
        self.stage = StageState::Off;
    }

    fn brake(&mut self) {
        self.stage = StageState::Brake;
    }

    /// True only while driving (off and brake do not switch).
    fn is_enabled(&self) -> bool {
        self.stage == StageState::Drive
    }
}

impl CurrentSense for SimMotor {
    fn phase_currents(&mut self) -> [f32; 3] {
        self.current_reading
    }
}

impl BusVoltage for SimMotor {
    fn bus_voltage(&mut self) -> f32 {
        self.bus_reading
    }
}

impl Encoder for SimMotor {
    /// The rotor angle rounded down to a whole count, unless a fault is active.
    fn angle(&mut self) -> Result<f32, EncoderError> {
        if let Some(e) = self.encoder_failure {
            return Err(e);
        }
        if let Some(frozen) = self.encoder_frozen {
            return Ok(frozen);
        }
        // The joint has not moved since the sensors were sampled: the same reading.
        if self.angle.to_bits() == self.last_encoder_at.to_bits() {
            return Ok(self.last_encoder);
        }
        Ok(self.encoder.reading(self.rotor_angle()))
    }
}

impl GateDriver for SimMotor {
    /// Asserted by a gate-driver fault, or while driving into a phase short at or above the
    /// gate trip current.
    fn fault(&mut self) -> bool {
        let shorted = self.stage == StageState::Drive
            && self
                .active
                .short_current
                .iter()
                .any(|&i| i >= self.params.gate_trip_current);
        self.active.gate_driver_fault || shorted
    }
}

impl CycleCounter for SimMotor {
    /// Always 0: simulated time has no CPU cycles.
    fn cycles(&self) -> u32 {
        0
    }
}
