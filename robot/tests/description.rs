//! The shipped robot description parses, maps joints to boards, converts to board configs,
//! and every kind of bad value is rejected with an error naming file, field and value.

use robot::{LinkSettings, Robot, RobotError};
use toml::Value;

const SHIPPED: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../robots/crane-x7.toml");

fn shipped_text() -> String {
    std::fs::read_to_string(SHIPPED).expect("shipped robot file is readable")
}

/// Sets `path` (e.g. `joints[3].limits.velocity_max`) in a parsed TOML document.
fn set(doc: &mut Value, path: &str, value: Value) {
    let mut cur = doc;
    let parts: Vec<&str> = path.split('.').collect();
    for (n, part) in parts.iter().enumerate() {
        let (key, index) = match part.split_once('[') {
            Some((k, rest)) => (
                k,
                Some(rest.trim_end_matches(']').parse::<usize>().unwrap()),
            ),
            None => (*part, None),
        };
        let last = n + 1 == parts.len();
        let table = cur.as_table_mut().expect("path goes through tables");
        if last && index.is_none() {
            table.insert(key.to_string(), value);
            return;
        }
        let next = table.get_mut(key).expect("path exists");
        cur = match index {
            Some(i) => &mut next.as_array_mut().expect("array")[i],
            None => next,
        };
        if last {
            *cur = value;
            return;
        }
    }
}

#[test]
fn shipped_file_parses_and_maps_boards() {
    let robot = Robot::load(SHIPPED).expect("shipped file is valid");
    assert_eq!(robot.joints.len(), 8);
    assert_eq!(robot.active_joints(), vec![0, 1, 3, 4, 5, 6, 7]);
    assert!(robot.joints[2].locked);
    assert_eq!(robot.gripper_joint(), Some(7));
    let boards = robot.boards();
    println!(
        "boards: {:?}",
        boards
            .iter()
            .map(|b| (b.id, b.joints.clone()))
            .collect::<Vec<_>>()
    );
    assert_eq!(boards.len(), 7, "one board per active joint");
    // No port in the shipped file: hardware ports come from the command line, the emulated
    // rig from `hpm --rig`; nothing silently picks the emulator.
    assert!(boards
        .iter()
        .all(|b| b.port.is_none() && !b.is_rig() && b.joints.len() == 1));
    assert_eq!(boards[1].port_field(), "joints[1].port");
    assert_eq!(
        boards[2].port_field(),
        "joints[3].port",
        "joint 3 is locked"
    );
    let configs = robot.board_configs();
    assert_eq!(configs.len(), 7);
    let (id, c) = &configs[1];
    assert_eq!(*id, 2);
    assert_eq!(c.servo_hz, 1000);
    assert_eq!(c.joints.len(), 1);
    assert!((c.joints[0].dynamics.inertia - 0.11299).abs() < 1e-6);
    assert!((c.joints[0].gains.kp - 196.0).abs() < 1e-6);
    assert!((c.joints[0].limits.velocity_max - 6.0).abs() < 1e-6);
}

#[test]
fn explicit_boards_group_joints_and_expand_arm_ports() {
    let mut doc: Value = toml::from_str(&shipped_text()).unwrap();
    for i in [0usize, 1, 3] {
        set(&mut doc, &format!("joints[{i}].board"), Value::Integer(10));
        set(
            &mut doc,
            &format!("joints[{i}].port"),
            Value::String("/dev/hpm-{arm}-bus".into()),
        );
    }
    let robot = Robot::from_toml_str(&toml::to_string(&doc).unwrap(), "edited.toml").unwrap();
    let boards = robot.boards();
    let bus = boards.iter().find(|b| b.id == 10).expect("board 10 exists");
    assert_eq!(bus.joints, vec![0, 1, 3]);
    assert_eq!(
        bus.port_for("leader").as_deref(),
        Some("/dev/hpm-leader-bus")
    );
    let other = boards.iter().find(|b| b.id != 10).expect("another board");
    assert_eq!(
        other.port_for("leader"),
        None,
        "no port given, none invented"
    );
    let configs = robot.board_configs();
    let (_, c) = configs.iter().find(|(id, _)| *id == 10).unwrap();
    assert_eq!(c.joints.len(), 3);
}

