//! Pad–object and object–table contacts do not create energy: a half-closed gripper coming
//! down on an object's top does not throw it (the closed-loop trials that ejected objects
//! metres away and tripped OverCurrent on boards 5 and 7 started exactly so: a pad 12 mm
//! inside the side face but 0.1 mm into the top was taken as a 242 N squeeze of a 60 g
//! object), an opening gripper releases an object with no more kinetic energy than the pad
//! springs held, a held object's squeeze is internal (both pads alike, no push on the arm),
//! and a dropped object comes to rest on the table.

use hil_mock::task::Task;
use hil_mock::world::{Arm, ContactKind, World};
use nalgebra::Vector3;
use robot::Robot;

const ROBOT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../robots/crane-x7.toml");
const TASK: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../tasks/validation-right-to-left.toml"
);
const DT: f64 = 1e-3;
const GRAVITY: f64 = 9.80665;

/// The robot and the validation task with its execution object (a stiff 60 g cylinder,
/// k = 20000 N/m), without placement noise.
fn setup() -> (Robot, Task) {
    let robot = Robot::load(ROBOT).expect("robot file");
    let mut task = Task::load(TASK).expect("task file");
    task.placement_noise = 0.0;
    let task = task.with_variant("execution").expect("execution variant");
    (robot, task)
}

/// Joint angles with the tool point at `tool` pointing down (the world's start-pose IK).
fn pose_at(robot: &Robot, task: &Task, tool: [f64; 3]) -> Vec<f64> {
    let mut t = task.clone();
    t.operator.start = tool;
    World::new(robot, &t, 1)
        .expect("reachable")
        .start_positions()
        .to_vec()
}

/// Stiff PD toward `q_ref` plus gravity compensation on the follower's arm joints, and the
/// robot file's nominal PD on the gripper toward `q_ref[g]`.
fn hold(robot: &Robot, world: &World, q_ref: &[f64]) -> Vec<f64> {
    let q = world.positions(Arm::Follower);
    let qd = world.velocities(Arm::Follower);
    let g = world.gravity_torques(Arm::Follower, q);
    let grip = world.gripper_joint();
    robot
        .joints
        .iter()
        .enumerate()
        .map(|(i, j)| {
            if j.locked {
                return 0.0;
            }
            let (kp, kd) = if i == grip {
                (
                    j.control.kp * j.control.inertia,
                    j.control.kd * j.control.inertia,
                )
            } else {
                (
                    4.0 * j.control.kp * j.control.inertia,
                    2.0 * j.control.kd * j.control.inertia,
                )
            };
            kp * (q_ref[i] - q[i]) - kd * qd[i] + g[i]
        })
        .collect()
}

fn lerp(a: &[f64], b: &[f64], s: f64) -> Vec<f64> {
    a.iter().zip(b).map(|(x, y)| x + (y - x) * s).collect()
}

/// The follower at the object (gripper open, the object 3 mm off the pads' centre line, so one
/// pad reaches it first, the squeeze is uneven at first and it is attached off centre), and
/// the two references of a grasp: gripper closed there, and closed with the tool 10 cm up.
/// Returns the robot, the gripper joint, the world, and those two poses.
fn off_centre_grasp() -> (Robot, usize, World, Vec<f64>, Vec<f64>) {
    let (robot, mut task) = setup();
    let g = robot.gripper_joint().expect("gripper");
    let spec = robot.gripper.clone().expect("gripper section");
    let [x, y] = task.objects[0].position;
    task.operator.start = [x, y, 0.03];
    let mut world = World::new(&robot, &task, 1).expect("world");
    let closing = world.gripper_pose(Arm::Follower).rotation * Vector3::x();
    let mut p = world.objects()[0].position;
    p += closing * 3e-3;
    world.place_object(0, p);
    let mut closed = world.start_positions().to_vec();
    let mut lift = pose_at(&robot, &task, [x, y, 0.10]);
    closed[g] = spec.closed_position;
    lift[g] = spec.closed_position;
    (robot, g, world, closed, lift)
}

