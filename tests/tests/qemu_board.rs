//! The real firmware binary, end to end: `firmware/boards/qemu-mps2-an386` runs in
//! `qemu-system-arm` (Cortex-M4F), servoing sim-board's emulated motor linked into it, and the
//! host's real link code (`host::link::{FramedLink, BoardSession}`) talks to it over the
//! board's CMSDK UART, which QEMU puts on a local TCP socket.
//!
//! QEMU's clock is neither accurate nor steady, so every time bound here is in device time:
//! the servo tick the board reports in each Telemetry frame (1 kHz nominal). Wall time only
//! bounds how long the test may take.
//!
//! The test skips (with a message) only when `qemu-system-arm` is not installed;
//! `scripts/setup.sh` installs it.
//!
//! The fail-safe tests (`fail_safe_*`) force a panic, a HardFault and a stalled control loop
//! in the armed board (the firmware's `inject=<fault>@<ms>` semihosting argument, QEMU
//! `-append`) and read the outcome from QEMU itself: its exit status, and its trace of every
//! store to the power stage's output enable (FPGAIO LED0 bit 0, `-trace mps2_fpgaio_write`)
//! and of every reset of the watchdog device (`-trace cmsdk_apb_watchdog_reset`: once at
//! power-up, once more when the watchdog resets the machine).
//!
//! The settings tests (`qemu_board_refuses_a_corrupt_block_then_calibrates`,
//! `qemu_board_boots_with_preloaded_settings`) preload the board's settings block: a block
//! with a bad CRC is refused and reported in the HelloAck and Arm is refused until valid
//! settings are written over the link; a calibration is aborted by Stop (nothing stored),
//! another completes (R, L, encoder offset and direction of sim-board's motor) and is stored;
//! a valid block with board id 6 makes the board answer as board 6.

use e2e::corrupt;
use e2e::qemu::{self, QemuBoard};
use e2e::tamper::RewriteSchemaHash;
use firmware::settings::{self, SETTINGS_BLOCK_LEN};
use host::link::{BoardSession, FramedLink, LinkError};
use protocol::{
    ArmMode, BoardConfig, BoardSettings, CalibrationRequest, CalibrationStatus, CalibrationStep,
    Command, ConfigureResult, Decoder, Diagnostics, Fault, Hello, JointCommand, JointConfig,
    JointLimits, LinkCounters, Mode, ReferenceMode, ServoGains, SettingsFault, SettingsLoad,
    SettingsOutcome, Telemetry, TimeoutAction, ToBoard, ToHost, PROTOCOL_VERSION, SCHEMA_HASH,
};
use sim_board::SimMotorParams;
use std::collections::VecDeque;
use std::panic::AssertUnwindSafe;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use tokio::io::{AsyncRead, AsyncWrite};
use tokio::net::TcpStream;

/// The QEMU board's id (`qemu_board::IDENTITY`).
const BOARD_ID: u8 = 1;
/// The angle the emulated joint powers up at (`qemu_board::plant::START_ANGLE`), rad.
const START_ANGLE: f32 = 0.01;
/// How long to wait for any one answer or frame, wall time (QEMU runs at roughly half of
/// real time here, and CI machines are busy).
const REPLY: Duration = Duration::from_secs(10);
/// Servo rate configured, Hz.
const SERVO_HZ: u32 = 1000;
/// Watchdog timeout configured, ms.
const WATCHDOG_MS: u16 = 100;
/// The host sends a command when the newest telemetry is at least this many servo ticks
/// past the one its previous command answered and echoes that command (one command in
/// flight): at most 200 Hz, 6 bytes per servo tick. QEMU hands the CMSDK UART one received
/// byte per main-loop iteration, 2.2–7 kB per wall second measured on a loaded 2-core
/// machine (5–36 bytes per device tick); without the echo condition a slow spell would queue
/// commands up. The board interpolates with the commanded velocity in between.
const COMMAND_EVERY: u32 = 5;

/// The joint inside the binary: sim-board's default motor (the binary's plant uses
/// `SimMotorParams::default()`), with CRANE-X7 joint 1's servo gains.
fn joint_config() -> JointConfig {
    let params = SimMotorParams::default();
    JointConfig {
        gains: ServoGains {
            kp: 256.0,
            kd: 40.0,
            kf: 0.7,
            observer_cutoff: 15.0,
            velocity_cutoff: 150.0,
        },
        dynamics: params.joint_dynamics(),
        limits: JointLimits {
            position_min: -2.5,
            position_max: 2.5,
            velocity_max: 6.0,
            torque_max: 10.0,
            current_max: 15.0,
            tracking_error_max: 0.5,
        },
        motor: params.motor_config(6283.0),
    }
}

fn board_config() -> BoardConfig {
    BoardConfig {
        servo_hz: SERVO_HZ,
        telemetry_decimation: 1,
        diagnostics_decimation: 10,
        watchdog_timeout_ms: WATCHDOG_MS,
        timeout_action: TimeoutAction {
            damping: 0.5,
            torque_limit: 2.0,
        },
        reference: ReferenceMode::Interpolate,
        bus_voltage_min: 12.0,
        bus_voltage_max: 36.0,
        joints: [joint_config()].into_iter().collect(),
    }
}

