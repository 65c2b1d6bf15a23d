//! Objects: upright boxes and cylinders that translate (their yaw stays as placed), rest on
//! the table through a penalty contact with Coulomb friction, and can be held by the gripper.

use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3};
use robot::Body;

use crate::task::{ObjectSpec, Shape};

/// One object's state, base frame of the follower.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectState {
    /// The task's object name.
    pub name: String,
    /// Shape and size.
    pub shape: Shape,
    /// Mass, kg.
    pub mass: f64,
    /// Squeeze stiffness, N/m.
    pub stiffness: f64,
    /// Contact damping, N·s/m.
    pub damping: f64,
    /// Friction coefficient against the fingers.
    pub friction: f64,
    /// Centre of the object (its centre of mass), m.
    pub position: Vector3<f64>,
    /// Turn about z, rad.
    pub yaw: f64,
    /// Velocity of the centre, m/s.
    pub velocity: Vector3<f64>,
    /// Held by the gripper (moves with it).
    pub grasped: bool,
    /// Pad normal forces (finger A, finger B) of the last step, N.
    pub grip_forces: [f64; 2],
    /// Table normal force of the last step, N.
    pub table_force: f64,
    /// Object pose relative to the gripper base while grasped.
    pub(crate) grasp_offset: Isometry3<f64>,
    /// Velocity of the previous step (for the inertial load while grasped), m/s.
    pub(crate) previous_velocity: Vector3<f64>,
}

impl ObjectState {
    /// An object standing on a table top at height `table_z`, displaced by `offset` in x, y.
    pub fn new(spec: &ObjectSpec, table_z: f64, offset: [f64; 2]) -> ObjectState {
        let z = table_z + spec.shape.height() / 2.0;
        let position = Vector3::new(
            spec.position[0] + offset[0],
            spec.position[1] + offset[1],
            z,
        );
        ObjectState {
            name: spec.name.clone(),
            shape: spec.shape,
            mass: spec.mass,
            stiffness: spec.stiffness,
            damping: spec.damping,
            friction: spec.friction,
            position,
            yaw: spec.yaw,
            velocity: Vector3::zeros(),
            grasped: false,
            grip_forces: [0.0; 2],
            table_force: 0.0,
            grasp_offset: Isometry3::identity(),
            previous_velocity: Vector3::zeros(),
        }
    }

    /// Pose of the object (centre, yaw), base frame.
    pub fn pose(&self) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::from(self.position),
            UnitQuaternion::from_euler_angles(0.0, 0.0, self.yaw),
        )
    }

    /// Half height, m.
    pub fn half_height(&self) -> f64 {
        self.shape.height() / 2.0
    }

    /// Height of the object's bottom, m.
    pub fn bottom(&self) -> f64 {
        self.position.z - self.half_height()
    }

    /// Half extent of the object along the unit direction `u` (base frame), m: the support
    /// function of the upright box or cylinder.
    pub fn extent_along(&self, u: &Vector3<f64>) -> f64 {
        let (s, c) = self.yaw.sin_cos();
        let ex = Vector3::new(c, s, 0.0);
        let ey = Vector3::new(-s, c, 0.0);
        match self.shape {
            Shape::Box(size) => {
                0.5 * (size[0] * u.dot(&ex).abs()
                    + size[1] * u.dot(&ey).abs()
                    + size[2] * u.z.abs())
            }
            Shape::Cylinder { radius, height } => {
                radius * (1.0 - u.z * u.z).max(0.0).sqrt() + 0.5 * height * u.z.abs()
            }
        }
    }

    /// Mass properties in the object's own frame (centre at the origin).
    pub fn body(&self) -> Body {
        let m = self.mass;
        let inertia = match self.shape {
            Shape::Box([x, y, z]) => Matrix3::from_diagonal(&Vector3::new(
                m * (y * y + z * z) / 12.0,
                m * (x * x + z * z) / 12.0,
                m * (x * x + y * y) / 12.0,
            )),
            Shape::Cylinder { radius, height } => {
                let side = m * (3.0 * radius * radius + height * height) / 12.0;
                Matrix3::from_diagonal(&Vector3::new(side, side, 0.5 * m * radius * radius))
            }
        };
        Body {
            mass: m,
            com: Vector3::zeros(),
            inertia,
        }
    }
}
