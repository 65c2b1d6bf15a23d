//! Link handling: Hello / HelloAck and the Arm refusal after a mismatched Hello, Ping /
//! Pong, telemetry and diagnostics decimation, sequence echo, garbage and foreign frames.

mod support;

use firmware::modes::ArmRefusal;
use firmware::{CurrentCommand, CurrentFeedback, MotorPosition};
use protocol::{ArmMode, Hello, Mode, Pong, ToBoard, ToHost, PROTOCOL_VERSION, SCHEMA_HASH};
use support::{board_config, crane_joint, identity, Host};

fn feedback() -> [CurrentFeedback; 1] {
    [CurrentFeedback {
        rotor: Ok(MotorPosition {
            turns: 0,
            angle: 0.1,
        }),
        bus_voltage: 24.0,
        ..CurrentFeedback::default()
    }]
}

fn tick(c: &mut firmware::Controller) {
    let mut out = [CurrentCommand::default(); 1];
    c.servo_tick(&feedback(), &mut out);
}

fn hello(schema_hash: u64) -> ToBoard {
    ToBoard::Hello(Hello {
        protocol_version: PROTOCOL_VERSION,
        schema_hash,
    })
}

#[test]
fn mismatched_hello_is_answered_with_ours_and_arm_is_refused_until_a_matching_one() {
    let mut c = firmware::Controller::new(identity(3, 1));
    let mut host = Host::new(3);
    host.send(
        &mut c,
        &ToBoard::Configure(board_config(&[crane_joint(3, 0.0)])),
    );
    // No Hello yet: refused.
    host.arm(&mut c, ArmMode::PositionHold);
    tick(&mut c);
    assert_eq!(c.last_arm_refusal(), Some(ArmRefusal::NoMatchingHello));

    host.send(&mut c, &hello(SCHEMA_HASH ^ 1));
    host.poll(&mut c);
    let ack = host.inbox.iter().find_map(|m| match m {
        ToHost::HelloAck(a) => Some(*a),
        _ => None,
    });
    let ack = ack.expect("HelloAck");
    println!("HelloAck to a mismatched Hello: {ack:?}");
    assert_eq!(ack.schema_hash, SCHEMA_HASH);
    assert_eq!(ack.protocol_version, PROTOCOL_VERSION);
    assert_eq!((ack.board_id, ack.joint_count), (3, 1));
    assert_eq!((ack.current_loop_hz, ack.servo_hz), (20_000, 1000));
    assert!(!c.hello_matched());
    host.arm(&mut c, ArmMode::PositionHold);
    tick(&mut c);
    assert_eq!(c.mode(), Mode::Stopped);
    assert_eq!(c.last_arm_refusal(), Some(ArmRefusal::NoMatchingHello));

    host.send(&mut c, &hello(SCHEMA_HASH));
    host.arm(&mut c, ArmMode::PositionHold);
    tick(&mut c);
    assert!(c.hello_matched());
    assert_eq!(c.mode(), Mode::PositionHold);
    assert_eq!(c.refusals().arms_refused, 2);
}

#[test]
fn ping_pong_decimation_and_sequence_echo() {
    let mut c = firmware::Controller::new(identity(1, 1));
    let mut host = Host::new(1);
    let mut config = board_config(&[crane_joint(3, 0.0)]);
    config.telemetry_decimation = 4;
    config.diagnostics_decimation = 25;
    host.open(&mut c, &config);
    host.inbox.clear();
    for _ in 0..5 {
        tick(&mut c);
    }
    let seq = host.send(&mut c, &ToBoard::Ping(0xBEEF));
    host.poll(&mut c);
    assert_eq!(
        host.inbox.last(),
        Some(&ToHost::Pong(Pong {
            nonce: 0xBEEF,
            tick: 5
        }))
    );
    host.inbox.clear();
    let before = host.telemetry_count;
    for _ in 0..100 {
        tick(&mut c);
    }
    host.poll(&mut c);
    let telemetry = host.telemetry_count - before;
    let diagnostics: Vec<_> = host
        .inbox
        .iter()
        .filter_map(|m| match m {
            ToHost::Diagnostics(d) => Some(*d),
            _ => None,
        })
        .collect();
    println!(
        "100 ticks: {telemetry} telemetry frames (every 4 → 25), {} diagnostics (every 25 → 4)",
        diagnostics.len()
    );
    assert_eq!(telemetry, 25);
    assert_eq!(diagnostics.len(), 4);
    let t = host.telemetry.clone().expect("telemetry");
    assert_eq!(t.last_host_seq, seq);
    assert_eq!(t.joints.len(), 1);
    let d = diagnostics.last().copied().unwrap_or_default();
    assert_eq!(d.bus_voltage, 24.0);
    assert_eq!(d.link.ok, 3); // Hello, Configure, Ping
    assert_eq!(d.board_temperature, None, "no temperature reported yet");

    // The board's temperature goes out with the next Diagnostics.
    c.set_board_temperature(Some(47.5));
    host.inbox.clear();
    for _ in 0..25 {
        tick(&mut c);
    }
    host.poll(&mut c);
    let temperatures: Vec<_> = host
        .inbox
        .iter()
        .filter_map(|m| match m {
            ToHost::Diagnostics(d) => Some(d.board_temperature),
            _ => None,
        })
        .collect();
    assert_eq!(temperatures, vec![Some(47.5)]);
}

#[test]
fn garbage_is_counted_and_foreign_frames_are_ignored() {
    let mut c = firmware::Controller::new(identity(1, 1));
    let mut host = Host::new(1);
    host.open(&mut c, &board_config(&[crane_joint(3, 0.0)]));
    c.receive(&[
        1, 2, 3, 0, 0x55, 0x55, 0x55, 0x55, 0x55, 0x55, 0x55, 0x55, 0x55, 0,
    ]);
    let mut other = Host::new(9);
    other.send(&mut c, &ToBoard::Ping(1));
    host.poll(&mut c);
    assert!(!host.inbox.iter().any(|m| matches!(m, ToHost::Pong(_))));
    assert_eq!(c.refusals().frames_for_other_boards, 1);
    let counters = c.link_counters();
    println!("after garbage: {counters:?}");
    assert_eq!(counters.ok, 3);
    assert!(counters.cobs + counters.crc >= 2);
    // Broadcast frames are taken.
    let mut broadcast = Host::new(firmware::controller::BROADCAST_BOARD_ID);
    broadcast.send(&mut c, &ToBoard::Ping(2));
    host.poll(&mut c);
    assert!(host
        .inbox
        .iter()
        .any(|m| matches!(m, ToHost::Pong(p) if p.nonce == 2)));
}

#[test]
fn unconfigured_board_streams_empty_telemetry() {
    let mut c = firmware::Controller::new(identity(1, 1));
    let mut host = Host::new(1);
    for _ in 0..20 {
        tick(&mut c);
    }
    host.poll(&mut c);
    let t = host.telemetry.clone().expect("telemetry");
    assert_eq!(host.telemetry_count, 20);
    assert_eq!(t.mode, Mode::Stopped);
    assert!(t.joints.is_empty());
    assert_eq!(
        host.inbox
            .iter()
            .filter(|m| matches!(m, ToHost::Diagnostics(_)))
            .count(),
        2
    );
}
