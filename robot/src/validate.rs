//! Checks every value of a robot description, naming file, field path and value on failure.
//!
//! The ranges mirror the firmware's own `Configure` checks (firmware/src/config.rs) so that a
//! bad file fails when it is loaded, with its name and field, instead of as a
//! `ConfigRejection` from a board; the firmware still validates again.

use std::collections::BTreeMap;

use crate::description::{Joint, Robot};
use crate::error::RobotError;

/// Largest joint count a robot may have (the chain math has no such limit; boards have
/// [`protocol::MAX_JOINTS`] each).
pub const MAX_ROBOT_JOINTS: usize = 32;

/// Turns a value into an error naming where it sits.
pub(crate) struct Checker<'a> {
    pub(crate) file: &'a str,
}

impl Checker<'_> {
    pub(crate) fn fail(
        &self,
        field: impl Into<String>,
        value: impl ToString,
        reason: impl Into<String>,
    ) -> RobotError {
        RobotError::Invalid {
            file: self.file.to_string(),
            field: field.into(),
            value: value.to_string(),
            reason: reason.into(),
        }
    }

    fn finite(&self, field: &str, v: f64) -> Result<(), RobotError> {
        if v.is_finite() {
            Ok(())
        } else {
            Err(self.fail(field, v, "must be finite"))
        }
    }

    /// `lo < v ≤ hi`.
    pub(crate) fn positive_up_to(&self, field: &str, v: f64, hi: f64) -> Result<(), RobotError> {
        self.finite(field, v)?;
        if v <= 0.0 {
            return Err(self.fail(field, v, "must be > 0"));
        }
        if v > hi {
            return Err(self.fail(field, v, format!("must be ≤ {hi}")));
        }
        Ok(())
    }

    /// `lo ≤ v ≤ hi`.
    pub(crate) fn within(&self, field: &str, v: f64, lo: f64, hi: f64) -> Result<(), RobotError> {
        self.finite(field, v)?;
        if v < lo || v > hi {
            return Err(self.fail(field, v, format!("must be within [{lo}, {hi}]")));
        }
        Ok(())
    }

    pub(crate) fn vec3(&self, field: &str, v: [f64; 3], bound: f64) -> Result<(), RobotError> {
        for (i, x) in v.iter().enumerate() {
            self.within(&format!("{field}[{i}]"), *x, -bound, bound)?;
        }
        Ok(())
    }
}

