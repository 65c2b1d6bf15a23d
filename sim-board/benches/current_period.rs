//! Cost of one emulated 20 kHz current-loop period on the host: the firmware's
//! `CurrentLoop::step` against a [`SimMotor`] (`step_electrical`, sim-board's default four
//! electrical sub-steps) and the Gaussian noise generator alone, in ns per call.
//!
//! `cargo bench -p hpm-sim-board --bench current_period`
//!
//! The motor is driven at a q-current reference that reverses every 10 ms while the joint
//! moves at 0.5 rad/s (the rotor turns, so the back-EMF and the encoder change), as in the
//! rig's full-electrical mode. No criterion: a plain loop timed by the thread's CPU time, best of five runs.
use std::hint::black_box;
use std::time::Instant;

/// CPU time this thread has run, s (Linux `/proc/thread-self/schedstat`), so the figure does
/// not count time the thread waited for a shared core; wall time elsewhere.
fn cpu_time(wall_start: Instant) -> f64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|text| text.split_whitespace().next()?.parse::<f64>().ok())
        .map_or_else(|| wall_start.elapsed().as_secs_f64(), |ns| ns * 1e-9)
}

use firmware::current_loop::{CurrentCommand, CurrentLoop, PowerStage};
use sim_board::noise::NoiseSource;
use sim_board::{SimMotor, SimMotorParams};

/// PWM periods per run (5 simulated seconds at 20 kHz).
const PERIODS: u32 = 100_000;
/// The 20 kHz PWM period, s.
const DT: f32 = 50e-6;

/// ns per period of the current loop plus the emulated motor (one run), and a fingerprint of
/// the run (sum of the motor torques and the final bus energy) to spot a changed trajectory.
fn current_period(substep: Option<f32>) -> (f64, f64, f64) {
    let mut params = SimMotorParams::default();
    if let Some(h) = substep {
        params.electrical_max_substep = h;
    }
    let mut sim = match SimMotor::new(params, 7) {
        Ok(sim) => sim,
        Err(e) => panic!("default parameters are valid: {e}"),
    };
    let mut current_loop = CurrentLoop::new();
    current_loop.configure(&params.motor_config(6000.0), 20.0, 1.0 / DT);
    let velocity = 0.5;
    let mut angle = 0.0;
    let mut torque = 0.0;
    let wall = Instant::now();
    let t0 = cpu_time(wall);
    for k in 0..PERIODS {
        let iq_ref = if (k / 200) % 2 == 0 { 2.0 } else { -2.0 };
        let cmd = CurrentCommand {
            iq_ref,
            power: PowerStage::Drive,
        };
        black_box(current_loop.step(&mut sim, &cmd));
        torque += sim.step_electrical(DT, angle, velocity);
        angle += velocity * DT as f64;
    }
    let elapsed = cpu_time(wall) - t0;
    (elapsed * 1e9 / f64::from(PERIODS), torque, sim.energy().bus)
}

/// ns per Gaussian sample (one run of 4·PERIODS samples).
fn gaussian() -> f64 {
    let mut noise = NoiseSource::new(7, 1);
    let n = 4 * PERIODS;
    let mut sum = 0.0f32;
    let wall = Instant::now();
    let t0 = cpu_time(wall);
    for _ in 0..n {
        sum += noise.gaussian();
    }
    let elapsed = cpu_time(wall) - t0;
    black_box(sum);
    elapsed * 1e9 / f64::from(n)
}

/// The fastest of five runs of `f`, or of one with the argument `--once` (for running the
/// bench under valgrind's instruction counters).
fn best_of_five(f: impl Fn() -> f64) -> f64 {
    let runs = if std::env::args().any(|a| a == "--once") {
        1
    } else {
        5
    };
    (0..runs).map(|_| f()).fold(f64::INFINITY, f64::min)
}

fn main() {
    for (name, substep) in [("4 sub-steps", None), ("1 sub-step ", Some(DT))] {
        let (_, torque, bus) = current_period(substep);
        let ns = best_of_five(|| current_period(substep).0);
        println!(
            "current loop + SimMotor, {name}: {ns:7.1} ns per 50 µs period \
             (fingerprint: torque sum {torque:.17e}, bus energy {bus:.17e} J)"
        );
    }
    let noise = best_of_five(gaussian);
    println!("NoiseSource::gaussian:                {noise:7.1} ns per sample");
}
