//! Over-current trips from back-EMF transients: the firmware's current loop on sim-board's
//! PMSM + inverter with the joint speed imposed from outside, as the emulated rig does it
//! (hil-mock hands each board the world's joint velocity once per 1 ms servo period and the
//! motor holds it for the twenty PWM periods in between).
//!
//! Motor: the CRANE-X7 wrist/gripper drive of `robots/crane-x7.toml` (R = 1.5 Ω, L = 0.5 mH,
//! kt = 0.02 N·m/A, 150:1, 7 pole pairs, 12 V bus, trip at 2 A, torque_max 4 N·m = 1.33 A).
//! Its back-EMF is kt·gear/1.5 = 2 V per rad/s of joint speed; the voltage circle is
//! 0.95·12/√3 = 6.58 V, so the drive saturates near 3 rad/s.
//!
//! Figures this file establishes (printed by each test):
//! - at full torque, a drop of the joint speed by Δω that arrives as a step (one servo
//!   period) makes a current transient of about 0.27 A per rad/s that trips the 2 A
//!   threshold from Δω = 2.5 rad/s;
//! - the same drop spread over the servo period (a real rotor's speed is continuous) peaks
//!   at 1.6 A for 3 rad/s: no trip;
//! - a full-scale iq reversal at ±1.5 rad/s overshoots by about 7 %: no trip.
//!
//! So the current loop is sound; what trips it in the rig is a joint-speed step of several
//! rad/s within one millisecond, which needs a torque no real contact gives (the gripper's
//! 0.0069 kg·m² would need 17 N·m): in the closed-loop trials it came from the pad–object
//! contact that took a pad on an object's top as a 12 mm squeeze (see hil-mock's
//! `tests/contact.rs`).

use firmware::{CurrentCommand, CurrentLoop, PowerStage};
use protocol::MotorConfig;
use sim_board::{DelayedPwm, SimMotor, SimMotorParams};

const LOOP_HZ: f32 = 20_000.0;
const TS: f32 = 1.0 / LOOP_HZ;
const PERIODS_PER_SERVO: usize = 20;
const CURRENT_MAX: f32 = 2.0;
/// torque_max / (kt·gear), A.
const IQ_FULL: f32 = 4.0 / 3.0;
const SEED: u64 = 5;

/// The wrist/gripper motor of the robot file.
fn motor() -> MotorConfig {
    MotorConfig {
        pole_pairs: 7,
        resistance: 1.5,
        inductance: 5.0e-4,
        torque_constant: 0.02,
        gear_ratio: 150.0,
        direction: 1,
        encoder_offset: 0.0,
        joint_offset: 0.0,
        current_bandwidth: 6283.0,
    }
}

/// sim-board's motor with one PWM period of duty delay, as on a real board, at rest at
/// 0.3 rad; each period is stepped at an imposed joint speed ([`DelayedPwm::step_at_speed`]).
fn plant() -> DelayedPwm {
    let cfg = motor();
    let params = SimMotorParams {
        bus_voltage: 12.0,
        rotor_inertia: 3.04e-7,
        viscous: 0.0,
        coulomb: 0.0,
        static_friction: 0.0,
        ..SimMotorParams::matching(
            &cfg,
            &protocol::JointDynamics {
                inertia: 0.0069,
                viscous: 0.0,
                coulomb: 0.0,
            },
        )
    };
    let mut sim = SimMotor::new(params, SEED).expect("valid motor parameters");
    sim.set_joint_state(0.3, 0.0);
    DelayedPwm::new(sim)
}

/// Largest true phase current magnitude, A.
fn peak_phase(plant: &DelayedPwm) -> f32 {
    plant
        .sim()
        .true_phase_currents()
        .iter()
        .fold(0.0, |m: f32, i| m.max(i.abs()))
}

/// What one run did.
#[derive(Debug, Clone, Copy)]
struct Run {
    /// The loop latched its over-current trip.
    tripped: bool,
    /// Largest true |phase current| after the disturbance started, A.
    peak: f32,
}

