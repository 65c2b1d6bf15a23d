//! The rig's physics: a leader arm (moved by the operator, touches nothing) and a follower
//! arm that touches a table and objects.
//!
//! A reduced model rather than a general physics engine, because the rig steps it at the
//! servo rate inside a lockstep simulation that must run ≥ 10× real time next to 14 emulated
//! 20 kHz current loops, deterministically, and what the controllers must see is joint-space
//! dynamics and contact reaction torques, not stacking or tumbling:
//!
//! - each arm: serial-chain rigid-body dynamics from the robot file ([`robot::Chain`]:
//!   mass matrix by CRBA, gravity and Coriolis by RNEA, reflected rotor inertia), plant joint
//!   friction (viscous implicit, smoothed Coulomb), penalty joint-limit stops,
//!   semi-implicit Euler; locked joints are rigid;
//! - follower vs table: penalty spheres on the links and on both finger pads (normal spring
//!   and damper, regularised Coulomb friction), turned into joint torques by `Jᵀ·F`;
//! - gripper vs object: each pad is a thin plate that presses the object's face of least
//!   overlap (its side along the closing axis when squeezing, its top when coming down on
//!   it) with the object's stiffness and damping (`F = k·δ + c·δ̇`, never pulling), giving
//!   the gripper joint the torque `F·∂p/∂θ` and the arm the pad forces; a free object is
//!   pushed by the pads, with Coulomb friction inside the cone `|F_t| ≤ μ·F` that cannot
//!   reverse a slide, and a velocity-level cap that lets no step push it off faster than its
//!   stored spring energy allows;
//! - grasp: when both pads press and friction `μ·(F_A + F_B)` can carry the object's weight,
//!   the object is attached to the gripper base (its mass and inertia merged into that link,
//!   so gravity and inertial loads reach every joint) and both pads press it alike (as if it
//!   slid along the closing axis to where the squeeze is even: the squeeze turns the gripper
//!   joint but pushes the arm nowhere); it slips off when `μ·(F_A + F_B)` falls below its
//!   weight plus inertial load, or a pad lets go;
//! - objects: upright boxes/cylinders that translate (yaw stays), penalty contact with the
//!   table (object and table stiffness in series) and exact Coulomb friction impulses,
//!   integrated in four sub-steps per arm step. A grasped object pressed on the table passes
//!   the table's force to the arm. Off the table an object falls to the floor
//!   (`table.floor_depth` below the top), lands and stays. Objects do not touch each other
//!   or the arm's links.
//!
//! Torque inputs and outputs are indexed like [`robot::Robot::joints`] (locked joints
//! included and ignored).

mod arm;
mod gripper;
pub mod ideal;
mod object;
mod pad_contact;
pub mod rng;

pub use object::ObjectState;

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use robot::ik::{IkError, IkTarget};
use robot::{Chain, Robot};
use thiserror::Error;

use crate::task::Task;
use arm::ArmBody;
use gripper::GripperModel;
use pad_contact::{pad_hit, Face, PadHit};
use rng::SeededRng;

/// Which arm.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Arm {
    /// Moved by the operator.
    Leader,
    /// Touches the world.
    Follower,
}

impl Arm {
    /// `"leader"` or `"follower"` (as in port names).
    pub fn name(self) -> &'static str {
        match self {
            Arm::Leader => "leader",
            Arm::Follower => "follower",
        }
    }
}

/// Why a world could not be built.
#[derive(Debug, Error)]
pub enum WorldError {
    /// The robot has no gripper section.
    #[error("{file}: the rig needs a robot with a [gripper] section")]
    NoGripper {
        /// The robot file.
        file: String,
    },
    /// The task's start pose cannot be reached.
    #[error("{file}: operator.start = {start:?} is not reachable pointing down: {source}")]
    Unreachable {
        /// The task file.
        file: String,
        /// The start position.
        start: [f64; 3],
        /// The IK failure.
        source: IkError,
    },
}