#[test]
fn a_half_closed_gripper_coming_down_on_the_top_does_not_throw_the_object() {
    let (robot, task) = setup();
    let g = robot.gripper_joint().expect("gripper");
    let [x, y] = task.objects[0].position;
    let height = task.objects[0].shape.height();
    // From 3 cm above the object's top down to 1 cm into it, at 0.04 m/s.
    let mut high = pose_at(&robot, &task, [x, y, height + 0.03 + 0.012]);
    let mut low = pose_at(&robot, &task, [x, y, height - 0.01 + 0.012]);
    let mut t = task.clone();
    t.operator.start = [x, y, height + 0.03 + 0.012];
    let mut world = World::new(&robot, &t, 1).expect("world");
    // Gripper at 0.3 rad: the pads' gap (≈ 3 cm) is narrower than the 4.4 cm cylinder.
    high[g] = 0.3;
    low[g] = 0.3;
    let zeros = vec![0.0; high.len()];
    world.set_arm_state(Arm::Follower, &high, &zeros);
    let start = world.objects()[0].position;
    let pad_speed = 0.04 / 1.0;
    let (mut peak_speed, mut peak_force, mut touched): (f64, f64, bool) = (0.0, 0.0, false);
    for k in 0..1500 {
        let s = (k as f64 * DT).min(1.0);
        let f = hold(&robot, &world, &lerp(&high, &low, s));
        world.step(DT, &[], &f);
        peak_speed = peak_speed.max(world.objects()[0].velocity.norm());
        for c in world.contacts() {
            if c.kind == ContactKind::PadObject {
                touched = true;
                peak_force = peak_force.max(c.normal_force);
            }
        }
    }
    let o = &world.objects()[0];
    let moved = (o.position - start).xy().norm();
    // A pad pressing the top at v can give the object at most 2·v (an elastic hit by an
    // infinitely heavy pad); the table is under it.
    let speed_bound = 2.0 * pad_speed + 0.02;
    println!(
        "half-closed gripper down on the top at {pad_speed} m/s: peak pad force {peak_force:.2} N, \
         object peak speed {peak_speed:.4} m/s (bound {speed_bound:.3}), moved {:.2} mm \
         sideways (bound 5 mm), grasped {}",
        moved * 1e3,
        o.grasped
    );
    assert!(touched, "the pads must reach the object");
    assert!(
        peak_speed <= speed_bound,
        "object thrown at {peak_speed} m/s"
    );
    assert!(moved <= 5e-3, "object pushed {moved} m");
    assert!(!o.grasped, "pressing the top is no grasp");
}

#[test]
fn an_opening_gripper_releases_with_no_more_energy_than_the_pads_held() {
    let (robot, g, mut world, closed, lift) = off_centre_grasp();
    // Close (0.8 s), lift 7 cm (1 s), settle (0.3 s).
    for k in 0..2100 {
        let s = ((k as f64 * DT - 0.8) / 1.0).clamp(0.0, 1.0);
        let f = hold(&robot, &world, &lerp(&closed, &lift, s));
        world.step(DT, &[], &f);
    }
    assert!(
        world.objects()[0].grasped,
        "the object must be held before the release"
    );
    // Open at the gripper's natural speed under its PD toward fully open.
    let mut open = lift.clone();
    open[g] = robot
        .gripper
        .as_ref()
        .expect("gripper section")
        .open_position;
    let mut stored = 0.0;
    let mut released_at = None;
    let mut horizontal_at_release = 0.0;
    let mut horizontal_peak: f64 = 0.0;
    let mut opening_speed: f64 = 0.0;
    for k in 0..400 {
        if released_at.is_none() {
            // Spring energy in the pad contacts before this step (½·k·δ² each).
            stored = world
                .contacts()
                .iter()
                .filter(|c| c.kind == ContactKind::PadObject)
                .map(|c| 0.5 * c.stiffness * c.penetration * c.penetration)
                .sum::<f64>();
        }
        let f = hold(&robot, &world, &open);
        world.step(DT, &[], &f);
        opening_speed = opening_speed.max(world.velocities(Arm::Follower)[g]);
        let o = &world.objects()[0];
        let horizontal = 0.5 * o.mass * o.velocity.xy().norm_squared();
        match released_at {
            None if !o.grasped => {
                released_at = Some(k);
                horizontal_at_release = horizontal;
            }
            Some(r) if k < r + 60 => horizontal_peak = horizontal_peak.max(horizontal),
            _ => {}
        }
    }
    let Some(released) = released_at else {
        panic!("the object was never released");
    };
    let gained = horizontal_peak - horizontal_at_release;
    println!(
        "release {released} ms after the gripper started opening (peak opening speed \
         {opening_speed:.2} rad/s): horizontal kinetic energy gained over 60 ms {gained:.3e} J, \
         spring energy in the pads at release {stored:.3e} J (bound: gained ≤ stored + 1e-6 J)"
    );
    assert!(opening_speed > 1.0, "a realistic opening speed");
    assert!(gained <= stored + 1e-6, "the release created energy");
}

