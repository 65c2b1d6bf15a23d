//! Task files (`tasks/*.toml`): table, objects, target zones, the operator's script, success
//! settings and execution-object variants. Parsed with serde, every value validated with an
//! error naming file, field path and value.
//!
//! Frame: the follower arm's base frame (x forward, away from the base; y to the left; z up).
//! The arm's base sits on the table top unless `table.height` says otherwise. Seen from above
//! with the base at the bottom of the picture, "right" is −y, "left" +y, "bottom"/"front" is
//! small x (near the base), "upper"/"back" large x.

use serde::Deserialize;
use thiserror::Error;

/// Why a task file could not be used. Every variant names the file.
#[derive(Debug, Error)]
pub enum TaskError {
    /// The file could not be read.
    #[error("{file}: cannot read: {source}")]
    Io {
        /// The file.
        file: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// Not TOML, or unknown/missing field or wrong type (the message names key and line).
    #[error("{file}: {message}")]
    Parse {
        /// The file.
        file: String,
        /// The parser's message.
        message: String,
    },
    /// A value is out of range or contradicts another one.
    #[error("{file}: {field} = {value}: {reason}")]
    Invalid {
        /// The file.
        file: String,
        /// Field path, e.g. `objects[0].stiffness`.
        field: String,
        /// The offending value.
        value: String,
        /// What is wrong.
        reason: String,
    },
    /// A variant name that the task does not define.
    #[error("{file}: no variant named {name:?} (have: {known:?})")]
    UnknownVariant {
        /// The file.
        file: String,
        /// The requested name.
        name: String,
        /// The names it has.
        known: Vec<String>,
    },
}

/// Whether a task is one of the primitive demonstrations or a validation (execution) task.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TaskKind {
    /// A primitive demonstration recorded for training.
    Demonstration,
    /// A task the learned models are evaluated on.
    Validation,
}

/// A whole task.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Task {
    /// Short name.
    pub name: String,
    /// Free text.
    #[serde(default)]
    pub description: String,
    /// Demonstration or validation.
    pub kind: TaskKind,
    /// Length of an episode, s.
    pub duration: f64,
    /// Standard deviation of each object's placement on the table in x and y, m (the world
    /// draws it from its seed; 0 places objects exactly).
    #[serde(default)]
    pub placement_noise: f64,
    /// The table the follower works on.
    pub table: Table,
    /// Objects on the table.
    pub objects: Vec<ObjectSpec>,
    /// Where each object must end up, in order of handling.
    pub targets: Vec<TargetZone>,
    /// The scripted operator's plan.
    pub operator: OperatorScript,
    /// Success-detector settings.
    #[serde(default)]
    pub success: SuccessSpec,
    /// Alternative objects (e.g. execution objects differing in shape and stiffness).
    #[serde(default)]
    pub variants: Vec<Variant>,
    /// Where the task came from; set by the loader.
    #[serde(skip)]
    pub source: String,
}

/// The table: a horizontal rectangle.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Table {
    /// Height of the top above the arm base, m.
    #[serde(default)]
    pub height: f64,
    /// Centre of the top (x, y), m.
    pub center: [f64; 2],
    /// Size of the top (x, y), m.
    pub size: [f64; 2],
    /// Contact stiffness, N/m.
    pub stiffness: f64,
    /// Contact damping, N·s/m.
    pub damping: f64,
    /// Coulomb friction coefficient against objects and the arm.
    pub friction: f64,
    /// Depth of the floor below the top, m: an object that leaves the table lands there and
    /// stays (default 0.7).
    #[serde(default = "default_floor_depth")]
    pub floor_depth: f64,
}

fn default_floor_depth() -> f64 {
    0.7
}

impl Table {
    /// Height of the floor above the arm base, m.
    pub fn floor_height(&self) -> f64 {
        self.height - self.floor_depth
    }
}

/// An object's shape; objects stand upright and turn only about z.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(rename_all = "lowercase", deny_unknown_fields)]
pub enum Shape {
    /// Box with full extents (x, y, z), m.
    Box([f64; 3]),
    /// Upright cylinder.
    Cylinder {
        /// Radius, m.
        radius: f64,
        /// Height, m.
        height: f64,
    },
}

impl Shape {
    /// Full height, m.
    pub fn height(&self) -> f64 {
        match self {
            Shape::Box(s) => s[2],
            Shape::Cylinder { height, .. } => *height,
        }
    }
}

/// One object.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObjectSpec {
    /// Unique name.
    pub name: String,
    /// Shape and size.
    pub shape: Shape,
    /// Where it stands on the table (x, y), m.
    pub position: [f64; 2],
    /// Turn about z, rad.
    #[serde(default)]
    pub yaw: f64,
    /// Mass, kg.
    pub mass: f64,
    /// Contact stiffness (how hard it is to squeeze), N/m.
    pub stiffness: f64,
    /// Contact damping, N·s/m.
    pub damping: f64,
    /// Coulomb friction coefficient against the fingers.
    pub friction: f64,
}