#[test]
fn qemu_board_end_to_end() {
    if !qemu::qemu_available() {
        eprintln!(
            "SKIPPED qemu_board_end_to_end: {} is not installed (scripts/setup.sh installs it)",
            qemu::QEMU
        );
        return;
    }
    let wall = Instant::now();
    let elf = match qemu::build_firmware() {
        Ok(elf) => elf,
        Err(e) => panic!("building the QEMU board firmware: {e}"),
    };
    println!(
        "built {} in {:.1} s",
        elf.display(),
        wall.elapsed().as_secs_f64()
    );
    let board = match QemuBoard::start(&elf) {
        Ok(b) => b,
        Err(e) => panic!("starting qemu: {e}"),
    };
    let board = qemu::run_session(board, Duration::from_secs(150), |b| Box::pin(session(b)));
    // The host closed its last session with the board Stopped: after IDLE_EXIT_S (10 s) of
    // device time without a frame the firmware exits through semihosting with status 0.
    let quiet = Instant::now();
    let (status, output) = board
        .wait(Duration::from_secs(60))
        .expect("waiting for qemu");
    println!("QEMU printed:\n{output}");
    println!(
        "QEMU exited {:.1} s after the host went quiet with {status:?}; whole test {:.1} s",
        quiet.elapsed().as_secs_f64(),
        wall.elapsed().as_secs_f64()
    );
    assert_eq!(
        status.and_then(|s| s.code()),
        Some(0),
        "the firmware's clean-stop exit status"
    );
    // The watchdog's period against the longest loop iteration of a whole session (the
    // period's justification in the board's watchdog.rs).
    let (longest, reload) = watchdog_feed_interval(&output).expect("the feed-interval report");
    println!(
        "longest interval between watchdog feeds: {longest} of {reload} counts ({:.0}x margin, \
         bound 10x)",
        f64::from(reload) / f64::from(longest.max(1))
    );
    assert!(longest.saturating_mul(10) <= reload);
}

/// `(longest, period)` from the firmware's "longest interval between watchdog feeds N of M
/// counts" line.
fn watchdog_feed_interval(output: &str) -> Option<(u32, u32)> {
    let rest = output
        .split("longest interval between watchdog feeds ")
        .nth(1)?;
    let mut words = rest.split_whitespace();
    let longest = words.next()?.parse().ok()?;
    let _of = words.next()?;
    let reload = words.next()?.parse().ok()?;
    Some((longest, reload))
}

/// Everything the host does with the board, in order.
async fn session(board: &QemuBoard) {
    refused_hello(board).await;
    host_refuses_other_schema(board).await;

    let stream = board.connect().await.expect("connect to the board's UART");
    let mut s = match BoardSession::connect(stream, BOARD_ID, REPLY).await {
        Ok(s) => s,
        Err(e) => panic!("handshake with the QEMU board: {e}"),
    };
    let info = *s.info();
    println!("handshake: {info:?}");
    assert_eq!(
        (info.board_id, info.joint_count, info.current_loop_hz),
        (BOARD_ID, 1, 20_000)
    );
    assert_eq!(info.schema_hash, SCHEMA_HASH);
    if let Err(e) = s.configure(&board_config()).await {
        panic!("configure: {e}");
    }
    let (pong_tick, rtt) = s.ping(42).await.expect("ping");
    println!("ping: answered at device tick {pong_tick}, round trip {rtt:?} wall");

    let wall = Instant::now();
    let mut rec = Record::default();
    let first_tick = hold_then_follow(&mut s, &mut rec).await;
    corrupted_frames(s.link(), &mut rec).await;
    watchdog_timeout_and_stop(&mut s, &mut rec).await;

    let last = rec.telemetry.last().map_or(0, |t| t.tick);
    let secs = wall.elapsed().as_secs_f64();
    println!(
        "device time: {} servo ticks in {secs:.2} s wall = {:.2}× real time",
        last - first_tick,
        f64::from(last - first_tick) / SERVO_HZ as f64 / secs
    );
    println!("qemu up for {:.1} s", board.uptime().as_secs_f64());
}

/// A Hello with another schema hash: the board answers with its own hash and then refuses
/// to arm (its telemetry stays Stopped), though it accepts a configuration.
async fn refused_hello(board: &QemuBoard) {
    let stream = board.connect().await.expect("connect to the board's UART");
    let mut link = FramedLink::new(stream, BOARD_ID);
    let foreign = SCHEMA_HASH ^ 0x0123_4567_89AB_CDEF;
    link.send_raw(&[0]).await.expect("send");
    let hello = Hello {
        protocol_version: PROTOCOL_VERSION,
        schema_hash: foreign,
    };
    link.send(&ToBoard::Hello(hello)).await.expect("send");
    let ack = wait_for(&mut link, |m| match m {
        ToHost::HelloAck(a) => Some(*a),
        _ => None,
    })
    .await;
    println!(
        "mismatched Hello ({foreign:#018x}): board answered with its own hash {:#018x}",
        ack.schema_hash
    );
    assert_eq!(ack.schema_hash, SCHEMA_HASH);
    link.send(&ToBoard::Configure(board_config()))
        .await
        .expect("send");
    let result = wait_for(&mut link, |m| match m {
        ToHost::ConfigureResult(r) => Some(*r),
        _ => None,
    })
    .await;
    assert_eq!(result, ConfigureResult::Accepted);
    let arm = link
        .send(&ToBoard::Arm(ArmMode::PositionHold))
        .await
        .expect("send");
    // From the telemetry that echoes the Arm on, 50 ticks: all Stopped.
    let echoed = wait_for(&mut link, |m| match m {
        ToHost::Telemetry(t) if t.last_host_seq == arm => Some(t.tick),
        _ => None,
    })
    .await;
    let mut modes = Vec::new();
    while modes.len() < 50 {
        if let ToHost::Telemetry(t) = recv(&mut link).await {
            modes.push(t.mode);
        }
    }
    let armed = modes.iter().filter(|m| **m != Mode::Stopped).count();
    println!(
        "Arm after the mismatched Hello (echoed at tick {echoed}): {armed} of 50 ticks \
         not Stopped (bound 0)"
    );
    assert_eq!(armed, 0, "the board armed after a mismatched Hello");
}

