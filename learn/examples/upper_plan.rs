//! Where an upper LSTM's plan leaves the demonstrations: the plan it runs in closed loop (from
//! a demonstration's first follower state, then on its own predictions), compared with that
//! demonstration at every gripper event (the gripper starting to close or open), where the
//! arm has to be at the demonstrated pose.
//!
//! `cargo run --release -p hpm-learn --example upper_plan -- MODEL_DIR DATASET_DIR [NETWORK]`
//! (NETWORK: `upper`, the default, or `learning_upper`). Prints, per demonstration of the
//! model's target task and gripper event:
//! - the plan's joint-angle error (rad) there, per arm joint and for the gripper;
//! - the closest the plan passes that pose within `learn::gripper::EVENT_WINDOW_S` (largest
//!   error over the arm joints: what `upper_selection = "grasp_pose"` scores);
//! - the plan's own gripper event of that kind nearest in time, and the arm's error at it:
//!   where the arm is when the planned fingers start to move.

use learn::gripper;
use learn::model::{decimate, Expectation, Model};
use learn::train::load_demonstrations;
use std::path::Path;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    if args.len() < 3 {
        return Err("usage: upper_plan MODEL_DIR DATASET_DIR [NETWORK]".into());
    }
    let model = Model::load(Path::new(&args[1]), &Expectation::default())?;
    let demos = load_demonstrations(Path::new(&args[2]), &[])?;
    let network = args.get(3).map_or("upper", String::as_str);
    let m = model.manifest();
    let (norm, d) = (&m.normaliser, m.normaliser.dim());
    let g = gripper::joint_index(&m.joint_names).ok_or(format!(
        "the model has no joint named {}",
        gripper::GRIPPER_JOINT
    ))?;
    let arm: Vec<usize> = (0..m.joints).filter(|&c| c != g).collect();
    let period_s = m.decimation as f64 / m.servo_rate_hz;
    let window = (gripper::EVENT_WINDOW_S / period_s).round() as usize;
    println!("joints: {}", m.joint_names.join(" "));
    for demo in demos.demos.iter().filter(|e| e.task == m.target_task) {
        let recorded = decimate(&demo.follower, d, m.decimation, 0);
        let steps = recorded.len() / d;
        let mut lstm = model.lstm(network)?;
        let (mut z, mut plan) = (vec![0.0; d], vec![0.0; steps * d]);
        norm.normalise(&recorded[..d], &mut z);
        for k in 0..steps {
            lstm.step(&z);
            norm.denormalise(lstm.input(), &mut plan[k * d..(k + 1) * d]);
        }
        let angle: Vec<f32> = recorded.chunks(d).map(|r| r[g]).collect();
        let planned: Vec<f32> = plan.chunks(d).map(|r| r[g]).collect();
        let plan_events = gripper::events(&planned, period_s);
        for e in gripper::events(&angle, period_s) {
            // The plan's own event of the same kind nearest in time: where its arm is when its
            // fingers start to move.
            let own = plan_events
                .iter()
                .filter(|p| p.closes == e.closes)
                .min_by_key(|p| p.step.abs_diff(e.step));
            let at_own = own.map_or("no plan event".to_string(), |p| {
                let worst = arm
                    .iter()
                    .map(|&c| (plan[p.step * d + c] - recorded[e.step * d + c]).abs())
                    .fold(0.0, f32::max);
                format!(
                    "plan's own event {:+.2} s, arm off {:.3} there",
                    (p.step as f64 - e.step as f64) * period_s,
                    worst
                )
            });
            let errors: Vec<String> = (arm.iter().chain([&g]))
                .map(|&c| format!("{:+.3}", plan[e.step * d + c] - recorded[e.step * d + c]))
                .collect();
            let near = gripper::pose_error_near(&plan, &recorded, d, &arm, e.step, window);
            println!(
                "episode {:>3} t {:>5.2} s gripper {}: plan − demonstration {} (closest within {} s: {:.3}; {})",
                demo.episode,
                e.step as f64 * period_s,
                if e.closes { "closes" } else { "opens " },
                errors.join(" "),
                gripper::EVENT_WINDOW_S,
                near,
                at_own
            );
        }
    }
    Ok(())
}
