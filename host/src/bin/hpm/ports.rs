//! `hpm ports`: the serial ports of this machine (or the ports given), each asked who is on
//! it — a Hello to the broadcast id, answered by any board — with its id, firmware, protocol
//! and schema, and whether this host can talk to it.

use anyhow::Result;
use host::link::{BoardSession, Connector};
use host::wiring::load_robot;
use protocol::{HelloAck, PROTOCOL_VERSION, SCHEMA_HASH};
use std::path::Path;
use std::time::Duration;

/// Lists and probes the ports (every serial port found when `ports` is empty) at `baud`
/// (default: the robot file's), giving each `timeout_s` seconds to answer.
pub(crate) async fn ports(
    ports: Vec<String>,
    robot: &Path,
    baud: Option<u32>,
    timeout_s: f64,
) -> Result<()> {
    let baud = host::setup::link_baud(&load_robot(robot)?, baud);
    let listed: Vec<(String, String)> = if ports.is_empty() {
        tokio_serial::available_ports()?
            .into_iter()
            .map(|p| (p.port_name, kind(&p.port_type)))
            .collect()
    } else {
        ports.into_iter().map(|p| (p, String::new())).collect()
    };
    if listed.is_empty() {
        println!("no serial port found; give the ports to probe (hpm ports /dev/ttyACM0 …)");
        return Ok(());
    }
    let limit = Duration::from_secs_f64(timeout_s);
    // Every port at once: a silent port costs its timeout once, not once per port.
    let answers =
        futures_util::future::join_all(listed.iter().map(|(p, _)| probe(p, baud, limit))).await;
    for ((port, kind), answer) in listed.iter().zip(answers) {
        println!("{port}{kind}: {answer}");
    }
    Ok(())
}

/// What a port is, as the system lists it (USB ids and product).
fn kind(t: &tokio_serial::SerialPortType) -> String {
    match t {
        tokio_serial::SerialPortType::UsbPort(u) => format!(
            " (usb {:04x}:{:04x}{}{})",
            u.vid,
            u.pid,
            u.product
                .as_deref()
                .map(|p| format!(" {p}"))
                .unwrap_or_default(),
            u.serial_number
                .as_deref()
                .map(|s| format!(" serial {s}"))
                .unwrap_or_default()
        ),
        _ => String::new(),
    }
}

/// One port's answer, as a line.
async fn probe(port: &str, baud: u32, limit: Duration) -> String {
    let mut connector = Connector::from_port(port, baud);
    let io = match connector.connect(limit).await {
        Ok(io) => io,
        Err(e) => return format!("cannot open at {baud} baud: {e}"),
    };
    match BoardSession::probe(io, limit).await {
        Ok(ack) => describe(&ack),
        Err(host::link::LinkError::Timeout { .. }) => {
            format!("no board answered within {limit:?} at {baud} baud")
        }
        Err(e) => format!("no answer: {e}"),
    }
}

/// A HelloAck as a line: who, and whether this host can talk to it.
fn describe(a: &HelloAck) -> String {
    let [major, minor, patch] = a.firmware_version;
    let mut problems = Vec::new();
    if a.protocol_version != PROTOCOL_VERSION {
        problems.push(format!(
            "protocol {} (this host speaks {PROTOCOL_VERSION})",
            a.protocol_version
        ));
    }
    if a.schema_hash != SCHEMA_HASH {
        problems.push(format!(
            "schema {:#018x} (this host's is {SCHEMA_HASH:#018x}): another build",
            a.schema_hash
        ));
    }
    format!(
        "board {}, {} joint(s), firmware {major}.{minor}.{patch}, servo {} Hz, protocol {}, \
         schema {:#018x}, {}; {}",
        a.board_id,
        a.joint_count,
        a.servo_hz,
        a.protocol_version,
        a.schema_hash,
        host::calibration::load_text(&a.settings),
        if problems.is_empty() {
            "compatible with this host".to_string()
        } else {
            format!("NOT compatible: {}", problems.join("; "))
        }
    )
}

#[cfg(test)]
mod tests {
    use super::describe;
    use protocol::{HelloAck, SettingsLoad, PROTOCOL_VERSION, SCHEMA_HASH};

    fn ack(protocol_version: u8, schema_hash: u64) -> HelloAck {
        HelloAck {
            protocol_version,
            schema_hash,
            board_id: 4,
            joint_count: 1,
            firmware_version: [0, 2, 1],
            current_loop_hz: 20_000,
            servo_hz: 1000,
            settings: SettingsLoad::Stored,
        }
    }

    #[test]
    fn an_answer_says_who_and_whether_this_host_can_talk_to_it() {
        let ok = describe(&ack(PROTOCOL_VERSION, SCHEMA_HASH));
        assert!(
            ok.starts_with("board 4, 1 joint(s), firmware 0.2.1"),
            "{ok}"
        );
        assert!(ok.ends_with("compatible with this host"), "{ok}");
        let other = describe(&ack(PROTOCOL_VERSION.wrapping_add(1), SCHEMA_HASH ^ 1));
        assert!(
            other.contains("NOT compatible")
                && other.contains(&format!("this host speaks {PROTOCOL_VERSION}"))
                && other.contains("another build"),
            "{other}"
        );
    }
}