/// Validates a whole description.
pub(crate) fn validate(robot: &Robot) -> Result<(), RobotError> {
    let c = Checker {
        file: &robot.source,
    };
    let b = &robot.boards;
    if !(100..=10_000).contains(&b.servo_hz) {
        return Err(c.fail("boards.servo_hz", b.servo_hz, "must be within [100, 10000]"));
    }
    if b.telemetry_decimation == 0 {
        return Err(c.fail("boards.telemetry_decimation", 0, "must be ≥ 1"));
    }
    if !b.servo_hz.is_multiple_of(u32::from(b.telemetry_decimation)) {
        // The telemetry rate is a recording's frame rate, which LeRobot stores as an integer.
        return Err(c.fail(
            "boards.telemetry_decimation",
            b.telemetry_decimation,
            format!(
                "must divide boards.servo_hz ({}): the telemetry rate servo_hz / \
                 telemetry_decimation is a dataset's fps, a whole number",
                b.servo_hz
            ),
        ));
    }
    if b.diagnostics_decimation == 0 {
        return Err(c.fail("boards.diagnostics_decimation", 0, "must be ≥ 1"));
    }
    if b.watchdog_timeout_ms == 0 || b.watchdog_timeout_ms > 10_000 {
        return Err(c.fail(
            "boards.watchdog_timeout_ms",
            b.watchdog_timeout_ms,
            "must be within [1, 10000]",
        ));
    }
    c.within(
        "boards.timeout_action.damping",
        b.timeout_action.damping,
        0.0,
        1000.0,
    )?;
    c.within(
        "boards.timeout_action.torque_limit",
        b.timeout_action.torque_limit,
        0.0,
        1000.0,
    )?;
    c.positive_up_to("boards.bus_voltage_min", b.bus_voltage_min, 100.0)?;
    c.positive_up_to("boards.bus_voltage_max", b.bus_voltage_max, 100.0)?;
    if b.bus_voltage_max <= b.bus_voltage_min {
        return Err(c.fail(
            "boards.bus_voltage_max",
            b.bus_voltage_max,
            format!("must be > boards.bus_voltage_min ({})", b.bus_voltage_min),
        ));
    }
    c.finite("boards.bus_voltage", b.bus_voltage)?;
    if b.bus_voltage <= b.bus_voltage_min || b.bus_voltage >= b.bus_voltage_max {
        return Err(c.fail(
            "boards.bus_voltage",
            b.bus_voltage,
            format!(
                "must lie strictly between bus_voltage_min ({}) and bus_voltage_max ({})",
                b.bus_voltage_min, b.bus_voltage_max
            ),
        ));
    }
    if robot.link.baud == 0 {
        return Err(c.fail("link.baud", 0, "must be > 0 (bit/s)"));
    }
    if let Some(port) = &robot.link.port {
        if port.trim().is_empty() {
            return Err(c.fail("link.port", "\"\"", "must be a device path or \"rig\""));
        }
    }
    if let Some(k) = robot.link.missed_cycles_limit {
        let lo = 2 * u32::from(b.telemetry_decimation);
        if k < lo || k > b.servo_hz {
            return Err(c.fail(
                "link.missed_cycles_limit",
                k,
                format!(
                    "must be within [{lo}, {}] servo cycles: at least 2 telemetry periods \
                     (boards.telemetry_decimation = {}), at most 1 s (boards.servo_hz)",
                    b.servo_hz, b.telemetry_decimation
                ),
            ));
        }
    }

    if robot.joints.is_empty() {
        return Err(c.fail("joints", "[]", "needs at least one joint"));
    }
    if robot.joints.len() > MAX_ROBOT_JOINTS {
        return Err(c.fail(
            "joints",
            robot.joints.len(),
            format!("at most {MAX_ROBOT_JOINTS} joints"),
        ));
    }
    let servo_hz = f64::from(b.servo_hz);
    for (i, j) in robot.joints.iter().enumerate() {
        validate_joint(&c, i, j, servo_hz)?;
        if let Some(k) = robot.joints[..i].iter().position(|o| o.name == j.name) {
            return Err(c.fail(
                format!("joints[{i}].name"),
                format!("{:?}", j.name),
                format!("already used by joints[{k}]"),
            ));
        }
    }
    validate_boards(&c, robot)?;
    validate_line_load(&c, robot)?;
    if let Some(g) = &robot.gripper {
        let last = robot.joints.len() - 1;
        if g.joint != robot.joints[last].name {
            return Err(c.fail(
                "gripper.joint",
                format!("{:?}", g.joint),
                format!("must name the last joint ({:?})", robot.joints[last].name),
            ));
        }
        c.positive_up_to("gripper.finger_length", g.finger_length, 1.0)?;
        c.within("gripper.pad_inset", g.pad_inset, 0.0, 1.0)?;
        c.positive_up_to("gripper.pad_half_width", g.pad_half_width, 1.0)?;
        c.positive_up_to("gripper.pad_half_length", g.pad_half_length, 1.0)?;
        c.vec3("gripper.tool_point", g.tool_point, 10.0)?;
        let lim = &robot.joints[last].limits;
        for (name, v) in [
            ("gripper.open_position", g.open_position),
            ("gripper.closed_position", g.closed_position),
        ] {
            c.within(name, v, lim.position_min, lim.position_max)?;
        }
        if g.open_position <= g.closed_position {
            return Err(c.fail(
                "gripper.open_position",
                g.open_position,
                format!(
                    "must be > gripper.closed_position ({}): positive gripper angle opens",
                    g.closed_position
                ),
            ));
        }
    }
    Ok(())
}

/// Every board's streams fit within half of each direction of its link at `[link] baud`
/// (`protocol::line`).
fn validate_line_load(c: &Checker, robot: &Robot) -> Result<(), RobotError> {
    use protocol::line::{baud_needed, stream_load, LINE_BUDGET};
    let b = &robot.boards;
    for board in robot.boards() {
        let n = board.joints.len();
        let (down, up) = stream_load(
            n,
            b.servo_hz,
            b.telemetry_decimation,
            b.diagnostics_decimation,
            robot.link.baud,
        );
        if down <= LINE_BUDGET && up <= LINE_BUDGET {
            continue;
        }
        let needed = match baud_needed(
            n,
            b.servo_hz,
            b.telemetry_decimation,
            b.diagnostics_decimation,
        ) {
            Some(rate) => {
                format!("needs at least {rate} bit/s, or a larger boards.telemetry_decimation")
            }
            None => "no rate up to 12 Mbit/s carries it: raise boards.telemetry_decimation".into(),
        };
        return Err(c.fail(
            "link.baud",
            robot.link.baud,
            format!(
                "board {} streams {n} joints at {} Hz: {:.0} % of the host → board line and \
                 {:.0} % of the board → host line, over the {:.0} % budget; {needed}",
                board.id,
                b.servo_hz / u32::from(b.telemetry_decimation.max(1)),
                down * 100.0,
                up * 100.0,
                LINE_BUDGET * 100.0
            ),
        ));
    }
    Ok(())
}

