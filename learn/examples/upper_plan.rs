//! Where an upper LSTM's plan leaves the demonstrations: the plan it runs in closed loop (from
//! a demonstration's first follower state, then on its own predictions), compared with that
//! demonstration at every gripper event (the gripper starting to close or open), where the
//! arm has to be at the demonstrated pose.
//!
//! `cargo run --release -p hpm-learn --example upper_plan -- MODEL_DIR DATASET_DIR [NETWORK]`
//! (NETWORK: `upper`, the default, or `learning_upper`). Prints, per demonstration of the
//! model's target task and gripper event, the plan's joint-angle error (rad) per arm joint.

use learn::model::{decimate, Expectation, Model};
use learn::train::load_demonstrations;
use std::path::Path;

/// Gripper angle change over one model step that counts as the gripper moving, rad.
const GRIPPER_MOVING_RAD: f32 = 0.01;
/// A gripper event closer than this to the one before is the same one (the fingers bounce
/// on the object), s.
const SAME_EVENT_S: f64 = 0.5;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    if args.len() < 3 {
        return Err("usage: upper_plan MODEL_DIR DATASET_DIR [NETWORK]".into());
    }
    let model = Model::load(Path::new(&args[1]), &Expectation::default())?;
    let demos = load_demonstrations(Path::new(&args[2]), &[])?;
    let network = args.get(3).map_or("upper", String::as_str);
    let m = model.manifest();
    let (norm, d, j) = (&m.normaliser, m.normaliser.dim(), m.joints);
    let gripper = j - 1;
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
        let at = |rows: &[f32], k: usize, c: usize| rows[k * d + c];
        let period_s = m.decimation as f64 / m.servo_rate_hz;
        let (mut moving, mut last) = (false, None::<usize>);
        for k in 1..steps {
            let step = at(&recorded, k, gripper) - at(&recorded, k - 1, gripper);
            let now = step.abs() > GRIPPER_MOVING_RAD;
            let new = last.is_none_or(|l| (k - l) as f64 * period_s >= SAME_EVENT_S);
            if now && !moving && new {
                last = Some(k);
                let errors: Vec<String> = (0..gripper)
                    .map(|c| format!("{:+.3}", at(&plan, k, c) - at(&recorded, k, c)))
                    .collect();
                println!(
                    "episode {:>3} t {:>5.2} s gripper {}: plan − demonstration {}",
                    demo.episode,
                    k as f64 * period_s,
                    if step < 0.0 { "closes" } else { "opens " },
                    errors.join(" ")
                );
            }
            moving = now;
        }
    }
    Ok(())
}