/// Seven joints on one board at 1 kHz do not fit the default 2 Mbaud link (63 % and 71 %
/// of its two directions): the file is refused naming `link.baud` and the rate it needs;
/// at that rate it loads.
#[test]
fn a_link_too_slow_for_its_boards_streams_is_refused() {
    let mut doc: Value = toml::from_str(&shipped_text()).unwrap();
    let joints = doc["joints"].as_array().unwrap().len();
    let mut on_board = 0;
    for i in 0..joints {
        if doc["joints"][i].get("locked").and_then(Value::as_bool) == Some(true) {
            continue;
        }
        set(&mut doc, &format!("joints[{i}].board"), Value::Integer(9));
        on_board += 1;
    }
    assert_eq!(on_board, 7);
    let err = Robot::from_toml_str(&toml::to_string(&doc).unwrap(), "bus.toml").unwrap_err();
    let msg = err.to_string();
    println!("{msg}");
    assert!(
        msg.starts_with("bus.toml: link.baud = 2000000: board 9 streams 7 joints"),
        "{msg}"
    );
    assert!(msg.contains("needs at least 3000000 bit/s"), "{msg}");
    set(&mut doc, "link.baud", Value::Integer(3_000_000));
    Robot::from_toml_str(&toml::to_string(&doc).unwrap(), "bus.toml").expect("fits at 3 Mbaud");
}