/// The real board's HelloAck, with its schema hash changed in transit as a board built from
/// another protocol revision would send it: `BoardSession` refuses to open the session.
async fn host_refuses_other_schema(board: &QemuBoard) {
    let stream = board.connect().await.expect("connect to the board's UART");
    let other = SCHEMA_HASH ^ 1;
    let tampered = RewriteSchemaHash::new(stream, other);
    match BoardSession::connect(tampered, BOARD_ID, REPLY).await {
        Err(LinkError::SchemaMismatch {
            board,
            board_hash,
            host_hash,
        }) => {
            println!(
                "BoardSession refused board {board}: schema {board_hash:#018x} ≠ {host_hash:#018x}"
            );
            assert_eq!(
                (board, board_hash, host_hash),
                (BOARD_ID, other, SCHEMA_HASH)
            );
        }
        Err(e) => panic!("expected SchemaMismatch, got {e}"),
        Ok(_) => panic!("BoardSession accepted a board with another schema hash"),
    }
}

/// What the host saw and sent during the streamed part.
#[derive(Default)]
struct Record {
    telemetry: Vec<Telemetry>,
    diagnostics: Vec<Diagnostics>,
    /// (sequence number, the telemetry tick right before it was sent).
    commands: Vec<(u32, u32)>,
}

impl Record {
    /// For each command, the device ticks from the telemetry it answered to the first
    /// telemetry echoing it (`None`: not echoed in what was recorded).
    fn echo_latencies(&self) -> Vec<Option<u32>> {
        self.commands
            .iter()
            .map(|&(seq, sent_at)| {
                self.telemetry
                    .iter()
                    .find(|t| t.last_host_seq >= seq && t.tick > sent_at)
                    .map(|t| t.tick - sent_at)
            })
            .collect()
    }
}

/// Arms PositionHold (checks it holds), then BilateralFollower on a streamed smooth 0.2 rad
/// move (checks it tracks). Returns the first telemetry tick of the run.
async fn hold_then_follow(s: &mut BoardSession<TcpStream>, rec: &mut Record) -> u32 {
    let arm = s.arm(ArmMode::PositionHold).await.expect("send Arm");
    let link = s.link();
    let hold_cmd = |_| Some(JointCommand::default());
    // Until the Arm is echoed, then 300 ticks of hold.
    let armed_at = loop {
        let (t, _) = stream_one(link, rec, hold_cmd).await;
        if t.last_host_seq >= arm {
            break t.tick;
        }
    };
    let first_tick = rec.telemetry.first().map_or(armed_at, |t| t.tick);
    stream(link, rec, armed_at + 300, hold_cmd).await;
    let hold: Vec<&Telemetry> = rec.telemetry.iter().filter(|t| t.tick > armed_at).collect();
    let hold_drift = hold
        .iter()
        .map(|t| (joint(t).position - START_ANGLE).abs())
        .fold(0.0f32, f32::max);
    let not_holding = hold.iter().filter(|t| t.mode != Mode::PositionHold).count();
    println!(
        "PositionHold from tick {armed_at}: {not_holding} of {} ticks in another mode \
         (bound 0), largest drift from the start angle {:.2} mrad (bound 2 mrad)",
        hold.len(),
        1e3 * hold_drift
    );
    assert_eq!(not_holding, 0);
    assert!(hold_drift < 2e-3);

    // A smooth 0.2 rad move over 0.5 s of device time (peak 0.63 rad/s), then 0.8 s still.
    // The follower law runs at half the gains (Jn/2) and yields to the reaction torque it
    // estimates, and the joint has stiction: expect a lag while moving, an overshoot, and a
    // creep onto the target once the observers have taken up the friction.
    let theta0 = hold.last().map_or(START_ANGLE, |t| joint(t).position);
    let target = theta0 + 0.2;
    let from = rec.telemetry.last().map_or(0, |t| t.tick);
    let reference = move |tick: u32| {
        let s = ((tick.saturating_sub(from)) as f32 / 500.0).min(1.0);
        let pi = std::f32::consts::PI;
        JointCommand {
            position: theta0 + 0.1 * (1.0 - (pi * s).cos()),
            velocity: if s < 1.0 {
                0.1 * pi / 0.5 * (pi * s).sin()
            } else {
                0.0
            },
            ..JointCommand::default()
        }
    };
    let arm = s.arm(ArmMode::BilateralFollower).await.expect("send Arm");
    let link = s.link();
    stream(link, rec, from + 1300, |t| Some(reference(t))).await;
    let follow: Vec<&Telemetry> = rec
        .telemetry
        .iter()
        .filter(|t| t.tick > from && t.last_host_seq >= arm)
        .collect();
    let not_following = follow
        .iter()
        .filter(|t| t.mode != Mode::BilateralFollower)
        .count();
    let error = |t: &&Telemetry| (joint(t).position - reference(t.tick).position).abs();
    let moving = follow
        .iter()
        .filter(|t| t.tick <= from + 500)
        .map(error)
        .fold(0.0f32, f32::max);
    let overshoot = follow
        .iter()
        .filter(|t| t.tick > from + 500)
        .map(|t| joint(t).position - target)
        .fold(0.0f32, f32::max);
    let settled = follow
        .iter()
        .filter(|t| t.tick > from + 1200)
        .map(error)
        .fold(0.0f32, f32::max);
    println!(
        "BilateralFollower, 0.2 rad move from {theta0:.4} rad: {not_following} of {} ticks in \
         another mode (bound 0); |θ − θref(tick)| ≤ {:.2} mrad while moving (bound 30 mrad), \
         overshoot {:.2} mrad (bound 25 mrad), ≤ {:.3} mrad 0.7–0.8 s after the move \
         (bound 3 mrad)",
        follow.len(),
        1e3 * moving,
        1e3 * overshoot,
        1e3 * settled
    );
    let end = rec.telemetry.last().map_or(0, |t| t.tick);
    let lat = rec.echo_latencies();
    // Commands sent in the last 100 ticks may still be on their way.
    let lost = rec
        .commands
        .iter()
        .zip(&lat)
        .filter(|((_, at), l)| l.is_none() && at + 100 < end)
        .count();
    let mut sorted: Vec<u32> = lat.iter().flatten().copied().collect();
    sorted.sort_unstable();
    let pick = |q: f64| {
        let i = (q * sorted.len().saturating_sub(1) as f64) as usize;
        sorted.get(i).copied().unwrap_or(u32::MAX)
    };
    let (median, max) = (pick(0.5), pick(1.0));
    println!(
        "{} commands, {lost} never echoed (bound 0); device ticks from the telemetry a command \
         answered to the first telemetry echoing it: median {median} (bound 10), 90 % {}, \
         max {max} (a figure, not asserted: QEMU's device ticks run on the host's wall clock, \
         so one scheduling hiccup on a loaded machine sets it)",
        rec.commands.len(),
        pick(0.9)
    );
    assert_eq!(not_following, 0);
    assert!(moving < 30e-3);
    assert!(overshoot < 25e-3);
    assert!(settled < 3e-3);

    assert_eq!(lost, 0, "commands never echoed");
    // The median is the firmware's echo path (one frame per tick); the maximum measures the
    // machine's scheduling, not the firmware, and is reported above.
    assert!(median <= 10, "median echo latency {median} ticks");
    let seqs: Vec<u32> = rec.telemetry.iter().map(|t| t.last_host_seq).collect();
    assert!(
        seqs.windows(2).all(|w| w[0] <= w[1]),
        "last_host_seq went backwards"
    );
    first_tick
}