/// Settings of the physics itself.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WorldOptions {
    /// Longest arm integration step, s; `step(dt)` is split into equal sub-steps no longer.
    pub max_substep: f64,
    /// Object sub-steps per arm step.
    pub object_substeps: usize,
    /// Joint friction and limit stops (switch off for energy checks).
    pub joint_friction: bool,
    /// Smoothing speed of the arm–table friction law, m/s.
    pub table_friction_speed: f64,
    /// Radius of the pad spheres against the table, m.
    pub pad_radius: f64,
}

impl Default for WorldOptions {
    fn default() -> Self {
        WorldOptions {
            max_substep: 1.0e-3,
            object_substeps: 4,
            joint_friction: true,
            table_friction_speed: 0.02,
            pad_radius: 0.006,
        }
    }
}

/// What a contact is between.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ContactKind {
    /// A follower link sphere or pad on the table.
    ArmTable,
    /// A finger pad on an object.
    PadObject,
    /// An object on the table.
    ObjectTable,
}

/// One active contact of the last step (for tests and visualisation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Contact {
    /// Between what.
    pub kind: ContactKind,
    /// Contact point, base frame, m.
    pub point: Vector3<f64>,
    /// Penetration depth, m.
    pub penetration: f64,
    /// Normal force, N.
    pub normal_force: f64,
    /// Stiffness the contact used, N/m.
    pub stiffness: f64,
}

/// A link sphere that collides with the table.
#[derive(Debug, Clone, Copy, PartialEq)]
struct LinkSphere {
    link: usize,
    center: Vector3<f64>,
    radius: f64,
}

/// The two arms, the table and the objects.
#[derive(Debug, Clone)]
pub struct World {
    leader: ArmBody,
    follower: ArmBody,
    gripper: GripperModel,
    spheres: Vec<LinkSphere>,
    objects: Vec<ObjectState>,
    table: crate::task::Table,
    options: WorldOptions,
    contacts: Vec<Contact>,
    time: f64,
    start_pose: Vec<f64>,
}

/// Orientation of the gripper base pointing straight down with its closing axis along the
/// radial direction of (x, y) — the natural pose of the arm with the wrist roll at zero.
pub fn top_down_orientation(x: f64, y: f64) -> UnitQuaternion<f64> {
    let yaw = y.atan2(x) + std::f64::consts::PI;
    UnitQuaternion::from_euler_angles(0.0, 0.0, yaw)
        * UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.0)
}

impl World {
    /// Both arms at the task's start pose (IK from the robot's home pose, gripper open), the
    /// objects on the table (placement jittered by the task's `placement_noise` from `seed`).
    pub fn new(robot: &Robot, task: &Task, seed: u64) -> Result<World, WorldError> {
        World::with_options(robot, task, seed, WorldOptions::default())
    }

    /// [`World::new`] with explicit physics options.
    pub fn with_options(
        robot: &Robot,
        task: &Task,
        seed: u64,
        options: WorldOptions,
    ) -> Result<World, WorldError> {
        let (Some(spec), Some(g)) = (robot.gripper.as_ref(), robot.gripper_joint()) else {
            return Err(WorldError::NoGripper {
                file: robot.source.clone(),
            });
        };
        let chain = Chain::from_robot(robot);
        let gripper = GripperModel::new(&chain, g, spec);
        let start = task.operator.start;
        let target = IkTarget {
            link: gripper.base,
            tool_point: gripper.tool_point,
            pose: Isometry3::from_parts(
                Translation3::new(start[0], start[1], start[2]),
                top_down_orientation(start[0], start[1]),
            ),
            movable: robot
                .active_joints()
                .into_iter()
                .filter(|&i| i != g)
                .collect(),
        };
        let mut q0 = chain
            .solve_ik(&target, &robot.home_positions())
            .map_err(|source| WorldError::Unreachable {
                file: task.source.clone(),
                start,
                source,
            })?;
        q0[g] = spec.open_position;
        let spheres = robot
            .joints
            .iter()
            .enumerate()
            .flat_map(|(i, j)| {
                j.link.collision.iter().map(move |s| LinkSphere {
                    link: i,
                    center: Vector3::from(s.center),
                    radius: s.radius,
                })
            })
            .collect();
        let mut rng = SeededRng::new(seed, 0x000b_1ec7);
        let objects = task
            .objects
            .iter()
            .map(|o| {
                let dx = rng.normal() * task.placement_noise;
                let dy = rng.normal() * task.placement_noise;
                ObjectState::new(o, task.table.height, [dx, dy])
            })
            .collect();
        let mut leader = ArmBody::new(chain.clone(), q0.clone());
        let mut follower = ArmBody::new(chain, q0.clone());
        leader.friction = options.joint_friction;
        follower.friction = options.joint_friction;
        Ok(World {
            leader,
            follower,
            gripper,
            spheres,
            objects,
            table: task.table,
            options,
            contacts: Vec::new(),
            time: 0.0,
            start_pose: q0,
        })
    }

