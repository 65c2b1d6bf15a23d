//! A drive at its voltage limit: a large position step on a joint whose motor reaches its
//! top speed (back-EMF = bus voltage) long before the step is done. The motor then delivers
//! less torque than the servo asks for; the disturbance observer, fed the torque the motor
//! actually applied (measured q current), must not take that shortfall for an outside force
//! and wind up — a wound-up observer keeps pushing past the target (seen in the emulated
//! rig: a gripper commanded to 0.33 rad closed at its 3.3 rad/s top speed through −0.08 rad
//! into its joint limit).

mod support;

use protocol::{LimitFlags, Mode};
use sim_board::SimMotorParams;
use support::sim::{at, sim_joint_config, SimRig};
use support::{step_figures, CRANE_X7, DT};

/// CRANE-X7 gripper gains (index 7).
const GRIPPER: usize = 7;
/// Step size, rad.
const STEP: f32 = 1.2;
/// Largest overshoot allowed, share of the step.
const OVERSHOOT_MAX: f32 = 0.10;

#[test]
fn a_step_at_the_voltage_limit_does_not_wind_up_the_observer() {
    let (jn, d, ..) = CRANE_X7[GRIPPER];
    // 1000:1 on sim-board's default motor at 24 V: top joint speed ≈ 24 V / √3 / (p·λ·1000)
    // ≈ 2 rad/s, reached early in the step and held for most of it; the tracking limit is
    // the robot file's gripper's (1.5 rad).
    let params = SimMotorParams {
        load_inertia: jn,
        viscous: d,
        gear_ratio: 1000.0,
        ..SimMotorParams::default()
    };
    let top_speed = params.bus_voltage
        / 3f32.sqrt()
        / (f32::from(params.pole_pairs) * params.flux_linkage * params.gear_ratio);
    let mut config = sim_joint_config(GRIPPER, &params);
    config.limits.tracking_error_max = 1.5;
    let mut rig = SimRig::with_motor(params, config, 0.0, 0.005, 21);
    rig.settle_as_follower(0.005);
    let start = rig.theta();
    let target = start + STEP;
    let (mut samples, mut peak_speed, mut limited) = (Vec::new(), 0.0f32, 0u32);
    for _ in 0..1500 {
        rig.servo_period(at(target));
        samples.push(rig.theta());
        let speed = rig
            .board
            .hardware(0)
            .map_or(0.0, |h| h.sim().joint_velocity() as f32);
        peak_speed = peak_speed.max(speed.abs());
        limited += u32::from(
            rig.board
                .controller()
                .limit_flags()
                .contains(LimitFlags::VOLTAGE),
        );
    }
    assert_eq!(
        rig.board.controller().mode(),
        Mode::BilateralFollower,
        "no fault"
    );
    let f = step_figures(&samples, start, target, 0.02, DT);
    println!(
        "{STEP} rad step at the voltage limit: peak speed {peak_speed:.2} rad/s (top speed \
         {top_speed:.2}), {limited} ticks voltage-limited, overshoot {:.1} % (bound {:.0} %), \
         2 % settling {:.3} s",
        100.0 * f.overshoot,
        100.0 * OVERSHOOT_MAX,
        f.settling_s
    );
    assert!(limited > 10, "the drive never reached its voltage limit");
    assert!(f.overshoot < OVERSHOOT_MAX, "overshoot {:.3}", f.overshoot);
}
