//! Playback-based planner, closed loop on the rig, on the demonstration it replays: with the
//! demonstration objects (`--variant none`), the follower's trajectory stays close to the
//! recorded one — much closer than a follower that held its start pose would be.
//!
//! The model is the right-to-left model of the committed demo report (`docs/demo-report/
//! models/`, quick preset: training one takes minutes, too long for a debug CI run); its
//! manifest stores the replayed demonstration's follower trajectory at the servo rate.
//!
//! The gripper is held to a weaker bound than the arm joints, a known defect of that model
//! (issue 15, session 7): the MC-MPC's cost hardly sees a free gripper's force command, and
//! during the approach the planner commands +0.25 N·m of closing torque where the
//! demonstration has none. The fingers then stand 0.1 rad closed on the way down, and with the
//! demonstration's own object the grasp misses (RMS gap 0.20 rad, against 0.25 for a
//! gripper that never moves). With the execution objects it placed the sponge in 20 of 20.

use learn::model::{Expectation, Model};
use std::path::Path;
use std::process::Command;

/// Largest RMS gap of any arm joint from the replayed demonstration, rad.
const JOINT_RMS_MAX: f64 = 0.15;
/// Name of the gripper joint, held only to [`GRIPPER_SHARE_OF_HOLDING_MAX`].
const GRIPPER: &str = "gripper";
/// Largest RMS gap of the gripper as a share of a gripper that holds its start pose.
const GRIPPER_SHARE_OF_HOLDING_MAX: f64 = 0.9;
/// Largest RMS gap over all joints, as a share of the same figure for a follower that holds
/// its start pose.
const SHARE_OF_HOLDING_MAX: f64 = 0.5;

fn rms(a: impl Iterator<Item = f64>) -> f64 {
    let (sum, n) = a.fold((0.0, 0usize), |(s, n), x| (s + x * x, n + 1));
    (sum / n.max(1) as f64).sqrt()
}

#[test]
fn playback_reproduces_the_demonstration_it_replays() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let model_dir = root.join("docs/demo-report/models/validation-right-to-left");
    let model = Model::load(
        &model_dir,
        &Expectation {
            robot: None,
            joints: None,
            library: None,
        },
    )
    .unwrap();
    let j = model.manifest().joints;
    let reference = model.playback_reference().expect("a playback reference");
    let dir = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_hpm"))
        .current_dir(&root)
        .args(["eval", "--task", "tasks/validation-right-to-left.toml"])
        .args([
            "--variant",
            "none",
            "--planner",
            "playback",
            "--trials",
            "1",
        ])
        .args(["--seed", "1", "--ideal-current-loop", "--model"])
        .arg(&model_dir)
        .arg("--out")
        .arg(dir.path().join("report.json"))
        .arg("--record")
        .arg(dir.path().join("trial"))
        .env("RUST_LOG", "warn")
        .output()
        .expect("run hpm eval");
    assert!(
        out.status.success(),
        "hpm eval failed: {}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let trial = dataset::Dataset::open(dir.path().join("trial"))
        .unwrap()
        .load(0)
        .unwrap();
    let d = 3 * j;
    let ticks = (trial.follower.len() / d).min(reference.len() / d);
    assert!(
        ticks >= 5000,
        "{ticks} ticks compared: the trial ended early: {}",
        String::from_utf8_lossy(&out.stdout)
    );
    let angle = |rows: &[f32], k: usize, joint: usize| f64::from(rows[k * d + joint]);
    let mut worst = (0.0, 0);
    let (mut gaps, mut held) = (Vec::new(), Vec::new());
    for (joint, name) in model.manifest().joint_names.iter().enumerate().take(j) {
        let gap =
            rms((0..ticks).map(|k| angle(&trial.follower, k, joint) - angle(reference, k, joint)));
        let hold = rms((0..ticks).map(|k| angle(reference, 0, joint) - angle(reference, k, joint)));
        println!("joint {joint}: RMS gap {gap:.4} rad (holding the start pose: {hold:.4} rad)");
        if name == GRIPPER {
            assert!(
                gap <= GRIPPER_SHARE_OF_HOLDING_MAX * hold,
                "gripper RMS gap {gap:.4} rad, holding {hold:.4} rad"
            );
        } else if gap > worst.0 {
            worst = (gap, joint);
        }
        gaps.push(gap);
        held.push(hold);
    }
    let all = rms(gaps.iter().copied()) / rms(held.iter().copied());
    println!(
        "{ticks} ticks; worst arm joint {} at {:.4} rad (bound {JOINT_RMS_MAX}); all joints {all:.3} of holding (bound {SHARE_OF_HOLDING_MAX})",
        worst.1, worst.0
    );
    assert!(
        worst.0 <= JOINT_RMS_MAX,
        "joint {} RMS gap {:.4} rad",
        worst.1,
        worst.0
    );
    assert!(
        all <= SHARE_OF_HOLDING_MAX,
        "RMS gap {all:.3} of holding still"
    );
}