    fn arm(&self, arm: Arm) -> &ArmBody {
        match arm {
            Arm::Leader => &self.leader,
            Arm::Follower => &self.follower,
        }
    }

    /// Simulated time since the start, s.
    pub fn time(&self) -> f64 {
        self.time
    }

    /// Joint angles the arms started at, rad.
    pub fn start_positions(&self) -> &[f64] {
        &self.start_pose
    }

    /// Joint angles of an arm, rad.
    pub fn positions(&self, arm: Arm) -> &[f64] {
        &self.arm(arm).q
    }

    /// Joint velocities of an arm, rad/s.
    pub fn velocities(&self, arm: Arm) -> &[f64] {
        &self.arm(arm).qd
    }

    /// Torques that contacts applied to each joint in the last step, N·m (all zero for the
    /// leader). This is what an ideal reaction-force observer would report.
    pub fn external_torques(&self, arm: Arm) -> &[f64] {
        &self.arm(arm).contact
    }

    /// The objects.
    pub fn objects(&self) -> &[ObjectState] {
        &self.objects
    }

    /// Contacts active in the last step.
    pub fn contacts(&self) -> &[Contact] {
        &self.contacts
    }

    /// The table.
    pub fn table(&self) -> &crate::task::Table {
        &self.table
    }

    /// Joint torques that hold an arm still at `q` against its own gravity (without any
    /// grasped payload, as a host that does not know the payload would compute it), N·m.
    pub fn gravity_torques(&self, arm: Arm, q: &[f64]) -> Vec<f64> {
        self.arm(arm).chain.gravity_torques(q)
    }

    /// Pose of an arm's gripper base, base frame.
    pub fn gripper_pose(&self, arm: Arm) -> Isometry3<f64> {
        self.arm(arm).frames.link[self.gripper.base]
    }

    /// Tool point of an arm (between the pads), m.
    pub fn tool_position(&self, arm: Arm) -> Vector3<f64> {
        self.gripper_pose(arm)
            .transform_point(&Point3::from(self.gripper.tool_point))
            .coords
    }

    /// Gap between an arm's pads, m.
    pub fn gripper_gap(&self, arm: Arm) -> f64 {
        self.gripper.gap(self.arm(arm).q[self.gripper.joint])
    }

    /// Index of the gripper joint.
    pub fn gripper_joint(&self) -> usize {
        self.gripper.joint
    }

    /// Index of the gripper base link (the link that carries the tool point).
    pub fn gripper_base_link(&self) -> usize {
        self.gripper.base
    }

    /// Tool point in the gripper-base frame, m.
    pub fn tool_point(&self) -> Vector3<f64> {
        self.gripper.tool_point
    }

    /// Kinetic plus potential energy of an arm, J (for energy checks).
    pub fn arm_energy(&mut self, arm: Arm) -> f64 {
        match arm {
            Arm::Leader => self.leader.energy(),
            Arm::Follower => self.follower.energy(),
        }
    }

    /// Places an arm at `q` at rest (tests and resets).
    pub fn set_arm_state(&mut self, arm: Arm, q: &[f64], qd: &[f64]) {
        let body = match arm {
            Arm::Leader => &mut self.leader,
            Arm::Follower => &mut self.follower,
        };
        body.q.copy_from_slice(q);
        body.qd.copy_from_slice(qd);
        body.update_frames();
    }

