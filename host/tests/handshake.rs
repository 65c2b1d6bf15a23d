//! Handshake against scripted boards: a matching board is accepted and configured, a board
//! with another schema hash, protocol version or id is refused with the values named.

use host::link::{BoardSession, LinkError};
use protocol::{
    ConfigureResult, Decoder, HelloAck, ToBoard, ToHost, PROTOCOL_VERSION, SCHEMA_HASH,
};
use std::time::Duration;
use tokio::io::{AsyncReadExt, AsyncWriteExt, DuplexStream};

/// A scripted board: answers Hello with `ack` and Configure with Accepted.
async fn scripted_board(mut io: DuplexStream, ack: HelloAck) {
    let mut decoder: Decoder<ToBoard> = Decoder::new();
    let mut buf = [0u8; 512];
    let mut out = [0u8; protocol::MAX_FRAME];
    let mut seq = 0;
    loop {
        let n = match io.read(&mut buf).await {
            Ok(0) | Err(_) => return,
            Ok(n) => n,
        };
        let mut replies = Vec::new();
        decoder.feed_slice(&buf[..n], |r| {
            if let Ok(f) = r {
                match f.msg {
                    ToBoard::Hello(_) => replies.push(ToHost::HelloAck(ack)),
                    ToBoard::Configure(_) => {
                        replies.push(ToHost::ConfigureResult(ConfigureResult::Accepted))
                    }
                    _ => {}
                }
            }
        });
        for r in replies {
            seq += 1;
            let Ok(len) = protocol::encode(ack.board_id, seq, &r, &mut out) else {
                return;
            };
            if io.write_all(&out[..len]).await.is_err() {
                return;
            }
        }
    }
}

fn ack(board_id: u8, schema_hash: u64, protocol_version: u8) -> HelloAck {
    HelloAck {
        protocol_version,
        schema_hash,
        board_id,
        joint_count: 1,
        firmware_version: [0, 1, 0],
        current_loop_hz: 20_000,
        servo_hz: 1000,
        settings: protocol::SettingsLoad::NeverConfigured,
    }
}

async fn connect(board: HelloAck, expect_id: u8) -> Result<(), LinkError> {
    let (host_end, board_end) = tokio::io::duplex(4096);
    tokio::spawn(scripted_board(board_end, board));
    BoardSession::connect(host_end, expect_id, Duration::from_millis(300))
        .await
        .map(|_| ())
}

#[tokio::test]
async fn matching_board_is_accepted() {
    connect(ack(3, SCHEMA_HASH, PROTOCOL_VERSION), 3)
        .await
        .expect("handshake");
}

#[tokio::test]
async fn mismatched_schema_is_refused() {
    let other = SCHEMA_HASH ^ 0x5a5a;
    let err = connect(ack(3, other, PROTOCOL_VERSION), 3)
        .await
        .expect_err("must refuse");
    let text = err.to_string();
    println!("refusal: {text}");
    assert!(
        matches!(err, LinkError::SchemaMismatch { board: 3, board_hash, host_hash } if board_hash == other && host_hash == SCHEMA_HASH)
    );
    assert!(text.contains(&format!("{other:#018x}")), "{text}");
}

#[tokio::test]
async fn other_protocol_version_is_refused() {
    let err = connect(ack(3, SCHEMA_HASH, PROTOCOL_VERSION.wrapping_add(1)), 3)
        .await
        .expect_err("must refuse");
    assert!(matches!(err, LinkError::VersionMismatch { .. }), "{err}");
}

#[tokio::test]
async fn wrong_board_id_is_refused() {
    let err = connect(ack(4, SCHEMA_HASH, PROTOCOL_VERSION), 3)
        .await
        .expect_err("must refuse");
    assert!(
        matches!(
            err,
            LinkError::WrongBoard {
                expected: 3,
                found: 4
            }
        ),
        "{err}"
    );
}