/// Bit-flipped frames, wire-level flips, garbage, a frame of another protocol version and one
/// of an unknown message kind, sent between streamed commands: the board's Diagnostics link
/// counters must rise by exactly what the same decoder on the host predicts, and the stream
/// carries on (still following, commands still echoed).
async fn corrupted_frames(link: &mut FramedLink<TcpStream>, rec: &mut Record) {
    let hold = rec
        .commands
        .last()
        .and_then(|_| rec.telemetry.last())
        .map_or(JointCommand::default(), |t| JointCommand {
            position: joint(t).position,
            ..JointCommand::default()
        });
    // The counters before: the latest Diagnostics received (made before anything below).
    let before = stream_until_diagnostics(link, rec, hold).await;

    let command = ToBoard::Command(Command {
        joints: [hold].into_iter().collect(),
    });
    let raw = corrupt::raw_frame(BOARD_ID, 0xFFFF_0000, &command);
    let good_wire = corrupt::wire(&raw);
    let mut injected: Vec<Vec<u8>> = Vec::new();
    for k in 0..5 {
        injected.push(corrupt::bit_flipped(&raw, 13 + 37 * k));
    }
    for k in 0..3 {
        injected.push(corrupt::wire_bit_flipped(&good_wire, 21 + 53 * k));
    }
    injected.push(corrupt::garbage(0xC0FFEE, 40));
    injected.push(corrupt::with_version(
        &raw,
        PROTOCOL_VERSION.wrapping_add(1),
    ));
    injected.push(corrupt::with_kind(&raw, 100));
    let mut predicted = Decoder::<ToBoard>::new();
    for bytes in &injected {
        predicted.feed_slice(bytes, |_| {});
    }
    let predicted = predicted.counters();

    // Interleave them with the stream: one corrupted frame right after each command.
    let count = injected.len();
    let start = rec.telemetry.last().map_or(0, |t| t.tick);
    let mut pending: VecDeque<Vec<u8>> = injected.into();
    let mut last_injection_seq = 0;
    while !pending.is_empty() {
        if let (_, Some(seq)) = stream_one(link, rec, |_| Some(hold)).await {
            if let Some(bytes) = pending.pop_front() {
                link.send_raw(&bytes).await.expect("send corrupted frame");
                last_injection_seq = seq;
            }
        }
    }
    // The first command sent after the last injection: once a telemetry frame echoes it, the
    // board has read every byte before it, and the next Diagnostics counts them all.
    let mut check_seq = None;
    let after = loop {
        let (_, sent) = stream_one(link, rec, |_| Some(hold)).await;
        check_seq = check_seq.or(sent);
        let Some(seq) = check_seq else { continue };
        let echoed = rec.telemetry.iter().find(|t| t.last_host_seq >= seq);
        let counted = echoed.and_then(|e| rec.diagnostics.iter().find(|d| d.tick >= e.tick));
        if let Some(d) = counted {
            break d.link;
        }
    };
    let delta = |f: fn(&LinkCounters) -> u32| f(&after).wrapping_sub(f(&before));
    let seen = LinkCounters {
        ok: delta(|c| c.ok),
        cobs: delta(|c| c.cobs),
        crc: delta(|c| c.crc),
        oversize: delta(|c| c.oversize),
        version: delta(|c| c.version),
        unknown_kind: delta(|c| c.unknown_kind),
        malformed: delta(|c| c.malformed),
    };
    println!(
        "{count} corrupted frames injected from tick {start}: board counted {seen:?}; the host-side \
         decoder predicts {predicted:?} (ok aside)"
    );
    assert_eq!(
        (
            seen.cobs,
            seen.crc,
            seen.oversize,
            seen.version,
            seen.unknown_kind,
            seen.malformed
        ),
        (
            predicted.cobs,
            predicted.crc,
            predicted.oversize,
            predicted.version,
            predicted.unknown_kind,
            predicted.malformed
        )
    );
    assert!(seen.crc >= 5 && seen.version == 1 && seen.unknown_kind == 1);
    assert!(
        seen.ok > 0,
        "no valid frame counted while the corrupted ones went in"
    );
    let since: Vec<&Telemetry> = rec.telemetry.iter().filter(|t| t.tick > start).collect();
    let off = since
        .iter()
        .filter(|t| t.mode != Mode::BilateralFollower)
        .count();
    let echoed_last = since
        .iter()
        .map(|t| t.last_host_seq)
        .max()
        .unwrap_or_default();
    println!(
        "during the corruption: {off} of {} ticks not following (bound 0), last_host_seq \
         reached {echoed_last} (last command before the check {last_injection_seq})",
        since.len()
    );
    assert_eq!(off, 0);
    assert!(echoed_last >= last_injection_seq);
}

