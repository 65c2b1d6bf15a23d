//! The scripted operator: seeded variability (same seed ⇒ same plan, seeds differ within the
//! task's spread), its hand follows the target, and it feels a force reflected into the
//! leader (the hand is pushed off its target by F / K).

use hil_mock::operator::Operator;
use hil_mock::task::Task;
use hil_mock::world::{Arm, World};
use nalgebra::Vector3;
use robot::{Chain, Robot};

const ROBOT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../robots/crane-x7.toml");
const TASK: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../tasks/pick-place-right-to-left.toml"
);

#[test]
fn variability_is_seeded_and_bounded() {
    let robot = Robot::load(ROBOT).unwrap();
    let task = Task::load(TASK).unwrap();
    let a = Operator::new(&robot, &task, 11).unwrap();
    let b = Operator::new(&robot, &task, 11).unwrap();
    assert_eq!(a.segments(), b.segments());
    let v = task.operator.variability;
    let nominal_end = task.operator.waypoints.last().unwrap().time;
    let mut ends = vec![];
    let mut grips = vec![];
    for seed in 0..50u64 {
        let op = Operator::new(&robot, &task, seed).unwrap();
        ends.push(op.end_time());
        grips.push(op.hand().grip_torque_max);
        for (seg, w) in op.segments().iter().zip(&task.operator.waypoints) {
            let off = (seg.to - Vector3::from(w.position)).norm();
            assert!(off < 5.0 * v.position + 1e-12, "waypoint offset {off}");
        }
    }
    let (lo, hi) = ends
        .iter()
        .fold((f64::MAX, f64::MIN), |(l, h), &e| (l.min(e), h.max(e)));
    let g0 = task.operator.hand.grip_torque_max;
    let (glo, ghi) = grips
        .iter()
        .fold((f64::MAX, f64::MIN), |(l, h), &e| (l.min(e), h.max(e)));
    let wait = hil_mock::operator::WAIT_FOR_HOST_S;
    println!("end time over 50 seeds: {lo:.2}..{hi:.2} s (nominal {nominal_end}, bound ±{:.0} % + {wait} s wait + {} s delay)", v.timing * 100.0, v.start_delay);
    println!(
        "grip torque: {glo:.3}..{ghi:.3} N·m (nominal {g0}, bound ±{:.0} %)",
        v.grip * 100.0
    );
    assert!(hi - lo > 0.1, "seeds must differ");
    assert!(
        lo >= nominal_end * (1.0 - v.timing) + wait
            && hi <= nominal_end * (1.0 + v.timing) + wait + v.start_delay
    );
    assert!(glo >= g0 * (1.0 - v.grip) && ghi <= g0 * (1.0 + v.grip) && ghi - glo > 0.01);
}

/// The leader, gravity-compensated, moved only by the hand: the tool follows the target; a
/// constant force reflected into the leader's joints (as the bilateral law would apply while
/// the follower is blocked) pushes the hand off by F / K compared with the same run without it.
#[test]
fn hand_follows_and_feels_reflected_force() {
    let robot = Robot::load(ROBOT).unwrap();
    let mut task = Task::load(TASK).unwrap();
    task.operator.variability = Default::default();
    let chain = Chain::from_robot(&robot);
    // Waypoints 1 → 2 hold still above the object while the hand closes: push in that window.
    let (t_on, t_end) = (
        task.operator.waypoints[1].time + 0.05,
        task.operator.waypoints[2].time,
    );
    let push = Vector3::new(0.0, 0.0, 4.0); // N, upward
    let run = |force: Vector3<f64>| {
        let mut world = World::new(&robot, &task, 1).unwrap();
        let mut op = Operator::new(&robot, &task, 1).unwrap();
        let base = world.gripper_base_link();
        let tool = world.tool_point();
        let mut worst: f64 = 0.0;
        while world.time() < t_end {
            let q = world.positions(Arm::Leader).to_vec();
            let qd = world.velocities(Arm::Leader).to_vec();
            let mut tau = world.gravity_torques(Arm::Leader, &q);
            let hand = op.hand_torques(world.time(), &q, &qd);
            for (a, b) in tau.iter_mut().zip(hand) {
                *a += b;
            }
            if world.time() >= t_on {
                let frames = chain.frames(&q);
                let x = frames.link[base]
                    .transform_point(&nalgebra::Point3::from(tool))
                    .coords;
                chain.add_wrench(&frames, base, &x, &force, &Vector3::zeros(), &mut tau);
            }
            world.step(1e-3, &tau, &[]);
            let err = world.tool_position(Arm::Leader) - op.target(world.time()).position;
            if world.time() < t_on {
                worst = worst.max(err.norm());
            }
        }
        (world.tool_position(Arm::Leader), worst, op.hand().stiffness)
    };
    let (free, worst, k) = run(Vector3::zeros());
    let (pushed, _, _) = run(push);
    let deviation = pushed - free;
    println!("tracking error while moving: max {worst:.4} m (bound 0.03)");
    println!(
        "deviation under a reflected {:.1} N: {:.4?} m, F/K = {:.4} m (bound ±10 %)",
        push.z,
        deviation.as_slice(),
        push.z / k
    );
    assert!(worst < 0.03);
    assert!((deviation.z - push.z / k).abs() < 0.1 * push.z / k);
    assert!(deviation.x.abs() < 0.002 && deviation.y.abs() < 0.002);
}