    /// Puts an arm back at the start pose, at rest (an arm nobody moves: autonomous runs).
    pub fn park(&mut self, arm: Arm) {
        let body = match arm {
            Arm::Leader => &mut self.leader,
            Arm::Follower => &mut self.follower,
        };
        body.q.copy_from_slice(&self.start_pose);
        body.qd.iter_mut().for_each(|v| *v = 0.0);
        body.update_frames();
    }

    /// Moves an object (tests): its centre, at rest, released.
    pub fn place_object(&mut self, index: usize, position: Vector3<f64>) {
        if let Some(o) = self.objects.get_mut(index) {
            o.position = position;
            o.velocity = Vector3::zeros();
            o.previous_velocity = Vector3::zeros();
            o.grasped = false;
        }
        self.refresh_payload();
    }

    /// Advances the world by `dt` seconds. `leader_torques` and `follower_torques` are the
    /// joint torques applied from outside (motors plus, for the leader, the operator's hand),
    /// N·m, indexed like the robot's joints (locked entries ignored, missing entries zero).
    pub fn step(&mut self, dt: f64, leader_torques: &[f64], follower_torques: &[f64]) {
        if !dt.is_finite() || dt <= 0.0 {
            return;
        }
        let n = (dt / self.options.max_substep).ceil().max(1.0) as usize;
        let h = dt / n as f64;
        for _ in 0..n {
            self.contacts.clear();
            self.leader.contact.iter_mut().for_each(|t| *t = 0.0);
            self.leader.integrate(h, leader_torques);
            self.follower.contact.iter_mut().for_each(|t| *t = 0.0);
            let object_forces = self.follower_contacts(h);
            self.follower.integrate(h, follower_torques);
            self.update_objects(h, &object_forces);
            self.time += h;
        }
    }

    /// Penalty force of a point moving at `v` pressed `depth` into the table: normal plus
    /// regularised friction, N.
    fn table_force(&self, depth: f64, v: &Vector3<f64>, stiffness: f64) -> (f64, Vector3<f64>) {
        let t = &self.table;
        let normal = (stiffness * depth - t.damping * v.z).max(0.0);
        let vt = Vector3::new(v.x, v.y, 0.0);
        let eps = self.options.table_friction_speed;
        let friction = -vt * (t.friction * normal / (vt.norm_squared() + eps * eps).sqrt());
        (normal, Vector3::new(friction.x, friction.y, normal))
    }