/// Stops streaming: Timeout must latch within watchdog_timeout + 1 servo tick of device time
/// after the tick that first echoed the last command, stay latched (a late command does not
/// leave it), and Stop must clear it.
async fn watchdog_timeout_and_stop(s: &mut BoardSession<TcpStream>, rec: &mut Record) {
    let link = s.link();
    let last_seq = rec.commands.last().map_or(0, |c| c.0);
    let timeout_ticks = (u32::from(WATCHDOG_MS) * SERVO_HZ).div_ceil(1000);
    // The tick that first echoed the last command (it may have been seen already).
    let first_echo = |rec: &Record| {
        rec.telemetry
            .iter()
            .find(|t| t.last_host_seq >= last_seq)
            .map(|t| t.tick)
    };
    let latched = loop {
        let ToHost::Telemetry(t) = recv(link).await else {
            continue;
        };
        let (mode, tick) = (t.mode, t.tick);
        rec.telemetry.push(t);
        if mode == Mode::Timeout {
            break tick;
        }
        if let Some(a) = first_echo(rec) {
            assert!(tick <= a + timeout_ticks + 1, "no Timeout by tick {tick}");
            assert_eq!(
                mode,
                Mode::BilateralFollower,
                "left follower before the timeout"
            );
        }
    };
    let arrived = first_echo(rec);
    let arrived = arrived.expect("the last command was echoed before Timeout");
    let after = latched - arrived;
    println!(
        "watchdog: last command first echoed at tick {arrived}, Timeout at tick {latched}: \
         {after} ticks (bound {timeout_ticks}..={})",
        timeout_ticks + 1
    );
    assert!((timeout_ticks..=timeout_ticks + 1).contains(&after));

    // Latched: a command does not leave Timeout.
    let late = send_command(link, rec, latched, JointCommand::default()).await;
    let mut after_late = 0;
    while after_late < 30 {
        if let ToHost::Telemetry(t) = recv(link).await {
            if t.last_host_seq >= late {
                after_late += 1;
                assert_eq!(t.mode, Mode::Timeout, "Timeout did not stay latched");
            }
            rec.telemetry.push(t);
        }
    }

    let stop = s.stop().await.expect("send Stop");
    let link = s.link();
    let stopped = wait_for(link, |m| match m {
        ToHost::Telemetry(t) if t.last_host_seq >= stop => Some(t.clone()),
        _ => None,
    })
    .await;
    println!(
        "Stop (seq {stop}) at tick {}: mode {:?}, fault {:?}",
        stopped.tick, stopped.mode, stopped.fault.code
    );
    assert_eq!(stopped.mode, Mode::Stopped);
    assert_eq!(stopped.fault, Fault::NONE);
    rec.telemetry.push(stopped);
}

/// The only joint of a telemetry frame.
fn joint(t: &Telemetry) -> protocol::JointState {
    t.joints.first().copied().unwrap_or_default()
}

/// The next accepted frame's message, within [`REPLY`].
async fn recv<T: AsyncRead + AsyncWrite + Unpin>(link: &mut FramedLink<T>) -> ToHost {
    match tokio::time::timeout(REPLY, link.recv()).await {
        Ok(Ok(frame)) => frame.msg,
        Ok(Err(e)) => panic!("board link: {e}"),
        Err(_) => panic!("no frame from the board within {REPLY:?}"),
    }
}

/// Receives until `pick` accepts a message.
async fn wait_for<T: AsyncRead + AsyncWrite + Unpin, R>(
    link: &mut FramedLink<T>,
    mut pick: impl FnMut(&ToHost) -> Option<R>,
) -> R {
    loop {
        if let Some(r) = pick(&recv(link).await) {
            return r;
        }
    }
}

async fn send_command(
    link: &mut FramedLink<TcpStream>,
    rec: &mut Record,
    tick: u32,
    cmd: JointCommand,
) -> u32 {
    let msg = ToBoard::Command(Command {
        joints: [cmd].into_iter().collect(),
    });
    let seq = link.send(&msg).await.expect("send Command");
    rec.commands.push((seq, tick));
    seq
}

/// Waits for the next frame, then takes every frame that has already arrived (recording
/// Telemetry and Diagnostics) and returns the newest Telemetry, so a host that was held up
/// acts on the board's latest state rather than working through a backlog.
async fn receive_batch<T: AsyncRead + AsyncWrite + Unpin>(
    link: &mut FramedLink<T>,
    rec: &mut Record,
) -> Option<Telemetry> {
    let mut msg = recv(link).await;
    let mut newest = None;
    loop {
        match msg {
            ToHost::Telemetry(t) => {
                rec.telemetry.push(t.clone());
                newest = Some(t);
            }
            ToHost::Diagnostics(d) => rec.diagnostics.push(d),
            _ => {}
        }
        // A zero timeout polls once: a frame that is already here, or nothing.
        match tokio::time::timeout(Duration::ZERO, link.recv()).await {
            Ok(Ok(frame)) => msg = frame.msg,
            Ok(Err(e)) => panic!("board link: {e}"),
            Err(_) => return newest,
        }
    }
}

/// Receives up to the next Telemetry and, if it is [`COMMAND_EVERY`] ticks past the last
/// command's and echoes it, sends `reference(tick)`. Returns that telemetry and the command's sequence
/// number, if one was sent.
async fn stream_one(
    link: &mut FramedLink<TcpStream>,
    rec: &mut Record,
    reference: impl Fn(u32) -> Option<JointCommand>,
) -> (Telemetry, Option<u32>) {
    loop {
        let Some(t) = receive_batch(link, rec).await else {
            continue;
        };
        let due = rec
            .commands
            .last()
            .is_none_or(|&(seq, at)| t.tick >= at + COMMAND_EVERY && t.last_host_seq >= seq);
        let mut sent = None;
        if due {
            if let Some(cmd) = reference(t.tick) {
                sent = Some(send_command(link, rec, t.tick, cmd).await);
            }
        }
        return (t, sent);
    }
}