#[test]
fn bad_values_name_file_field_and_value() {
    use Value::{Float as F, Integer as I, String as S};
    // (field to set, value, expected field in the error, expected value text, reason contains)
    let cases: Vec<(&str, Value, &str, &str, &str)> = vec![
        (
            "joints[3].limits.velocity_max",
            F(-2.0),
            "joints[3].limits.velocity_max",
            "-2",
            "must be > 0",
        ),
        (
            "joints[0].limits.torque_max",
            F(f64::NAN),
            "joints[0].limits.torque_max",
            "NaN",
            "finite",
        ),
        (
            "joints[1].limits.position_max",
            F(-2.0),
            "joints[1].limits.position_max",
            "-2",
            "position_min",
        ),
        (
            "joints[1].limits.torque_max",
            F(100.0),
            "joints[1].limits.torque_max",
            "100",
            "current_max",
        ),
        (
            "joints[4].control.kp",
            F(-1.0),
            "joints[4].control.kp",
            "-1",
            "within",
        ),
        (
            "joints[4].control.kd",
            F(5000.0),
            "joints[4].control.kd",
            "5000",
            "within",
        ),
        (
            "joints[5].control.observer_cutoff",
            F(0.0),
            "joints[5].control.observer_cutoff",
            "0",
            "> 0",
        ),
        (
            "joints[5].control.inertia",
            F(0.0),
            "joints[5].control.inertia",
            "0",
            "> 0",
        ),
        (
            "joints[6].motor.direction",
            I(2),
            "joints[6].motor.direction",
            "2",
            "+1 or -1",
        ),
        (
            "joints[6].motor.pole_pairs",
            I(0),
            "joints[6].motor.pole_pairs",
            "0",
            "[1, 64]",
        ),
        (
            "joints[6].motor.gear_ratio",
            F(0.5),
            "joints[6].motor.gear_ratio",
            "0.5",
            "within",
        ),
        (
            "joints[7].motor.resistance",
            F(-0.1),
            "joints[7].motor.resistance",
            "-0.1",
            "> 0",
        ),
        (
            "joints[0].link.mass",
            F(-1.0),
            "joints[0].link.mass",
            "-1",
            "within",
        ),
        (
            "joints[0].link.inertia",
            Value::Array(vec![F(1.0), F(0.1), F(0.1)]),
            "joints[0].link.inertia",
            "[1.0, 0.1, 0.1]",
            "triangle",
        ),
        (
            "joints[0].kinematics.axis",
            Value::Array(vec![F(0.0), F(0.0), F(0.0)]),
            "joints[0].kinematics.axis",
            "[0.0, 0.0, 0.0]",
            "zero",
        ),
        ("joints[3].home", F(1.0), "joints[3].home", "1", "within"),
        ("joints[2].board", I(3), "joints[2].board", "3", "locked"),
        (
            "joints[1].name",
            S("joint1".into()),
            "joints[1].name",
            "\"joint1\"",
            "already used",
        ),
        (
            "joints[0].plant.viscous",
            F(-0.5),
            "joints[0].plant.viscous",
            "-0.5",
            "within",
        ),
        (
            "boards.servo_hz",
            I(50),
            "boards.servo_hz",
            "50",
            "[100, 10000]",
        ),
        (
            "boards.telemetry_decimation",
            I(3),
            "boards.telemetry_decimation",
            "3",
            "must divide boards.servo_hz (1000)",
        ),
        (
            "boards.watchdog_timeout_ms",
            I(0),
            "boards.watchdog_timeout_ms",
            "0",
            "[1, 10000]",
        ),
        (
            "boards.bus_voltage_max",
            F(8.0),
            "boards.bus_voltage_max",
            "8",
            "bus_voltage_min",
        ),
        (
            "boards.bus_voltage",
            F(20.0),
            "boards.bus_voltage",
            "20",
            "strictly between",
        ),
        ("link.baud", I(0), "link.baud", "0", "must be > 0"),
        (
            "link.port",
            S(" ".into()),
            "link.port",
            "\"\"",
            "device path or \"rig\"",
        ),
        (
            "link.missed_cycles_limit",
            I(1),
            "link.missed_cycles_limit",
            "1",
            "must be within [2, 1000] servo cycles",
        ),
        (
            "link.missed_cycles_limit",
            I(1001),
            "link.missed_cycles_limit",
            "1001",
            "at most 1 s",
        ),
        (
            "gripper.joint",
            S("joint7".into()),
            "gripper.joint",
            "\"joint7\"",
            "last joint",
        ),
        (
            "gripper.open_position",
            F(-0.06),
            "gripper.open_position",
            "-0.06",
            "closed_position",
        ),
        (
            "joints[0].homing",
            homing("direction = 0"),
            "joints[0].homing.direction",
            "0",
            "+1 or -1",
        ),
        (
            "joints[0].homing",
            homing("torque = 12.0"),
            "joints[0].homing.torque",
            "12",
            "≤ 10",
        ),
        (
            "joints[0].homing",
            homing("velocity = 0.0"),
            "joints[0].homing.velocity",
            "0",
            "> 0",
        ),
        (
            "joints[0].homing",
            homing("travel_max = -1.0"),
            "joints[0].homing.travel_max",
            "-1",
            "> 0",
        ),
    ];
    let text = shipped_text();
    let mut failures = Vec::new();
    for (path, value, field, shown, reason) in cases {
        let mut doc: Value = toml::from_str(&text).unwrap();
        set(&mut doc, path, value);
        let edited = toml::to_string(&doc).unwrap();
        match Robot::from_toml_str(&edited, "robots/crane-x7.toml") {
            Err(e @ RobotError::Invalid { .. }) => {
                let msg = e.to_string();
                println!("{msg}");
                let expected = format!("robots/crane-x7.toml: {field} = {shown}: ");
                if !msg.starts_with(&expected) || !msg.contains(reason) {
                    failures.push(format!(
                        "{path}: got {msg:?}, wanted prefix {expected:?} and {reason:?}"
                    ));
                }
            }
            other => failures.push(format!("{path}: expected Invalid, got {other:?}")),
        }
    }
    assert!(failures.is_empty(), "{failures:#?}");
}