    /// Computes the follower's contact torques (into `follower.contact`) and returns the pad
    /// forces on each object, N.
    fn follower_contacts(&mut self, h: f64) -> Vec<Vector3<f64>> {
        let table_z = self.table.height;
        // Link spheres on the table.
        for s in &self.spheres {
            let f = &self.follower;
            let c = f.frames.link[s.link]
                .transform_point(&Point3::from(s.center))
                .coords;
            let depth = table_z - (c.z - s.radius);
            if depth <= 0.0 || !over_table(&self.table, &c) {
                continue;
            }
            let point = Vector3::new(c.x, c.y, table_z);
            let v = f.point_velocity(s.link, &c);
            let (normal, force) = self.table_force(depth, &v, self.table.stiffness);
            let f = &mut self.follower;
            f.loaded.add_wrench(
                &f.frames,
                s.link,
                &point,
                &force,
                &Vector3::zeros(),
                &mut f.contact,
            );
            self.contacts.push(Contact {
                kind: ContactKind::ArmTable,
                point,
                penetration: depth,
                normal_force: normal,
                stiffness: self.table.stiffness,
            });
        }
        let g = self.gripper.joint;
        let base = self.gripper.base;
        let theta = self.follower.q[g];
        let theta_dot = self.follower.qd[g];
        let pads = self.gripper.pads(theta);
        let pose = self.follower.frames.link[base];
        let rot = pose.rotation;
        let pad_world = [
            pose.transform_point(&Point3::from(pads.a)).coords,
            pose.transform_point(&Point3::from(pads.b)).coords,
        ];
        let pad_rate = [rot * pads.da, rot * pads.db];
        // Pads on the table.
        for k in 0..2 {
            let r = self.options.pad_radius;
            let c = pad_world[k];
            let depth = table_z - (c.z - r);
            if depth <= 0.0 || !over_table(&self.table, &c) {
                continue;
            }
            let v = self.follower.point_velocity(base, &c) + pad_rate[k] * theta_dot;
            let (normal, force) = self.table_force(depth, &v, self.table.stiffness);
            let point = Vector3::new(c.x, c.y, table_z);
            let f = &mut self.follower;
            f.loaded.add_wrench(
                &f.frames,
                base,
                &point,
                &force,
                &Vector3::zeros(),
                &mut f.contact,
            );
            f.contact[g] += force.dot(&pad_rate[k]);
            self.contacts.push(Contact {
                kind: ContactKind::ArmTable,
                point,
                penetration: depth,
                normal_force: normal,
                stiffness: self.table.stiffness,
            });
        }
        // Pads on objects: spring-damper normal force on the face of least overlap
        // (see `pad_contact`), friction inside the cone.
        let pad_velocity = [
            self.follower.point_velocity(base, &pad_world[0]) + pad_rate[0] * theta_dot,
            self.follower.point_velocity(base, &pad_world[1]) + pad_rate[1] * theta_dot,
        ];
        let mut forces = vec![Vector3::zeros(); self.objects.len()];
        for (idx, obj) in self.objects.iter_mut().enumerate() {
            let centre = pose
                .inverse_transform_point(&Point3::from(obj.position))
                .coords;
            let half = Vector3::new(
                obj.extent_along(&(rot * Vector3::x())),
                obj.extent_along(&(rot * Vector3::y())),
                obj.extent_along(&(rot * Vector3::z())),
            );
            let pad_half = (self.gripper.half_width, self.gripper.half_length);
            let hits = [
                pad_hit(&pads.a, 1.0, &centre, &half, pad_half),
                pad_hit(&pads.b, -1.0, &centre, &half, pad_half),
            ];
            let touching = hits.iter().flatten().count() as f64;
            let mut pushes = [None, None];
            for (k, hit) in hits.iter().enumerate() {
                let Some(hit) = hit else { continue };
                let into_object = rot * hit.normal;
                let sliding = obj.velocity - pad_velocity[k];
                let force = pad_object_force(obj, hit.depth, &into_object, &sliding, touching, h);
                pushes[k] = Some((hit, into_object, force));
            }
            if obj.grasped {
                balance_held_squeeze(&mut pushes);
            }
            let mut grip = [0.0f64; 2];
            for (k, push) in pushes.iter().enumerate() {
                let Some((hit, _, force)) = push else {
                    continue;
                };
                if hit.face == Face::Side {
                    grip[k] = force.normal;
                }
                let on_pad = -force.on_object;
                let f = &mut self.follower;
                f.loaded.add_wrench(
                    &f.frames,
                    base,
                    &pad_world[k],
                    &on_pad,
                    &Vector3::zeros(),
                    &mut f.contact,
                );
                f.contact[g] += on_pad.dot(&pad_rate[k]);
                forces[idx] += force.on_object;
                self.contacts.push(Contact {
                    kind: ContactKind::PadObject,
                    point: pad_world[k],
                    penetration: hit.depth,
                    normal_force: force.normal,
                    stiffness: obj.stiffness,
                });
            }
            obj.grip_forces = grip;
        }
        // Grasp and release.
        let gravity = self.follower.chain.gravity;
        let mut changed = false;
        for (idx, obj) in self.objects.iter_mut().enumerate() {
            let capacity = obj.friction * (obj.grip_forces[0] + obj.grip_forces[1]);
            let both = obj.grip_forces[0] > 0.0 && obj.grip_forces[1] > 0.0;
            if obj.grasped {
                let accel = (obj.velocity - obj.previous_velocity) / h;
                let load = (accel - gravity).norm() * obj.mass;
                if !both || capacity < load {
                    obj.grasped = false;
                    changed = true;
                }
            } else if both && capacity >= obj.mass * gravity.norm() {
                obj.grasped = true;
                obj.grasp_offset = pose.inverse() * obj.pose();
                obj.previous_velocity = obj.velocity;
                forces[idx] = Vector3::zeros();
                changed = true;
            }
        }
        if changed {
            self.refresh_payload();
        }
        // A grasped object pressed on the table passes the table's force to the arm.
        for obj in self.objects.iter_mut().filter(|o| o.grasped) {
            let depth = table_z - obj.bottom();
            obj.table_force = 0.0;
            if depth <= 0.0 || !over_table(&self.table, &obj.position) {
                continue;
            }
            let k = series(obj.stiffness, self.table.stiffness);
            let v = obj.velocity;
            let t = &self.table;
            let normal = (k * depth - t.damping * v.z).max(0.0);
            let vt = Vector3::new(v.x, v.y, 0.0);
            let eps = self.options.table_friction_speed;
            let fr = -vt * (t.friction * normal / (vt.norm_squared() + eps * eps).sqrt());
            let force = Vector3::new(fr.x, fr.y, normal);
            obj.table_force = normal;
            let f = &mut self.follower;
            f.loaded.add_wrench(
                &f.frames,
                base,
                &obj.position,
                &force,
                &Vector3::zeros(),
                &mut f.contact,
            );
            self.contacts.push(Contact {
                kind: ContactKind::ObjectTable,
                point: Vector3::new(obj.position.x, obj.position.y, table_z),
                penetration: depth,
                normal_force: normal,
                stiffness: k,
            });
        }
        forces
    }

