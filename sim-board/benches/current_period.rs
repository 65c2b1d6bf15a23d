//! Cost of one emulated 20 kHz current-loop period on the host: the firmware's
//! `CurrentLoop::step` against a [`SimMotor`] (`step_electrical`), the motor alone driven
//! (one exactly solved period) and coasting (sub-stepped freewheel path), and the Gaussian
//! noise generator alone, in ns per call.
//!
//! `taskset -c 1 cargo bench -p hpm-sim-board --bench current_period`
//!
//! The motor is driven at a q-current reference that reverses every 10 ms while the joint
//! moves at 0.5 rad/s (the rotor turns, so the back-EMF and the encoder change), as in the
//! rig's full-electrical mode. No criterion: short timed runs, and the fastest of many is
//! reported, which leaves out the time a shared core spent elsewhere. `--once` runs each part
//! once (for valgrind's instruction counts). A fingerprint of a 5 s run (torque sum, bus
//! energy) shows whether a change altered the trajectory.
use std::hint::black_box;
use std::time::Instant;

use firmware::current_loop::{CurrentCommand, CurrentLoop, PowerStage};
use firmware::hardware::PhasePwm;
use sim_board::noise::NoiseSource;
use sim_board::{SimMotor, SimMotorParams};

/// PWM periods of the fingerprint run (5 simulated seconds at 20 kHz).
const FINGERPRINT_PERIODS: u32 = 100_000;
/// PWM periods per timed run (0.5 simulated s: a few ms, rarely preempted).
const TIMED_PERIODS: u32 = 10_000;
/// Timed runs; the fastest counts.
const RUNS: usize = 40;
/// The 20 kHz PWM period, s.
const DT: f32 = 50e-6;

/// What one timed PWM period runs.
#[derive(Debug, Clone, Copy)]
enum Part {
    /// The firmware's current loop against the driven motor.
    CurrentLoop,
    /// The motor alone, driven with fixed duties (one exactly solved period + sensors).
    DrivenMotor,
    /// The motor alone, power stage off (sub-stepped freewheel path + sensors).
    CoastingMotor,
}

/// Runs `periods` PWM periods of `part`; returns ns per period and the run's fingerprint
/// (sum of the motor torques, final bus energy in J).
fn current_period(part: Part, periods: u32) -> (f64, f64, f64) {
    let params = SimMotorParams::default();
    let mut sim = match SimMotor::new(params, 7) {
        Ok(sim) => sim,
        Err(e) => panic!("default parameters are valid: {e}"),
    };
    let mut current_loop = CurrentLoop::new();
    current_loop.configure(&params.motor_config(6000.0), 20.0, 1.0 / DT);
    match part {
        Part::CurrentLoop => {}
        Part::DrivenMotor => {
            sim.enable();
            sim.set_duties([0.55, 0.475, 0.475]);
        }
        Part::CoastingMotor => sim.disable(),
    }
    let velocity = 0.5;
    let mut angle = 0.0;
    let mut torque = 0.0;
    let t0 = Instant::now();
    for k in 0..periods {
        if let Part::CurrentLoop = part {
            let iq_ref = if (k / 200) % 2 == 0 { 2.0 } else { -2.0 };
            let cmd = CurrentCommand {
                iq_ref,
                power: PowerStage::Drive,
            };
            black_box(current_loop.step(&mut sim, &cmd));
        }
        torque += sim.step_electrical(DT, angle, velocity);
        angle += velocity * DT as f64;
    }
    let elapsed = t0.elapsed().as_secs_f64();
    (elapsed * 1e9 / f64::from(periods), torque, sim.energy().bus)
}

/// ns per Gaussian sample (one run of 4·TIMED_PERIODS samples, as many as the ADC and bus
/// noise draw in that many periods).
fn gaussian() -> f64 {
    let mut noise = NoiseSource::new(7, 1);
    let n = 4 * TIMED_PERIODS;
    let mut sum = 0.0f32;
    let t0 = Instant::now();
    for _ in 0..n {
        sum += noise.gaussian();
    }
    let elapsed = t0.elapsed().as_secs_f64();
    black_box(sum);
    elapsed * 1e9 / f64::from(n)
}

/// The fastest of [`RUNS`] runs of `f`, or of one with the argument `--once`.
fn fastest(f: impl Fn() -> f64) -> f64 {
    let runs = if std::env::args().any(|a| a == "--once") {
        1
    } else {
        RUNS
    };
    (0..runs).map(|_| f()).fold(f64::INFINITY, f64::min)
}

fn main() {
    for (name, part) in [
        ("current loop + SimMotor", Part::CurrentLoop),
        ("SimMotor alone, driven ", Part::DrivenMotor),
        ("SimMotor alone, off    ", Part::CoastingMotor),
    ] {
        let (_, torque, bus) = current_period(part, FINGERPRINT_PERIODS);
        let ns = fastest(|| current_period(part, TIMED_PERIODS).0);
        println!(
            "{name}: {ns:7.1} ns per 50 µs period \
             (fingerprint: torque sum {torque:.17e}, bus energy {bus:.17e} J)"
        );
    }
    let noise = fastest(gaussian);
    println!("NoiseSource::gaussian:   {noise:7.1} ns per sample");
}
