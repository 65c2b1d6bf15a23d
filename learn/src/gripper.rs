//! Gripper events of a recorded episode (the gripper starting to close or open) and how far a
//! planned trajectory is from the demonstrated arm pose at them: at a grasp or a release the
//! arm has to be where the demonstration was, a few centimetres off and the object is missed.

/// Name of the gripper joint in a dataset's joint list (LeRobot convention).
pub const GRIPPER_JOINT: &str = "gripper";
/// Gripper angle change over one model step that counts as the gripper moving, rad.
pub const GRIPPER_MOVING_RAD: f32 = 0.01;
/// A gripper event closer than this to the one before is the same one (the fingers bounce on
/// the object), s.
pub const SAME_EVENT_S: f64 = 0.5;
/// How far in time from a demonstrated event a plan may pass the demonstrated pose, s: the
/// demonstrations themselves start the same motion 0.3–0.7 s apart.
pub const EVENT_WINDOW_S: f64 = 0.5;

/// Index of the gripper in a robot's joint names ([`GRIPPER_JOINT`]), if it has one.
pub fn joint_index(joint_names: &[String]) -> Option<usize> {
    joint_names.iter().position(|n| n == GRIPPER_JOINT)
}

/// One gripper event.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GripperEvent {
    /// Model step at which the gripper starts to move.
    pub step: usize,
    /// Whether it closes (the angle falls) rather than opens.
    pub closes: bool,
}

/// The gripper events in `angle` (the gripper angle at every model step, rad) sampled every
/// `period_s` seconds.
pub fn events(angle: &[f32], period_s: f64) -> Vec<GripperEvent> {
    let mut out: Vec<GripperEvent> = Vec::new();
    let mut moving = false;
    for k in 1..angle.len() {
        let step = angle[k] - angle[k - 1];
        let now = step.abs() > GRIPPER_MOVING_RAD;
        let new = out
            .last()
            .is_none_or(|e| (k - e.step) as f64 * period_s >= SAME_EVENT_S);
        if now && !moving && new {
            out.push(GripperEvent {
                step: k,
                closes: step < 0.0,
            });
        }
        moving = now;
    }
    out
}

/// The smallest, over the plan's steps within `window` steps of `step`, of the largest
/// absolute joint-angle difference (rad) between the plan and the recorded pose at `step`, over
/// the `arm` channels. `plan` and `recorded` are rows of `d` values (joint angles first).
pub fn pose_error_near(
    plan: &[f32],
    recorded: &[f32],
    d: usize,
    arm: &[usize],
    step: usize,
    window: usize,
) -> f32 {
    let steps = (plan.len() / d).min(recorded.len() / d);
    let target = &recorded[step * d..(step + 1) * d];
    (step.saturating_sub(window)..(step + window + 1).min(steps))
        .map(|j| {
            arm.iter()
                .map(|&c| (plan[j * d + c] - target[c]).abs())
                .fold(0.0, f32::max)
        })
        .fold(f32::INFINITY, f32::min)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_close_and_an_open_are_found_once_each_despite_a_bounce() {
        // Open at 1.0, closes over steps 3–5, bounces at 7 (within 0.5 s), opens at 30.
        let mut a = vec![1.0f32; 40];
        for (k, v) in a.iter_mut().enumerate().skip(3) {
            *v = if k < 6 {
                1.0 - 0.1 * (k - 2) as f32
            } else {
                0.7
            };
        }
        a[7] = 0.75;
        for v in a.iter_mut().skip(30) {
            *v = 1.0;
        }
        let e = events(&a, 0.04);
        assert_eq!(
            e,
            vec![
                GripperEvent {
                    step: 3,
                    closes: true
                },
                GripperEvent {
                    step: 30,
                    closes: false
                }
            ]
        );
    }

    #[test]
    fn the_pose_error_is_the_closest_pass_within_the_window() {
        // One arm channel (0) and a gripper channel (1); the plan passes the recorded pose
        // 0.2 at step 6, three steps after the event at step 3.
        let d = 2;
        let recorded: Vec<f32> = (0..10).flat_map(|_| [0.2, 0.0]).collect();
        let plan: Vec<f32> = (0..10).flat_map(|k| [0.05 * k as f32 - 0.1, 9.0]).collect();
        let near = pose_error_near(&plan, &recorded, d, &[0], 3, 3);
        assert!(near.abs() < 1e-6, "{near}");
        // With a one-step window the best is step 4: |0.1 − 0.2|.
        let tight = pose_error_near(&plan, &recorded, d, &[0], 3, 1);
        assert!((tight - 0.1).abs() < 1e-6, "{tight}");
    }
}