/// Streams until telemetry reaches tick `until`.
async fn stream(
    link: &mut FramedLink<TcpStream>,
    rec: &mut Record,
    until: u32,
    reference: impl Fn(u32) -> Option<JointCommand> + Copy,
) {
    while stream_one(link, rec, reference).await.0.tick < until {}
}

/// Streams `hold` until the next Diagnostics; returns its link counters.
async fn stream_until_diagnostics(
    link: &mut FramedLink<TcpStream>,
    rec: &mut Record,
    hold: JointCommand,
) -> LinkCounters {
    let seen = rec.diagnostics.len();
    while rec.diagnostics.len() == seen {
        stream_one(link, rec, |_| Some(hold)).await;
    }
    rec.diagnostics
        .last()
        .map_or(LinkCounters::default(), |d| d.link)
}

/// Device time from the power stage's first enable to the injected fault, ms.
const INJECT_AFTER_MS: u32 = 200;

/// A fault that ends the run in its handler: the outputs went off through the fault path,
/// QEMU exited with `status`, the firmware printed every line of `printed`, and nothing reset.
fn assert_fault_ends_in_its_handler(fault: &str, status: i32, printed: &[&str]) {
    let Some(run) = fault_run(fault) else {
        return;
    };
    run.assert_outputs_enabled_then_disabled_by_the_fault_path();
    assert_eq!(run.status, Some(status), "the {fault} exit status");
    for text in printed {
        assert!(
            run.printed(text),
            "{fault}: the firmware did not print {text:?}"
        );
    }
    assert_eq!(
        run.watchdog_device_resets(),
        1,
        "no reset: the run ended in the handler"
    );
}

#[test]
fn fail_safe_panic_leaves_the_power_stage_off() {
    assert_fault_ends_in_its_handler(
        "panic",
        1,
        &[
            "injecting Panic in current-loop period",
            "power stage outputs disabled: injected panic in current-loop period",
        ],
    );
}

#[test]
fn fail_safe_hard_fault_leaves_the_power_stage_off() {
    assert_fault_ends_in_its_handler(
        "hardfault",
        3,
        &[
            "injecting HardFault in current-loop period",
            "HardFault at pc",
            "power stage outputs disabled",
        ],
    );
}

/// The stall is ended by the watchdog: QEMU exits by itself (the test only bounds the wall
/// time), after its NMI turned the outputs off and its reset restarted the firmware.
#[test]
fn fail_safe_stalled_loop_is_cut_and_reset_by_the_watchdog() {
    let Some(run) = fault_run("stall") else {
        return;
    };
    run.assert_outputs_enabled_then_disabled_by_the_fault_path();
    assert_eq!(
        run.status,
        Some(4),
        "the exit status after a watchdog reset"
    );
    assert_eq!(
        run.watchdog_device_resets(),
        2,
        "the watchdog device reset at power-up and by the machine reset it caused"
    );
    let stalled = run
        .number_after("injecting Stall in current-loop period ")
        .expect("the stall was injected");
    let fed = run
        .number_after("watchdog expired (last fed in current-loop period ")
        .expect("the watchdog's NMI ran");
    println!("stalled in period {stalled}, last fed in period {fed}");
    assert_eq!(fed, stalled, "fed after every period up to the stalled one");
    assert!(run.printed("power stage outputs were enabled, now disabled"));
    assert!(
        run.printed("started after a watchdog reset: the loop was last fed in current-loop period")
    );
    assert!(
        run.printed("the power stage outputs were enabled when it expired; they read disabled now")
    );
}

/// A fail-safe run: QEMU's exit status and everything it printed (the firmware's semihosting
/// output on stdout, QEMU's trace on stderr).
struct FaultRun {
    status: Option<i32>,
    output: String,
}

/// One event of QEMU's trace.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum TraceEvent {
    /// A store to FPGAIO LED0: whether it sets the output enable (bit 0).
    OutputEnable(bool),
    /// The watchdog device was reset (power-up or a machine reset).
    WatchdogDeviceReset,
}

impl FaultRun {
    fn printed(&self, text: &str) -> bool {
        self.output.contains(text)
    }

    fn number_after(&self, prefix: &str) -> Option<u64> {
        let rest = self.output.split(prefix).nth(1)?;
        let digits: String = rest.chars().take_while(char::is_ascii_digit).collect();
        digits.parse().ok()
    }

    /// The trace events, in order (QEMU writes them all to stderr).
    fn trace(&self) -> Vec<TraceEvent> {
        self.output
            .lines()
            .filter_map(|line| {
                if line.contains("cmsdk_apb_watchdog_reset") {
                    return Some(TraceEvent::WatchdogDeviceReset);
                }
                let rest = line.split("mps2_fpgaio_write").nth(1)?;
                let rest = rest.split("offset 0x0 data 0x").nth(1)?;
                let hex: String = rest.chars().take_while(char::is_ascii_hexdigit).collect();
                let value = u32::from_str_radix(&hex, 16).ok()?;
                Some(TraceEvent::OutputEnable(value & 1 != 0))
            })
            .collect()
    }

    fn watchdog_device_resets(&self) -> usize {
        self.trace()
            .iter()
            .filter(|e| **e == TraceEvent::WatchdogDeviceReset)
            .count()
    }