/// A `homing` table for joint1 (torque_max 10 N·m) with `change` applied over valid values.
fn homing(change: &str) -> Value {
    let mut t: toml::Table =
        toml::from_str("direction = -1\nvelocity = 0.2\ntorque = 2.0\nstop_position = -2.75")
            .unwrap();
    let edit: toml::Table = toml::from_str(change).unwrap();
    t.extend(edit);
    Value::Table(t)
}

#[test]
fn homing_sections_become_requests_for_their_boards() {
    let robot = Robot::load(SHIPPED).unwrap();
    assert!(
        robot.homing_requests().is_empty(),
        "the shipped file homes nothing"
    );
    let mut doc: Value = toml::from_str(&shipped_text()).unwrap();
    set(&mut doc, "joints[0].homing", homing(""));
    set(
        &mut doc,
        "joints[3].homing",
        homing("direction = 1\nstop_position = 2.8\ntravel_max = 1.5"),
    );
    let robot = Robot::from_toml_str(&toml::to_string(&doc).unwrap(), "edited.toml").unwrap();
    let homed = robot.homing_requests();
    assert_eq!(homed.len(), 2);
    let (a, b) = (&homed[0], &homed[1]);
    assert_eq!((a.joint, a.board, a.request.joint), (0, 1, 0));
    assert_eq!(a.request.search.direction, -1);
    // Default travel: the whole range plus 0.2 rad (joint1: ±2.74 rad).
    assert!((a.request.search.travel_max - (2.0 * 2.74 + 0.2)).abs() < 1e-5);
    let board_of_3 = robot.joint_boards()[3].0.unwrap();
    assert_eq!((b.joint, b.board, b.request.joint), (3, board_of_3, 0));
    assert_eq!(b.request.search.travel_max, 1.5);
    assert_eq!(b.request.search.stop_position, 2.8);
}

/// The baud rate a never-configured board runs its link at (`DEFAULT_BAUD` of the firmware
/// core's `settings.rs`, which the B-G431B-ESC1 and every other board boot with until
/// `hpm config set --baud` stores another), bit/s, read from its source text so that this
/// crate need not depend on the firmware.
fn esc1_link_baud() -> u32 {
    const SETTINGS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../firmware/src/settings.rs");
    let text = std::fs::read_to_string(SETTINGS).expect("firmware settings source is readable");
    let value = text
        .lines()
        .find_map(|l| l.trim().strip_prefix("pub const DEFAULT_BAUD: u32 ="))
        .expect("settings.rs declares `pub const DEFAULT_BAUD: u32 = …;`");
    let value = value.trim().trim_end_matches(';').replace('_', "");
    value
        .parse()
        .unwrap_or_else(|e| panic!("DEFAULT_BAUD = {value:?}: {e}"))
}