/// A rectangular zone on the table where an object must rest at the end.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TargetZone {
    /// The object's name.
    pub object: String,
    /// Zone centre (x, y), m.
    pub center: [f64; 2],
    /// Zone half extents (x, y), m.
    pub half_size: [f64; 2],
}

impl TargetZone {
    /// Whether (x, y) lies inside the zone.
    pub fn contains(&self, x: f64, y: f64) -> bool {
        (x - self.center[0]).abs() <= self.half_size[0]
            && (y - self.center[1]).abs() <= self.half_size[1]
    }
}

/// Gripper state the operator asks for at a waypoint.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum GripperCommand {
    /// Open (the robot's `gripper.open_position`).
    Open,
    /// Squeeze toward `gripper.closed_position` with the operator's grip.
    Close,
}

/// The scripted operator.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OperatorScript {
    /// Tool-point position where both arms start (IK from the robot's home pose), m.
    pub start: [f64; 3],
    /// The hand's impedance and grip.
    pub hand: Hand,
    /// Seeded human-like variability.
    #[serde(default)]
    pub variability: Variability,
    /// Tool-point waypoints, in time order.
    pub waypoints: Vec<Waypoint>,
}

/// The operator's hand: an impedance on the leader's tool point and a grip on its gripper.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Hand {
    /// Translational stiffness, N/m.
    pub stiffness: f64,
    /// Translational damping, N·s/m.
    pub damping: f64,
    /// Rotational stiffness keeping the gripper pointing down, N·m/rad.
    pub rotational_stiffness: f64,
    /// Rotational damping, N·m·s/rad.
    pub rotational_damping: f64,
    /// Grip stiffness toward the commanded gripper angle, N·m/rad.
    pub grip_stiffness: f64,
    /// Grip damping, N·m·s/rad.
    pub grip_damping: f64,
    /// Largest grip torque the hand applies, N·m.
    pub grip_torque_max: f64,
}

/// Spread of the seeded variability (all ≥ 0; zero makes the operator exact).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Variability {
    /// Relative spread of each segment's duration (uniform ±).
    pub timing: f64,
    /// Largest extra delay before starting, s (uniform 0..).
    pub start_delay: f64,
    /// Standard deviation of waypoint placement in x and y, m.
    pub position: f64,
    /// Standard deviation of the sideways bow of each segment's path, m.
    pub path: f64,
    /// Relative spread of grip torque and hand stiffness (uniform ±).
    pub grip: f64,
}

impl Default for Variability {
    fn default() -> Self {
        Variability {
            timing: 0.0,
            start_delay: 0.0,
            position: 0.0,
            path: 0.0,
            grip: 0.0,
        }
    }
}

/// A waypoint of the tool point.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Waypoint {
    /// Arrival time from the episode start, s.
    pub time: f64,
    /// Tool-point position, m.
    pub position: [f64; 3],
    /// Gripper state reached at arrival (it moves during the segment).
    pub gripper: GripperCommand,
}

/// Success-detector settings.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SuccessSpec {
    /// An object counts as lifted once its bottom is this far above the table, m.
    pub lift_height: f64,
    /// A release with the bottom this far above the table is a drop, m.
    pub drop_height: f64,
    /// An object rests when its speed is below this, m/s.
    pub rest_speed: f64,
}

impl Default for SuccessSpec {
    fn default() -> Self {
        SuccessSpec {
            lift_height: 0.03,
            drop_height: 0.025,
            rest_speed: 0.02,
        }
    }
}

/// A named set of object overrides.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Variant {
    /// Variant name, e.g. `execution`.
    pub name: String,
    /// What changes.
    pub objects: Vec<ObjectOverride>,
}

/// Changes to one object; absent fields keep the base value.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObjectOverride {
    /// Which object.
    pub object: String,
    /// New shape.
    #[serde(default)]
    pub shape: Option<Shape>,
    /// New mass, kg.
    #[serde(default)]
    pub mass: Option<f64>,
    /// New stiffness, N/m.
    #[serde(default)]
    pub stiffness: Option<f64>,
    /// New damping, N·s/m.
    #[serde(default)]
    pub damping: Option<f64>,
    /// New friction coefficient.
    #[serde(default)]
    pub friction: Option<f64>,
}