    /// Merges every grasped object into the follower's gripper base link.
    fn refresh_payload(&mut self) {
        let payload = self
            .objects
            .iter()
            .filter(|o| o.grasped)
            .map(|o| o.body().transformed(&o.grasp_offset))
            .reduce(|a, b| a.combined(&b));
        self.follower
            .set_payload(self.gripper.base, payload.as_ref());
    }

    /// Moves free objects under gravity, pad forces, the table and the floor; grasped ones
    /// with the gripper.
    fn update_objects(&mut self, h: f64, pad_forces: &[Vector3<f64>]) {
        let base = self.gripper.base;
        let pose = self.follower.frames.link[base];
        let gravity = self.follower.chain.gravity;
        let n_sub = self.options.object_substeps.max(1);
        let hs = h / n_sub as f64;
        let table = self.table;
        for (idx, obj) in self.objects.iter_mut().enumerate() {
            if obj.grasped {
                let held = pose * obj.grasp_offset;
                let p = held.translation.vector;
                obj.yaw = held.rotation.euler_angles().2;
                obj.previous_velocity = obj.velocity;
                obj.velocity = self.follower.point_velocity(base, &p);
                obj.position = p;
                continue;
            }
            obj.previous_velocity = obj.velocity;
            let k = series(obj.stiffness, table.stiffness);
            let mut normal_sum = 0.0;
            for _ in 0..n_sub {
                let mut force = gravity * obj.mass + pad_forces[idx];
                let depth = table.height - obj.bottom();
                let mut normal = 0.0;
                if depth > 0.0 && over_table(&table, &obj.position) {
                    normal = (k * depth - table.damping * obj.velocity.z).max(0.0);
                    force.z += normal;
                }
                let mut v = obj.velocity + force * (hs / obj.mass);
                // Coulomb friction impulse, at most μ·N·h, never reversing the slide.
                let vt = Vector3::new(v.x, v.y, 0.0);
                let speed = vt.norm();
                if speed > 0.0 && normal > 0.0 {
                    let dv = (table.friction * normal * hs / obj.mass).min(speed);
                    v -= vt * (dv / speed);
                }
                obj.velocity = v;
                obj.position += v * hs;
                // Off the table it falls to the floor, lands and stays there.
                let below = table.floor_height() - obj.bottom();
                if below > 0.0 {
                    obj.position.z += below;
                    obj.velocity = Vector3::zeros();
                }
                normal_sum += normal;
            }
            obj.table_force = normal_sum / n_sub as f64;
            if obj.table_force > 0.0 {
                self.contacts.push(Contact {
                    kind: ContactKind::ObjectTable,
                    point: Vector3::new(obj.position.x, obj.position.y, table.height),
                    penetration: table.height - obj.bottom(),
                    normal_force: obj.table_force,
                    stiffness: k,
                });
            }
        }
    }
}