#[test]
fn committed_robot_files_use_the_esc1_link_baud() {
    let board = esc1_link_baud();
    println!("firmware DEFAULT_BAUD (never-configured boards) = {board} bit/s");
    assert_eq!(
        LinkSettings::DEFAULT_BAUD,
        board,
        "the default of a file without [link]"
    );
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../robots");
    let mut files: Vec<_> = std::fs::read_dir(dir)
        .expect("robots/ is readable")
        .map(|e| e.expect("robots/ entry").path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    files.sort();
    assert!(!files.is_empty(), "no robot files in {dir}");
    for file in files {
        let robot = Robot::load(&file).expect("committed robot file is valid");
        println!("{}: link.baud = {}", file.display(), robot.link.baud);
        assert_eq!(
            robot.link.baud,
            board,
            "{}: [link] baud differs from the firmware's DEFAULT_BAUD",
            file.display()
        );
    }
}

#[test]
fn link_baud_defaults_to_the_board_rate_and_must_be_a_whole_number() {
    let mut doc: Value = toml::from_str(&shipped_text()).unwrap();
    doc.as_table_mut().unwrap().remove("link");
    let robot = Robot::from_toml_str(&toml::to_string(&doc).unwrap(), "no-link.toml").unwrap();
    assert_eq!(robot.link.baud, LinkSettings::DEFAULT_BAUD);

    // Negative or fractional: not a u32, refused by the parser naming the key.
    for bad in [Value::Integer(-1), Value::Float(2.5e6)] {
        set(&mut doc, "link", Value::Table(Default::default()));
        set(&mut doc, "link.baud", bad.clone());
        let e = Robot::from_toml_str(&toml::to_string(&doc).unwrap(), "robots/crane-x7.toml")
            .unwrap_err();
        println!("{e}");
        assert!(matches!(e, RobotError::Parse { .. }), "{bad}: {e}");
        let msg = e.to_string();
        assert!(
            msg.starts_with("robots/crane-x7.toml: ") && msg.contains("baud"),
            "{bad}: {msg}"
        );
    }
}

#[test]
fn shape_errors_name_the_key() {
    let text = shipped_text().replacen("servo_hz = 1000", "servo_hz = 1000\nservo_hertz = 5", 1);
    let e = Robot::from_toml_str(&text, "robots/crane-x7.toml").unwrap_err();
    println!("{e}");
    assert!(matches!(e, RobotError::Parse { .. }));
    assert!(e.to_string().starts_with("robots/crane-x7.toml: "));
    assert!(e.to_string().contains("servo_hertz"), "{e}");

    let e = Robot::load("robots/does-not-exist.toml").unwrap_err();
    assert!(matches!(e, RobotError::Io { .. }), "{e}");
    assert!(e.to_string().contains("does-not-exist.toml"));
}

#[test]
fn link_port_is_every_portless_boards_port() {
    let mut doc: Value = toml::from_str(&shipped_text()).unwrap();
    set(&mut doc, "link.port", Value::String("rig".into()));
    set(
        &mut doc,
        "joints[0].port",
        Value::String("/dev/hpm-{arm}-1".into()),
    );
    let robot = Robot::from_toml_str(&toml::to_string(&doc).unwrap(), "rig.toml").unwrap();
    let boards = robot.boards();
    assert_eq!(
        boards[0].port_for("follower").as_deref(),
        Some("/dev/hpm-follower-1"),
        "a joint's own port wins"
    );
    assert!(boards[1..].iter().all(|b| b.is_rig()), "{boards:?}");
}

#[test]
fn missed_cycles_limit_defaults_to_20_ms_and_two_telemetry_periods() {
    let robot = Robot::load(SHIPPED).unwrap();
    assert_eq!(robot.link.missed_cycles_limit, None);
    assert_eq!(robot.missed_cycles_limit(), 20, "20 ms at 1 kHz");
    assert_eq!(LinkSettings::default_missed_cycles(2000, 1), 40);
    assert_eq!(LinkSettings::default_missed_cycles(100, 1), 2);
    assert_eq!(LinkSettings::default_missed_cycles(150, 1), 3, "rounded up");
    assert_eq!(
        LinkSettings::default_missed_cycles(1000, 20),
        40,
        "at least two telemetry periods"
    );
    let mut doc: Value = toml::from_str(&shipped_text()).unwrap();
    set(&mut doc, "link.missed_cycles_limit", Value::Integer(7));
    let robot = Robot::from_toml_str(&toml::to_string(&doc).unwrap(), "seven.toml").unwrap();
    assert_eq!(robot.missed_cycles_limit(), 7);
    // Telemetry every 4 cycles: a limit of 7 is under two telemetry periods.
    set(&mut doc, "boards.telemetry_decimation", Value::Integer(4));
    let e = Robot::from_toml_str(&toml::to_string(&doc).unwrap(), "seven.toml").unwrap_err();
    println!("{e}");
    assert!(
        e.to_string()
            .starts_with("seven.toml: link.missed_cycles_limit = 7: must be within [8, 1000]"),
        "{e}"
    );
}