impl Task {
    /// Reads, parses and validates a task file.
    pub fn load(path: impl AsRef<std::path::Path>) -> Result<Task, TaskError> {
        let path = path.as_ref();
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| TaskError::Io {
            file: file.clone(),
            source,
        })?;
        Task::from_toml_str(&text, &file)
    }

    /// Parses and validates a task from text; `source` names it in errors.
    pub fn from_toml_str(text: &str, source: &str) -> Result<Task, TaskError> {
        let mut task: Task = toml::from_str(text).map_err(|e| TaskError::Parse {
            file: source.to_string(),
            message: e.to_string(),
        })?;
        task.source = source.to_string();
        task.validate()?;
        Ok(task)
    }

    /// The task with a variant's object overrides applied (validated again).
    pub fn with_variant(&self, name: &str) -> Result<Task, TaskError> {
        let Some(v) = self.variants.iter().find(|v| v.name == name) else {
            return Err(TaskError::UnknownVariant {
                file: self.source.clone(),
                name: name.to_string(),
                known: self.variants.iter().map(|v| v.name.clone()).collect(),
            });
        };
        let mut task = self.clone();
        for o in &v.objects {
            // validate() has checked that every override names an object.
            if let Some(obj) = task.objects.iter_mut().find(|x| x.name == o.object) {
                if let Some(s) = o.shape {
                    obj.shape = s;
                }
                obj.mass = o.mass.unwrap_or(obj.mass);
                obj.stiffness = o.stiffness.unwrap_or(obj.stiffness);
                obj.damping = o.damping.unwrap_or(obj.damping);
                obj.friction = o.friction.unwrap_or(obj.friction);
            }
        }
        task.name = format!("{}+{}", self.name, name);
        task.validate()?;
        Ok(task)
    }

    fn fail(
        &self,
        field: impl Into<String>,
        value: impl ToString,
        reason: impl Into<String>,
    ) -> TaskError {
        TaskError::Invalid {
            file: self.source.clone(),
            field: field.into(),
            value: value.to_string(),
            reason: reason.into(),
        }
    }

    fn positive(&self, field: &str, v: f64, hi: f64) -> Result<(), TaskError> {
        if !v.is_finite() {
            return Err(self.fail(field, v, "must be finite"));
        }
        if v <= 0.0 {
            return Err(self.fail(field, v, "must be > 0"));
        }
        if v > hi {
            return Err(self.fail(field, v, format!("must be ≤ {hi}")));
        }
        Ok(())
    }

    fn within(&self, field: &str, v: f64, lo: f64, hi: f64) -> Result<(), TaskError> {
        if !v.is_finite() {
            return Err(self.fail(field, v, "must be finite"));
        }
        if v < lo || v > hi {
            return Err(self.fail(field, v, format!("must be within [{lo}, {hi}]")));
        }
        Ok(())
    }

    fn validate_shape(&self, field: &str, s: &Shape) -> Result<(), TaskError> {
        match s {
            Shape::Box(size) => {
                for (i, v) in size.iter().enumerate() {
                    self.positive(&format!("{field}.box[{i}]"), *v, 1.0)?;
                }
            }
            Shape::Cylinder { radius, height } => {
                self.positive(&format!("{field}.cylinder.radius"), *radius, 1.0)?;
                self.positive(&format!("{field}.cylinder.height"), *height, 1.0)?;
            }
        }
        Ok(())
    }

    /// Checks every value; called by the loaders.
    pub fn validate(&self) -> Result<(), TaskError> {
        self.positive("duration", self.duration, 3600.0)?;
        self.within("placement_noise", self.placement_noise, 0.0, 0.05)?;
        let t = &self.table;
        self.within("table.height", t.height, -2.0, 2.0)?;
        for i in 0..2 {
            self.within(&format!("table.center[{i}]"), t.center[i], -5.0, 5.0)?;
            self.positive(&format!("table.size[{i}]"), t.size[i], 10.0)?;
        }
        self.positive("table.stiffness", t.stiffness, 1e7)?;
        self.within("table.damping", t.damping, 0.0, 1e5)?;
        self.within("table.friction", t.friction, 0.0, 5.0)?;
        self.positive("table.floor_depth", t.floor_depth, 10.0)?;
        if self.objects.is_empty() {
            return Err(self.fail("objects", "[]", "needs at least one object"));
        }
        for (i, o) in self.objects.iter().enumerate() {
            let p = |f: &str| format!("objects[{i}].{f}");
            if o.name.trim().is_empty() {
                return Err(self.fail(p("name"), "\"\"", "must not be empty"));
            }
            if let Some(k) = self.objects[..i].iter().position(|x| x.name == o.name) {
                return Err(self.fail(
                    p("name"),
                    format!("{:?}", o.name),
                    format!("already used by objects[{k}]"),
                ));
            }
            self.validate_shape(&p("shape"), &o.shape)?;
            for k in 0..2 {
                let v = o.position[k];
                self.within(
                    &p(&format!("position[{k}]")),
                    v,
                    t.center[k] - t.size[k] / 2.0,
                    t.center[k] + t.size[k] / 2.0,
                )?;
            }
            self.within(&p("yaw"), o.yaw, -7.0, 7.0)?;
            self.positive(&p("mass"), o.mass, 100.0)?;
            self.positive(&p("stiffness"), o.stiffness, 1e7)?;
            self.within(&p("damping"), o.damping, 0.0, 1e5)?;
            self.within(&p("friction"), o.friction, 0.0, 5.0)?;
        }
        if self.targets.is_empty() {
            return Err(self.fail("targets", "[]", "needs at least one target zone"));
        }
        for (i, z) in self.targets.iter().enumerate() {
            let p = |f: &str| format!("targets[{i}].{f}");
            if !self.objects.iter().any(|o| o.name == z.object) {
                return Err(self.fail(p("object"), format!("{:?}", z.object), "names no object"));
            }
            if self.targets[..i].iter().any(|x| x.object == z.object) {
                return Err(self.fail(
                    p("object"),
                    format!("{:?}", z.object),
                    "has a target already",
                ));
            }
            for k in 0..2 {
                self.within(
                    &p(&format!("center[{k}]")),
                    z.center[k],
                    t.center[k] - t.size[k] / 2.0,
                    t.center[k] + t.size[k] / 2.0,
                )?;
                self.positive(&p(&format!("half_size[{k}]")), z.half_size[k], 1.0)?;
            }
        }
        let op = &self.operator;
        for k in 0..3 {
            self.within(&format!("operator.start[{k}]"), op.start[k], -2.0, 2.0)?;
        }
        let h = &op.hand;
        self.positive("operator.hand.stiffness", h.stiffness, 1e5)?;
        self.within("operator.hand.damping", h.damping, 0.0, 1e4)?;
        self.positive(
            "operator.hand.rotational_stiffness",
            h.rotational_stiffness,
            1e3,
        )?;
        self.within(
            "operator.hand.rotational_damping",
            h.rotational_damping,
            0.0,
            1e3,
        )?;
        self.positive("operator.hand.grip_stiffness", h.grip_stiffness, 1e3)?;
        self.within("operator.hand.grip_damping", h.grip_damping, 0.0, 1e3)?;
        self.positive("operator.hand.grip_torque_max", h.grip_torque_max, 1e3)?;
        let v = &op.variability;
        self.within("operator.variability.timing", v.timing, 0.0, 0.5)?;
        self.within("operator.variability.start_delay", v.start_delay, 0.0, 10.0)?;
        self.within("operator.variability.position", v.position, 0.0, 0.05)?;
        self.within("operator.variability.path", v.path, 0.0, 0.1)?;
        self.within("operator.variability.grip", v.grip, 0.0, 0.9)?;
        if op.waypoints.is_empty() {
            return Err(self.fail("operator.waypoints", "[]", "needs at least one waypoint"));
        }
        let mut last = 0.0;
        for (i, w) in op.waypoints.iter().enumerate() {
            let p = |f: &str| format!("operator.waypoints[{i}].{f}");
            self.within(&p("time"), w.time, 0.0, self.duration)?;
            if w.time <= last {
                return Err(self.fail(
                    p("time"),
                    w.time,
                    format!("must be after the previous waypoint ({last})"),
                ));
            }
            last = w.time;
            for k in 0..3 {
                self.within(&p(&format!("position[{k}]")), w.position[k], -2.0, 2.0)?;
            }
            if w.position[2] < t.height {
                return Err(self.fail(
                    p("position[2]"),
                    w.position[2],
                    format!("below the table top ({})", t.height),
                ));
            }
        }
        let s = &self.success;
        self.positive("success.lift_height", s.lift_height, 1.0)?;
        self.positive("success.drop_height", s.drop_height, 1.0)?;
        self.positive("success.rest_speed", s.rest_speed, 10.0)?;
        for (i, var) in self.variants.iter().enumerate() {
            for (j, o) in var.objects.iter().enumerate() {
                let p = |f: &str| format!("variants[{i}].objects[{j}].{f}");
                if !self.objects.iter().any(|x| x.name == o.object) {
                    return Err(self.fail(
                        p("object"),
                        format!("{:?}", o.object),
                        "names no object",
                    ));
                }
                if let Some(s) = &o.shape {
                    self.validate_shape(&p("shape"), s)?;
                }
                if let Some(m) = o.mass {
                    self.positive(&p("mass"), m, 100.0)?;
                }
                if let Some(k) = o.stiffness {
                    self.positive(&p("stiffness"), k, 1e7)?;
                }
                if let Some(d) = o.damping {
                    self.within(&p("damping"), d, 0.0, 1e5)?;
                }
                if let Some(f) = o.friction {
                    self.within(&p("friction"), f, 0.0, 5.0)?;
                }
            }
        }
        Ok(())
    }
}