    /// The outputs were enabled (the fault hit a switching bridge), and the last store to the
    /// enable before the run ended, or before the machine reset, disabled them: the fault path
    /// turned them off, not the end of QEMU or the reset.
    fn assert_outputs_enabled_then_disabled_by_the_fault_path(&self) {
        let trace = self.trace();
        println!("QEMU trace: {trace:?}");
        let before_reset: Vec<TraceEvent> = trace
            .iter()
            .copied()
            .skip(1) // the power-up reset of the watchdog device
            .take_while(|e| *e != TraceEvent::WatchdogDeviceReset)
            .collect();
        assert_eq!(
            trace.first(),
            Some(&TraceEvent::WatchdogDeviceReset),
            "the trace starts at power-up"
        );
        assert!(
            before_reset.contains(&TraceEvent::OutputEnable(true)),
            "the power stage was never enabled: the fault did not hit a switching bridge"
        );
        assert_eq!(
            before_reset.last(),
            Some(&TraceEvent::OutputEnable(false)),
            "the PWM outputs were left enabled"
        );
    }
}

/// Builds and starts the board with `inject=<fault>@INJECT_AFTER_MS`, arms it and waits for
/// QEMU to exit by itself. `None` (test skipped) without `qemu-system-arm`.
fn fault_run(fault: &str) -> Option<FaultRun> {
    if !qemu::qemu_available() {
        eprintln!(
            "SKIPPED fail-safe test ({fault}): {} is not installed (scripts/setup.sh installs it)",
            qemu::QEMU
        );
        return None;
    }
    let elf = match qemu::build_firmware() {
        Ok(elf) => elf,
        Err(e) => panic!("building the QEMU board firmware: {e}"),
    };
    let inject = format!("inject={fault}@{INJECT_AFTER_MS}");
    let args = [
        "-append",
        inject.as_str(),
        "-trace",
        "mps2_fpgaio_write",
        "-trace",
        "cmsdk_apb_watchdog_reset",
    ];
    let board = match QemuBoard::start_with(&elf, &args) {
        Ok(b) => b,
        Err(e) => panic!("starting qemu: {e}"),
    };
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .expect("a tokio runtime");
    let armed = std::panic::catch_unwind(AssertUnwindSafe(|| {
        runtime.block_on(async {
            tokio::time::timeout(Duration::from_secs(120), arm_until_the_link_ends(&board))
                .await
                .expect("armed within 120 s of wall time")
        })
    }));
    // The firmware ends the run itself; the limit only keeps a broken fail-safe from hanging
    // the test (QEMU is then killed and the status is None).
    let (status, output) = board
        .wait(Duration::from_secs(120))
        .expect("waiting for qemu");
    println!("QEMU ({status:?}) printed:\n{output}");
    if let Err(panic) = armed {
        std::panic::resume_unwind(panic);
    }
    Some(FaultRun {
        status: status.and_then(|s| s.code()),
        output,
    })
}

/// Hello, Configure (link watchdog at its longest, so the board holds without a stream of
/// commands), Arm PositionHold; then reads until the board's link ends.
async fn arm_until_the_link_ends(board: &QemuBoard) {
    let stream = board.connect().await.expect("connect to the board's UART");
    let mut s = match BoardSession::connect(stream, BOARD_ID, REPLY).await {
        Ok(s) => s,
        Err(e) => panic!("handshake with the QEMU board: {e}"),
    };
    let config = BoardConfig {
        watchdog_timeout_ms: 10_000,
        reference: ReferenceMode::Hold,
        ..board_config()
    };
    if let Err(e) = s.configure(&config).await {
        panic!("configure: {e}");
    }
    let arm = s.arm(ArmMode::PositionHold).await.expect("send Arm");
    let link = s.link();
    let held = wait_for(link, |m| match m {
        ToHost::Telemetry(t) if t.last_host_seq >= arm && t.mode == Mode::PositionHold => {
            Some(t.tick)
        }
        _ => None,
    })
    .await;
    println!("armed: PositionHold at servo tick {held}");
    // Until QEMU closes the socket (the run ended) or the board goes silent (stalled).
    while let Ok(Ok(_)) = tokio::time::timeout(REPLY, link.recv()).await {}
}

// ----- stored settings and calibration -------------------------------------------------------
//
// The board keeps its settings block in the FPGA block RAM at 0x0100_1000
// (`qemu_board::settings_store`); a test gives it stored settings at boot by preloading that
// block with QEMU's generic loader (`-device loader,file=…,addr=0x01001000,force-raw=on`), the
// block encoded by the firmware's own `firmware::settings::encode` (or corrupted).

/// Address of the board's settings block (`qemu_board::settings_store::SETTINGS_ADDRESS`).
const SETTINGS_ADDRESS: &str = "0x01001000";

/// A settings block file for `settings`, then `corrupt` applied; its path.
fn block_file(name: &str, settings: &BoardSettings, corrupt: fn(&mut [u8])) -> PathBuf {
    let mut block = [0u8; SETTINGS_BLOCK_LEN];
    settings::encode(settings, 1, &mut block).expect("valid settings");
    corrupt(&mut block);
    let path = std::env::temp_dir().join(format!("hpm-{name}-{}.bin", std::process::id()));
    std::fs::write(&path, block).expect("write the block file");
    path
}

/// Runs `session` against a fresh QEMU board whose settings block is preloaded from `block`
/// with QEMU's generic loader; checks the firmware's clean exit (status 0: the session left
/// it Stopped).
fn with_board(block: &Path, session: impl for<'a> FnOnce(&'a QemuBoard) -> qemu::Session<'a>) {
    let elf = qemu::build_firmware().expect("building the QEMU board firmware");
    let loader = format!(
        "loader,file={},addr={SETTINGS_ADDRESS},force-raw=on",
        block.display()
    );
    let board = QemuBoard::start_with(&elf, &["-device", &loader]).expect("starting qemu");
    let board = qemu::run_session(board, Duration::from_secs(150), session);
    let (status, output) = board
        .wait(Duration::from_secs(60))
        .expect("waiting for qemu");
    println!("QEMU printed:\n{output}");
    assert_eq!(
        status.and_then(|s| s.code()),
        Some(0),
        "clean-stop exit status"
    );
    let _ = std::fs::remove_file(block);
}

