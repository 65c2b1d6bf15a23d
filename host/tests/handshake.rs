//! Handshake against scripted boards: a matching board is accepted and configured, a board
//! with another schema hash, protocol version or id is refused with the values named; a
//! Hello that goes unanswered is sent again, and the late answers to it are told apart from
//! a HelloAck nobody asked for.

use host::link::session::HELLO_RESEND;
use host::link::{BoardSession, LinkError};
use protocol::{
    ConfigureResult, Decoder, HelloAck, ToBoard, ToHost, PROTOCOL_VERSION, SCHEMA_HASH,
};
use std::time::Duration;
use tokio::io::{AsyncReadExt, AsyncWriteExt, DuplexStream};

/// A scripted board: answers Hello with `ack` and Configure with Accepted.
async fn scripted_board(io: DuplexStream, ack: HelloAck) {
    scripted_board_ignoring(io, ack, 0, Duration::ZERO).await
}

/// As [`scripted_board`], but the first `ignored` Hellos get no answer (lost) and every
/// answer is sent `delay` after the bytes that asked for it.
async fn scripted_board_ignoring(
    mut io: DuplexStream,
    ack: HelloAck,
    mut ignored: usize,
    delay: Duration,
) {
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
                    ToBoard::Hello(_) if ignored > 0 => ignored -= 1,
                    ToBoard::Hello(_) => replies.push(ToHost::HelloAck(ack)),
                    ToBoard::Configure(_) => {
                        replies.push(ToHost::ConfigureResult(ConfigureResult::Accepted))
                    }
                    _ => {}
                }
            }
        });
        if !replies.is_empty() {
            tokio::time::sleep(delay).await;
        }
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

#[tokio::test(start_paused = true)]
async fn an_unanswered_hello_is_sent_again() {
    let board = ack(3, SCHEMA_HASH, PROTOCOL_VERSION);
    let (host_end, board_end) = tokio::io::duplex(4096);
    tokio::spawn(scripted_board_ignoring(board_end, board, 2, Duration::ZERO));
    let start = tokio::time::Instant::now();
    let session = BoardSession::connect(host_end, 3, Duration::from_secs(5))
        .await
        .expect("the third Hello is answered");
    assert_eq!(*session.info(), board);
    let took = start.elapsed();
    assert!(
        took >= HELLO_RESEND * 2 && took < HELLO_RESEND * 3,
        "answered after two resends: {took:?}"
    );
}

#[tokio::test(start_paused = true)]
async fn a_board_that_never_answers_times_out_after_the_reply_timeout() {
    let board = ack(3, SCHEMA_HASH, PROTOCOL_VERSION);
    let (host_end, board_end) = tokio::io::duplex(4096);
    tokio::spawn(scripted_board_ignoring(
        board_end,
        board,
        usize::MAX,
        Duration::ZERO,
    ));
    let start = tokio::time::Instant::now();
    let reply = Duration::from_millis(900);
    let err = BoardSession::connect(host_end, 3, reply)
        .await
        .err()
        .expect("no answer: refused");
    assert!(
        matches!(err, LinkError::Timeout { what: "HelloAck", timeout, .. } if timeout == reply),
        "{err}"
    );
    assert_eq!(start.elapsed(), reply, "gave up at the reply timeout");
}

#[tokio::test(start_paused = true)]
async fn late_answers_to_hellos_sent_again_are_not_taken_for_a_reset() {
    // Every answer comes 1.2 resend intervals late: the first Hello's answer arrives after
    // the second Hello was sent, whose answer comes after the handshake.
    let board = ack(3, SCHEMA_HASH, PROTOCOL_VERSION);
    let (host_end, board_end) = tokio::io::duplex(4096);
    tokio::spawn(scripted_board_ignoring(
        board_end,
        board,
        0,
        HELLO_RESEND.mul_f32(1.2),
    ));
    let mut session = BoardSession::connect(host_end, 3, Duration::from_secs(5))
        .await
        .expect("handshake");
    let late = tokio::time::timeout(Duration::from_secs(1), session.link().recv())
        .await
        .expect("the second Hello's answer comes")
        .expect("frame");
    let ToHost::HelloAck(late) = late.msg else {
        panic!("expected the late HelloAck, got {:?}", late.msg);
    };
    assert!(
        session.is_late_hello_ack(&late),
        "the answer to the Hello sent again"
    );
    assert!(
        !session.is_late_hello_ack(&late),
        "one Hello sent again: a second late answer is somebody else's"
    );
    let other = HelloAck {
        firmware_version: [9, 9, 9],
        ..board
    };
    assert!(!session.is_late_hello_ack(&other));
}