fn over_table(t: &crate::task::Table, p: &Vector3<f64>) -> bool {
    (p.x - t.center[0]).abs() <= t.size[0] / 2.0 && (p.y - t.center[1]).abs() <= t.size[1] / 2.0
}

/// Two springs in series, N/m.
fn series(a: f64, b: f64) -> f64 {
    a * b / (a + b)
}

/// What one pad does to an object: the force on the object, N, and its normal part, N.
struct PadForce {
    on_object: Vector3<f64>,
    normal: f64,
}

/// Makes the two pads' squeeze on a held object equal (their mean): a held object is free to
/// slide along the closing axis between the pads, so it settles where both press alike, and
/// the pair is internal to arm + object — it turns the gripper joint but pushes the arm
/// nowhere. Without this, wherever the object sat when it was attached fixed unequal pad
/// depths for the whole carry and the difference pushed the arm (7 N seen on a 60 g
/// cylinder, lifting the follower 9 cm off its reference). Only a pair of side contacts is
/// balanced; any other contact is left as computed.
fn balance_held_squeeze(pushes: &mut [Option<(&PadHit, Vector3<f64>, PadForce)>; 2]) {
    let [Some((a, into_a, fa)), Some((b, into_b, fb))] = pushes else {
        return;
    };
    if a.face != Face::Side || b.face != Face::Side {
        return;
    }
    let mean = 0.5 * (fa.normal + fb.normal);
    *fa = PadForce {
        on_object: *into_a * mean,
        normal: mean,
    };
    *fb = PadForce {
        on_object: *into_b * mean,
        normal: mean,
    };
}

/// The force of one pad on `obj` pressed `depth` (m) into it along the unit normal
/// `into_object` (base frame), the object moving at `sliding` (m/s) relative to the pad,
/// `touching` pads on it, arm step `h` (s).
///
/// - normal: `k·δ + c·δ̇`, never pulling (clamped at zero);
/// - on a free object, a velocity-level cap: in one step the contact may not push the object
///   away from the pad faster than its stored spring energy allows (`ωn·δ`, ωn = √(k/m)), so
///   an explicit step can never give the object more kinetic energy than `½·k·δ²` (not when
///   the push goes down into the table the object stands on: the table takes it);
/// - friction on a free object: opposes the sliding, at most `μ·N` (the friction cone) and at
///   most what stops the sliding within the step (shared among the touching pads), so it can
///   never reverse it. A grasped object is held by the grasp, not by this friction.
fn pad_object_force(
    obj: &ObjectState,
    depth: f64,
    into_object: &Vector3<f64>,
    sliding: &Vector3<f64>,
    touching: f64,
    h: f64,
) -> PadForce {
    let approach = -sliding.dot(into_object);
    let mut normal = (obj.stiffness * depth + obj.damping * approach).max(0.0);
    if obj.grasped {
        return PadForce {
            on_object: into_object * normal,
            normal,
        };
    }
    // Pressed down onto the table it rests on, the object cannot be pushed off that way: the
    // table carries the push, and the cap (which takes the object as free) does not apply.
    let supported = into_object.z < -0.5 && obj.table_force > 0.0;
    if !supported {
        let rebound = (obj.stiffness / obj.mass).sqrt() * depth;
        normal = normal.min(obj.mass * (rebound + approach).max(0.0) / h);
    }
    let tangential = sliding + into_object * approach;
    let speed = tangential.norm();
    let mut on_object = into_object * normal;
    if speed > 0.0 {
        let stop = obj.mass * speed / (h * touching.max(1.0));
        on_object -= tangential * ((obj.friction * normal).min(stop) / speed);
    }
    PadForce { on_object, normal }
}