async fn connect_as(board: &QemuBoard, id: u8) -> BoardSession<TcpStream> {
    let stream = board.connect().await.expect("connect to the board's UART");
    match BoardSession::connect(stream, id, REPLY).await {
        Ok(s) => s,
        Err(e) => panic!("handshake with the QEMU board as board {id}: {e}"),
    }
}

/// The mode of the next Telemetry at least `ticks` servo ticks after the first one seen.
async fn mode_after(link: &mut FramedLink<TcpStream>, ticks: u32) -> Mode {
    let first = wait_for(link, |m| match m {
        ToHost::Telemetry(t) => Some(t.tick),
        _ => None,
    })
    .await;
    wait_for(link, |m| match m {
        ToHost::Telemetry(t) if t.tick >= first + ticks => Some(t.mode),
        _ => None,
    })
    .await
}

/// The mode of the first telemetry frame that shows `want`, or of the last one read once
/// `ticks` board ticks have passed since the first frame read. Telemetry queued before a
/// command took effect (many frames when the machine is loaded) is read past, not mistaken
/// for the board's answer.
async fn mode_within(link: &mut FramedLink<TcpStream>, want: Mode, ticks: u32) -> Mode {
    let mut first = None;
    wait_for(link, |m| match m {
        ToHost::Telemetry(t) => {
            let start = *first.get_or_insert(t.tick);
            (t.mode == want || t.tick >= start + ticks).then_some(t.mode)
        }
        _ => None,
    })
    .await
}

#[test]
fn qemu_board_refuses_a_corrupt_block_then_calibrates() {
    if !qemu::qemu_available() {
        eprintln!(
            "SKIPPED: {} is not installed (scripts/setup.sh)",
            qemu::QEMU
        );
        return;
    }
    let mut stored = settings::defaults(BOARD_ID, 1);
    stored.baud = 3_000_000;
    let block = block_file("bad-crc", &stored, |b| b[12] ^= 0x10);
    with_board(&block, |board| {
        Box::pin(async move {
            let mut s = connect_as(board, BOARD_ID).await;
            let info = *s.info();
            println!("handshake: {info:?}");
            assert_eq!(info.settings, SettingsLoad::Refused(SettingsFault::BadCrc));
            s.configure(&board_config()).await.expect("configure");
            s.arm(ArmMode::PositionHold).await.expect("send Arm");
            assert_eq!(mode_after(s.link(), 50).await, Mode::Stopped, "Arm refused");

            let fixed = settings::defaults(BOARD_ID, 1);
            let report = s.set_settings(&fixed).await.expect("SetSettings");
            assert_eq!(report.outcome, SettingsOutcome::Written);

            // A calibration aborted by Stop once it drives.
            let link = s.link();
            link.send(&ToBoard::Calibrate(CalibrationRequest { current: 2.0 }))
                .await
                .expect("send Calibrate");
            wait_for(link, |m| match m {
                ToHost::Calibration(r)
                    if r.status == CalibrationStatus::Running(CalibrationStep::Resistance) =>
                {
                    Some(())
                }
                _ => None,
            })
            .await;
            link.send(&ToBoard::Stop).await.expect("send Stop");
            let end = wait_for(link, |m| match m {
                ToHost::Calibration(r) if !matches!(r.status, CalibrationStatus::Running(_)) => {
                    Some(r.status)
                }
                _ => None,
            })
            .await;
            assert_eq!(end, CalibrationStatus::Aborted);
            let report = s.get_settings().await.expect("GetSettings");
            assert_eq!(
                report.settings.joints[0].calibration, None,
                "nothing stored"
            );

            // A calibration that completes.
            let wall = Instant::now();
            let reports = s
                .calibrate(2.0, Duration::from_secs(60), std::future::pending(), |r| {
                    println!("  {r:?}")
                })
                .await
                .expect("calibration");
            println!(
                "calibration took {:.1} s wall",
                wall.elapsed().as_secs_f64()
            );
            let result = match reports.last().map(|r| r.status) {
                Some(CalibrationStatus::Done(c)) => c,
                other => panic!("no Done: {other:?}"),
            };
            let truth = SimMotorParams::default();
            assert!((result.resistance - truth.resistance).abs() < 0.1 * truth.resistance);
            assert!((result.inductance - truth.inductance).abs() < 0.2 * truth.inductance);
            assert_eq!(result.encoder_direction, 1);
            let d =
                (result.encoder_offset - truth.encoder_offset).rem_euclid(std::f32::consts::TAU);
            assert!(d.min(std::f32::consts::TAU - d) < 0.1, "{result:?}");
            let report = s.get_settings().await.expect("GetSettings");
            assert_eq!(report.settings.joints[0].calibration, Some(result));
            // Arm is allowed again now that valid settings are stored; leave it Stopped.
            s.arm(ArmMode::PositionHold).await.expect("send Arm");
            let link = s.link();
            assert_eq!(
                mode_within(link, Mode::PositionHold, 2000).await,
                Mode::PositionHold
            );
            s.stop().await.expect("send Stop");
            assert_eq!(
                mode_within(s.link(), Mode::Stopped, 2000).await,
                Mode::Stopped
            );
        })
    });
}

#[test]
fn qemu_board_boots_with_preloaded_settings() {
    if !qemu::qemu_available() {
        eprintln!(
            "SKIPPED: {} is not installed (scripts/setup.sh)",
            qemu::QEMU
        );
        return;
    }
    let mut stored = settings::defaults(6, 1);
    stored.joints[0].encoder_counts = 2048;
    let block = block_file("id-6", &stored, |_| {});
    with_board(&block, |board| {
        Box::pin(async move {
            let mut s = connect_as(board, 6).await;
            assert_eq!(
                (s.info().board_id, s.info().settings),
                (6, SettingsLoad::Stored)
            );
            let report = s.get_settings().await.expect("GetSettings");
            let mut expected = settings::defaults(6, 1);
            expected.joints[0].encoder_counts = 2048;
            assert_eq!(report.settings, expected);
        })
    });
}