/// Spins at joint speed `speed_before` with the power off for 10 ms, settles at `iq_before`
/// for 10 ms, then runs 5 ms of
/// `iq_after` with the joint speed going to `speed_after` either in one servo period's step
/// (`step = true`, the rig's way) or linearly over that servo period (a continuous rotor).
fn run(iq_before: f32, iq_after: f32, speed_before: f64, speed_after: f64, step: bool) -> Run {
    let mut plant = plant();
    let mut current_loop = CurrentLoop::new();
    current_loop.configure(&motor(), CURRENT_MAX, LOOP_HZ);
    assert!(current_loop.is_configured());
    let drive = |iq_ref| CurrentCommand {
        iq_ref,
        power: PowerStage::Drive,
    };
    // Power off first, so the loop's speed estimate has caught up with the spinning rotor
    // (a board is armed at rest; the joint here is already moving).
    for _ in 0..(10 * PERIODS_PER_SERVO) {
        current_loop.step(&mut plant, &CurrentCommand::default());
        plant.step_at_speed(TS, speed_before);
    }
    for _ in 0..(10 * PERIODS_PER_SERVO) {
        let feedback = current_loop.step(&mut plant, &drive(iq_before));
        assert!(!feedback.over_current, "tripped while settling");
        plant.step_at_speed(TS, speed_before);
    }
    let mut out = Run {
        tripped: false,
        peak: 0.0,
    };
    for k in 0..(5 * PERIODS_PER_SERVO) {
        let speed = if step || k >= PERIODS_PER_SERVO {
            speed_after
        } else {
            speed_before + (speed_after - speed_before) * (k + 1) as f64 / PERIODS_PER_SERVO as f64
        };
        let feedback = current_loop.step(&mut plant, &drive(iq_after));
        out.tripped |= feedback.over_current;
        plant.step_at_speed(TS, speed);
        out.peak = out.peak.max(peak_phase(&plant));
    }
    out
}

#[test]
fn a_joint_speed_step_trips_where_the_same_change_spread_over_a_millisecond_does_not() {
    // Motoring at full torque at 1.5 rad/s (3 V of back-EMF opposing the drive), the joint is
    // held back by Δω (a contact stops or reverses it): the back-EMF that opposed the drive
    // drops, and the current rises until the loop has caught up.
    println!("iq {IQ_FULL:.2} A at 1.5 rad/s, joint speed drop Δω within one servo period:");
    println!("  Δω rad/s | step: peak A, trip | ramp: peak A, trip");
    let mut first_step_trip = None;
    let mut worst_ramp: f32 = 0.0;
    for tenth in [5, 10, 15, 20, 25, 30] {
        let dw = f64::from(tenth) / 10.0;
        let s = run(IQ_FULL, IQ_FULL, 1.5, 1.5 - dw, true);
        let r = run(IQ_FULL, IQ_FULL, 1.5, 1.5 - dw, false);
        println!(
            "  {dw:8.1} | {:10.3} {:5} | {:10.3} {:5}",
            s.peak, s.tripped, r.peak, r.tripped
        );
        if s.tripped && first_step_trip.is_none() {
            first_step_trip = Some(dw);
        }
        worst_ramp = worst_ramp.max(r.peak);
        assert!(!r.tripped, "a ramp of {dw} rad/s over 1 ms tripped");
    }
    let Some(trip) = first_step_trip else {
        panic!("no speed step up to 3 rad/s tripped: the mechanism is not this one");
    };
    println!(
        "first tripping step Δω = {trip} rad/s (bound ≤ 3); worst peak of the same changes \
         spread over 1 ms {worst_ramp:.3} A (bound < {CURRENT_MAX} A)"
    );
    assert!(trip <= 3.0);
    assert!(worst_ramp < CURRENT_MAX);
}

#[test]
fn a_full_scale_iq_reversal_at_speed_does_not_trip() {
    // Reversal inside the voltage circle: at 1.5 rad/s the back-EMF is 3 V and
    // R·i ± 2 V keeps |vq| within 6.58 V.
    let mut worst: f32 = 0.0;
    for speed in [-1.5, 0.0, 1.5] {
        for (from, to) in [(IQ_FULL, -IQ_FULL), (-IQ_FULL, IQ_FULL)] {
            let r = run(from, to, speed, speed, true);
            println!(
                "iq {from:+.2} → {to:+.2} A at {speed:+.1} rad/s: peak phase current {:.3} A, \
                 tripped {}",
                r.peak, r.tripped
            );
            assert!(!r.tripped);
            worst = worst.max(r.peak);
        }
    }
    let overshoot = worst / IQ_FULL - 1.0;
    println!(
        "worst peak {worst:.3} A: {:.1} % over the full-scale current (bound 20 %)",
        overshoot * 100.0
    );
    assert!(overshoot < 0.2);
}