#[test]
fn a_held_object_squeezes_both_pads_alike_and_pushes_the_arm_nowhere() {
    let (robot, g, mut world, closed, lift) = off_centre_grasp();
    // Close (0.8 s), lift 7 cm (1 s), then hold still in the air for 0.5 s.
    let (mut worst_pad_difference, mut worst_arm_torque): (f64, f64) = (0.0, 0.0);
    for k in 0..2300 {
        let s = ((k as f64 * DT - 0.8) / 1.0).clamp(0.0, 1.0);
        let f = hold(&robot, &world, &lerp(&closed, &lift, s));
        world.step(DT, &[], &f);
        if k >= 1800 {
            let o = &world.objects()[0];
            assert!(o.grasped, "dropped at {} ms", k);
            worst_pad_difference =
                worst_pad_difference.max((o.grip_forces[0] - o.grip_forces[1]).abs());
            let arm = world.external_torques(Arm::Follower);
            for (i, t) in arm.iter().enumerate() {
                if i != g {
                    worst_arm_torque = worst_arm_torque.max(t.abs());
                }
            }
        }
    }
    let o = &world.objects()[0];
    println!(
        "held 7 cm up: pad forces {:.3} / {:.3} N, largest pad difference {worst_pad_difference:.2e} N, \
         largest contact torque on an arm joint {worst_arm_torque:.2e} N·m",
        o.grip_forces[0], o.grip_forces[1]
    );
    assert!(o.grip_forces[0] > 0.0, "the pads must squeeze");
    assert!(worst_pad_difference < 1e-9, "uneven squeeze");
    assert!(worst_arm_torque < 1e-6, "the grip pushed the arm");
}

#[test]
fn a_dropped_object_comes_to_rest_on_the_table() {
    let (robot, task) = setup();
    let mut world = World::new(&robot, &task, 1).expect("world");
    let q = world.positions(Arm::Follower).to_vec();
    let o = &world.objects()[0];
    let (mass, rest_z) = (o.mass, o.position.z);
    let drop = 0.05;
    let start = o.position + Vector3::z() * drop;
    world.place_object(0, start);
    let rest_speed = task.success.rest_speed;
    let mut rest_at = None;
    let mut bounce_top = f64::MIN;
    let mut landed = false;
    for k in 0..1000 {
        let f = hold(&robot, &world, &q);
        world.step(DT, &[], &f);
        let o = &world.objects()[0];
        if o.table_force > 0.0 {
            landed = true;
        } else if landed {
            bounce_top = bounce_top.max(o.position.z - rest_z);
        }
        let still = o.velocity.norm() < rest_speed;
        match (still && landed, rest_at) {
            (true, None) => rest_at = Some(k),
            (false, Some(_)) => rest_at = None,
            _ => {}
        }
    }
    let o = &world.objects()[0];
    let fall = (2.0 * drop / GRAVITY).sqrt();
    let rest_s = rest_at.map_or(f64::INFINITY, |k| k as f64 * DT);
    let settle_bound = fall + 0.2;
    let weight = mass * GRAVITY;
    println!(
        "dropped from {drop} m (free fall {fall:.3} s): at rest (< {rest_speed} m/s, for good) \
         after {rest_s:.3} s (bound {settle_bound:.3} s), highest bounce {:.2} mm (bound 5 mm), \
         drift {:.2} mm (bound 0.5 mm), table force {:.4} N vs weight {weight:.4} N",
        bounce_top.max(0.0) * 1e3,
        (o.position - start).xy().norm() * 1e3,
        o.table_force
    );
    assert!(rest_s <= settle_bound);
    assert!(bounce_top <= 5e-3);
    assert!((o.position - start).xy().norm() <= 5e-4);
    assert!((o.table_force - weight).abs() < 0.01 * weight);
}

#[test]
fn an_object_off_the_table_lands_on_the_floor_and_stays() {
    let (robot, task) = setup();
    let mut world = World::new(&robot, &task, 1).expect("world");
    let q = world.positions(Arm::Follower).to_vec();
    let table = *world.table();
    // Beside the table's far edge, 5 cm above the top.
    let beside = Vector3::new(
        table.center[0] + table.size[0] / 2.0 + 0.2,
        table.center[1],
        table.height + 0.05,
    );
    world.place_object(0, beside);
    let half_height = beside.z - world.objects()[0].bottom();
    for _ in 0..1500 {
        let f = hold(&robot, &world, &q);
        world.step(DT, &[], &f);
    }
    let o = &world.objects()[0];
    let floor = table.floor_height();
    println!(
        "object off the table after 1.5 s: bottom at {:.4} m (floor {floor} m), speed {:.2e} m/s, \
         moved {:.2e} m sideways",
        o.bottom(),
        o.velocity.norm(),
        (o.position - beside).xy().norm()
    );
    assert!((o.bottom() - floor).abs() < 1e-9, "bottom {}", o.bottom());
    assert!((o.position.z - (floor + half_height)).abs() < 1e-9);
    assert_eq!(o.velocity, Vector3::zeros());
    assert!(
        (o.position - beside).xy().norm() < 1e-9,
        "it fell straight down"
    );
}