fn validate_joint(c: &Checker, i: usize, j: &Joint, servo_hz: f64) -> Result<(), RobotError> {
    let p = |f: &str| format!("joints[{i}].{f}");
    if j.name.trim().is_empty() {
        return Err(c.fail(p("name"), "\"\"", "must not be empty"));
    }
    let k = &j.kinematics;
    c.vec3(&p("kinematics.origin_xyz"), k.origin_xyz, 10.0)?;
    c.vec3(
        &p("kinematics.origin_rpy"),
        k.origin_rpy,
        2.0 * std::f64::consts::PI,
    )?;
    c.vec3(&p("kinematics.axis"), k.axis, 1.0e3)?;
    let norm = k.axis.iter().map(|a| a * a).sum::<f64>().sqrt();
    if norm < 1e-9 {
        return Err(c.fail(
            p("kinematics.axis"),
            format!("{:?}", k.axis),
            "must not be zero",
        ));
    }
    let l = &j.link;
    c.within(&p("link.mass"), l.mass, 0.0, 1000.0)?;
    c.vec3(&p("link.com"), l.com, 10.0)?;
    for (n, v) in l.inertia.iter().enumerate() {
        c.within(&p(&format!("link.inertia[{n}]")), *v, 0.0, 1000.0)?;
    }
    let [a, b2, c3] = l.inertia;
    if a + b2 < c3 - 1e-12 || a + c3 < b2 - 1e-12 || b2 + c3 < a - 1e-12 {
        return Err(c.fail(
            p("link.inertia"),
            format!("{:?}", l.inertia),
            "violates the triangle inequality of principal moments",
        ));
    }
    for (n, s) in l.collision.iter().enumerate() {
        c.vec3(&p(&format!("link.collision[{n}].center")), s.center, 10.0)?;
        c.positive_up_to(&p(&format!("link.collision[{n}].radius")), s.radius, 1.0)?;
    }

    let ct = &j.control;
    c.positive_up_to(&p("control.inertia"), ct.inertia, 1000.0)?;
    c.within(&p("control.viscous"), ct.viscous, 0.0, 1000.0)?;
    c.within(&p("control.coulomb"), ct.coulomb, 0.0, 1000.0)?;
    c.within(&p("control.kp"), ct.kp, 0.0, servo_hz * servo_hz)?;
    c.within(&p("control.kd"), ct.kd, 0.0, servo_hz)?;
    c.within(&p("control.kf"), ct.kf, 0.0, 100.0)?;
    c.positive_up_to(&p("control.observer_cutoff"), ct.observer_cutoff, servo_hz)?;
    c.positive_up_to(&p("control.velocity_cutoff"), ct.velocity_cutoff, servo_hz)?;

    let lm = &j.limits;
    c.within(&p("limits.position_min"), lm.position_min, -1000.0, 1000.0)?;
    c.within(&p("limits.position_max"), lm.position_max, -1000.0, 1000.0)?;
    if lm.position_max <= lm.position_min {
        return Err(c.fail(
            p("limits.position_max"),
            lm.position_max,
            format!("must be > limits.position_min ({})", lm.position_min),
        ));
    }
    c.positive_up_to(&p("limits.velocity_max"), lm.velocity_max, 10_000.0)?;
    c.positive_up_to(&p("limits.torque_max"), lm.torque_max, 10_000.0)?;
    c.positive_up_to(&p("limits.current_max"), lm.current_max, 500.0)?;
    c.positive_up_to(
        &p("limits.tracking_error_max"),
        lm.tracking_error_max,
        1000.0,
    )?;

    let m = &j.motor;
    if !(1..=64).contains(&m.pole_pairs) {
        return Err(c.fail(
            p("motor.pole_pairs"),
            m.pole_pairs,
            "must be within [1, 64]",
        ));
    }
    c.positive_up_to(&p("motor.resistance"), m.resistance, 100.0)?;
    c.positive_up_to(&p("motor.inductance"), m.inductance, 1.0)?;
    c.positive_up_to(&p("motor.torque_constant"), m.torque_constant, 100.0)?;
    c.within(&p("motor.gear_ratio"), m.gear_ratio, 1.0, 10_000.0)?;
    if m.direction != 1 && m.direction != -1 {
        return Err(c.fail(p("motor.direction"), m.direction, "must be +1 or -1"));
    }
    c.within(
        &p("motor.encoder_offset"),
        m.encoder_offset,
        -2.0 * std::f64::consts::PI,
        2.0 * std::f64::consts::PI,
    )?;
    c.within(&p("motor.joint_offset"), m.joint_offset, -1000.0, 1000.0)?;
    c.positive_up_to(&p("motor.current_bandwidth"), m.current_bandwidth, 1.0e6)?;
    c.within(&p("motor.rotor_inertia"), m.rotor_inertia, 0.0, 1.0)?;
    let margin = f64::from(protocol::CURRENT_TRIP_MARGIN);
    let saturation_current = lm.torque_max / (m.gear_ratio * m.torque_constant);
    if saturation_current * margin > lm.current_max {
        let allowed = m.gear_ratio * m.torque_constant * lm.current_max / margin;
        return Err(c.fail(
            p("limits.torque_max"),
            lm.torque_max,
            format!(
                "needs {saturation_current} A, not {margin}× below the trip limits.current_max = {} A: at most {allowed} N·m",
                lm.current_max
            ),
        ));
    }

    if let Some(h) = &j.homing {
        if h.direction != 1 && h.direction != -1 {
            return Err(c.fail(p("homing.direction"), h.direction, "must be +1 or -1"));
        }
        c.positive_up_to(&p("homing.velocity"), h.velocity, lm.velocity_max)?;
        c.positive_up_to(&p("homing.torque"), h.torque, lm.torque_max)?;
        let reach = lm.position_max - lm.position_min + 10.0;
        c.within(
            &p("homing.stop_position"),
            h.stop_position,
            lm.position_min - 10.0,
            lm.position_max + 10.0,
        )?;
        c.positive_up_to(&p("homing.travel_max"), h.travel(lm), reach)?;
    }
    c.within(&p("plant.viscous"), j.plant.viscous, 0.0, 1000.0)?;
    c.within(&p("plant.coulomb"), j.plant.coulomb, 0.0, 1000.0)?;

    for (name, v) in [("home", j.home), ("lock_position", j.lock_position)] {
        c.within(&p(name), v, lm.position_min, lm.position_max)?;
    }
    if j.locked && (j.board.is_some() || j.port.is_some()) {
        return Err(c.fail(
            p("board"),
            j.board.map_or("(unset)".to_string(), |b| b.to_string()),
            "a locked joint has no board: remove board/port or set locked = false",
        ));
    }
    if let Some(id) = j.board {
        if id == 0 || id == 255 {
            return Err(c.fail(p("board"), id, "must be within [1, 254]"));
        }
    }
    if let Some(port) = &j.port {
        if port.trim().is_empty() {
            return Err(c.fail(p("port"), "\"\"", "must be a device path or \"rig\""));
        }
    }
    Ok(())
}

/// Boards: consistent port per board, at most `MAX_JOINTS` joints each, default ids unique.
fn validate_boards(c: &Checker, robot: &Robot) -> Result<(), RobotError> {
    let mut boards: BTreeMap<u8, (usize, Option<String>, usize)> = BTreeMap::new();
    for (i, (id, port)) in robot.joint_boards().into_iter().enumerate() {
        let Some(id) = id else { continue };
        match boards.get_mut(&id) {
            None => {
                boards.insert(id, (i, port, 1));
            }
            Some((first, first_port, count)) => {
                if *first_port != port {
                    let shown = |p: &Option<String>| {
                        p.as_ref().map_or("(unset)".into(), |p| format!("{p:?}"))
                    };
                    return Err(c.fail(
                        format!("joints[{i}].port"),
                        shown(&port),
                        format!(
                            "board {id} is already on port {} (joints[{first}])",
                            shown(first_port)
                        ),
                    ));
                }
                *count += 1;
                if *count > protocol::MAX_JOINTS {
                    return Err(c.fail(
                        format!("joints[{i}].board"),
                        id,
                        format!("a board drives at most {} joints", protocol::MAX_JOINTS),
                    ));
                }
            }
        }
    }
    Ok(())
}
