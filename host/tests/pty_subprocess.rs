//! End to end against the `hil-mock` BINARY as a subprocess (not the in-process rig): it
//! prints one pty per board, and the host reaches the boards only through those serial
//! devices, as it would reach hardware.
//!
//! - handshake with a board of this build; a host of another build (foreign schema hash in
//!   its Hello) is answered but never armed; a board of another build (foreign schema hash in
//!   its HelloAck) is refused by the host, naming both hashes;
//! - coupled teleoperation through the library, and `hpm teleop`;
//! - `hpm record` of two episodes of a shipped task, then one more appended
//!   through the library (lockstep): the dataset reads back to exactly the values pushed, the
//!   raw Parquet columns agree, and the folder and `meta/info.json` follow LeRobotDataset v3;
//! - a board reset injected by the binary (`--faults reset=…`) mid-stream is detected and
//!   recovered without motion resuming;
//! - a board whose line goes dead (`--faults loss=…`: over a pty the port stays open and
//!   silent) stops both arms once it missed `[link] missed_cycles_limit` servo cycles, and
//!   is sent Stop when it talks again.
//!
//! The handshake test runs the rig in real time; the others in lockstep virtual time (the
//! rig waits for the host, so a loaded machine cannot trip a watchdog). The tests run one at
//! a time (each drives a 14-board rig; CI machines have few cores).

mod common;

use common::hil_mock::{workspace_root, HilMock};
use common::lerobot::{self, Expected};
use common::readback::{assert_columns_are, assert_episode_is, leader_range, Recorded};
use host::bilateral::{Bilateral, EngageOptions};
use host::coupling::{Coupling, CouplingOptions, Phase};
use host::link::{ArmSide, BoardSession, FramedLink, LinkError};
use host::pair::{LinkOptions, PairLinks};
use host::setup::{board_ports, connectors, Placement};
use host::state::ArmLayout;
use protocol::{
    ArmMode, Decoder, Hello, Mode, ToBoard, ToHost, MAX_FRAME, PROTOCOL_VERSION, SCHEMA_HASH,
};
use robot::{Chain, Robot};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::sync::{Mutex, MutexGuard};

const TASK: &str = "tasks/pick-place-right-to-left.toml";
/// XOR-ed into a schema hash to make it another build's.
const FOREIGN: u64 = 0x5a5a_0000_0000_a5a5;

/// One test at a time (an async lock: it is held across the test's awaits).
async fn one_at_a_time() -> MutexGuard<'static, ()> {
    static LOCK: Mutex<()> = Mutex::const_new(());
    LOCK.lock().await
}

fn robot_path() -> PathBuf {
    workspace_root().join("robots/crane-x7.toml")
}

fn robot() -> Robot {
    Robot::load(robot_path()).expect("robot file")
}

/// Links to every board of both arms through a lockstep rig's ptys (as `--leader-ports` /
/// `--follower-ports` with `--lockstep` would give them); `lossy`: the rig injects link
/// faults, so a cycle whose frame it dropped is closed by a wall-clock deadline.
fn pty_links(rig: &HilMock, robot: &Robot, lossy: bool) -> PairLinks {
    let (lp, fp) = (rig.ports(ArmSide::Leader), rig.ports(ArmSide::Follower));
    let ports = board_ports(
        robot,
        &[ArmSide::Leader, ArmSide::Follower],
        Placement::Ports {
            leader: Some(&lp),
            follower: Some(&fp),
        },
    )
    .expect("ports");
    assert!(ports.iter().all(|p| !p.is_rig()), "every board on a pty");
    let conns = connectors(ports, robot.link.baud, |_, _| {
        Err("no in-process rig in this test".into())
    })
    .expect("connectors");
    let mut options = LinkOptions::lockstep(robot.boards.servo_hz);
    if lossy {
        options.deadline = host::rig::LOSSY_LOCKSTEP_DEADLINE;
    }
    options.missed_cycles_limit = robot.missed_cycles_limit();
    PairLinks::spawn(ArmLayout::of(robot), conns, options)
}

fn bilateral(links: PairLinks, robot: &Robot) -> Bilateral {
    let coupling = Coupling::new(
        links.layout().clone(),
        Chain::from_robot(robot),
        CouplingOptions {
            dt: 1.0 / robot.boards.servo_hz as f32,
            ..CouplingOptions::default()
        },
    );
    Bilateral::new(links, coupling)
}

/// A lockstep `hil-mock` (ideal current loop, `seed`) injecting the link `faults` (a
/// `--faults` spec), and a bilateral pair on its ptys, every board ready.
async fn faulty_pair(robot: &Robot, seed: u64, faults: &str) -> (HilMock, Bilateral) {
    let seed = seed.to_string();
    let rig = HilMock::start(
        TASK,
        &[
            "--lockstep",
            "--ideal-current-loop",
            "--seed",
            seed.as_str(),
            "--faults",
            faults,
        ],
    );
    let mut links = pty_links(&rig, robot, true);
    links
        .wait_ready(Duration::from_secs(10))
        .await
        .expect("ready");
    (rig, bilateral(links, robot))
}

fn open_pty(path: &str) -> tokio_serial::SerialStream {
    tokio_serial::SerialStream::open(&tokio_serial::new(path, robot().link.baud))
        .unwrap_or_else(|e| panic!("open {path}: {e}"))
}

/// Stops the rig as Ctrl-C would and asserts it exited cleanly with its report.
fn stop_rig(rig: &mut HilMock) -> Vec<String> {
    let pid = rig.pid();
    let (clean, output) = rig.stop(Duration::from_secs(10));
    let report: Vec<&String> = output
        .iter()
        .filter(|l| l.contains(" ticks (") || l.contains("faults"))
        .collect();
    println!("hil-mock (pid {pid}) stopped: {report:?}");
    assert!(clean, "hil-mock exits 0 on SIGINT; output:\n{output:#?}");
    assert!(
        output.iter().any(|l| l.contains(" ticks (")),
        "hil-mock printed its run report"
    );
    output
}

/// Runs `hpm ARGS` (stdin closed, so `hpm record` on ports goes from one episode to the
/// next without waiting for Enter); kills it after `limit`. Returns its stdout.
fn hpm(args: &[&str], limit: Duration) -> String {
    let dir = tempfile::tempdir().expect("tempdir");
    let (out_path, err_path) = (dir.path().join("stdout"), dir.path().join("stderr"));
    let mut child = Command::new(env!("CARGO_BIN_EXE_hpm"))
        .current_dir(workspace_root())
        .args(args)
        .env("RUST_LOG", "warn")
        .stdin(Stdio::null())
        .stdout(std::fs::File::create(&out_path).expect("stdout file"))
        .stderr(std::fs::File::create(&err_path).expect("stderr file"))
        .spawn()
        .expect("run hpm");
    let deadline = Instant::now() + limit;
    let status = loop {
        match child.try_wait().expect("wait for hpm") {
            Some(s) => break Some(s),
            None if Instant::now() > deadline => {
                let _ = child.kill();
                let _ = child.wait();
                break None;
            }
            None => std::thread::sleep(Duration::from_millis(50)),
        }
    };
    let stdout = std::fs::read_to_string(&out_path).unwrap_or_default();
    let stderr = std::fs::read_to_string(&err_path).unwrap_or_default();
    match status {
        Some(s) if s.success() => stdout,
        other => panic!(
            "hpm {args:?}: {}\nstdout:\n{stdout}\nstderr:\n{stderr}",
            other.map_or("killed after the time limit".to_string(), |s| s.to_string())
        ),
    }
}

/// Reads telemetry of one board for `time`; returns the modes seen.
async fn modes_for(link: &mut FramedLink<tokio_serial::SerialStream>, time: Duration) -> Vec<Mode> {
    let mut modes = Vec::new();
    let end = tokio::time::Instant::now() + time;
    while let Ok(Ok(f)) = tokio::time::timeout_at(end, link.recv()).await {
        if let ToHost::Telemetry(t) = f.msg {
            modes.push(t.mode);
        }
    }
    modes
}

/// The distinct modes in order of first appearance.
fn distinct(modes: &[Mode]) -> Vec<Mode> {
    let mut d: Vec<Mode> = Vec::new();
    for m in modes {
        if !d.contains(m) {
            d.push(*m);
        }
    }
    d
}

/// Waits for the board's HelloAck on a raw link.
async fn hello_ack(link: &mut FramedLink<tokio_serial::SerialStream>) -> protocol::HelloAck {
    let fut = async {
        loop {
            if let ToHost::HelloAck(a) = link.recv().await.expect("recv").msg {
                return a;
            }
        }
    };
    tokio::time::timeout(Duration::from_secs(2), fut)
        .await
        .expect("HelloAck within 2 s")
}

/// Stands for a board of another build: passes the host's bytes through and re-encodes the
/// board's frames, with a foreign schema hash in its HelloAck.
async fn foreign_build_board(board: tokio_serial::SerialStream, host: tokio::io::DuplexStream) {
    let (mut board_rx, mut board_tx) = tokio::io::split(board);
    let (mut host_rx, mut host_tx) = tokio::io::split(host);
    let down = tokio::io::copy(&mut host_rx, &mut board_tx);
    let up = async {
        let mut decoder: Decoder<ToHost> = Decoder::new();
        let (mut buf, mut out) = ([0u8; 1024], [0u8; MAX_FRAME]);
        loop {
            let n = match board_rx.read(&mut buf).await {
                Ok(0) | Err(_) => return,
                Ok(n) => n,
            };
            let mut frames = Vec::new();
            decoder.feed_slice(&buf[..n], |r| frames.extend(r.ok()));
            for mut f in frames {
                if let ToHost::HelloAck(a) = &mut f.msg {
                    a.schema_hash ^= FOREIGN;
                }
                let Ok(len) = protocol::encode(f.board_id, f.seq, &f.msg, &mut out) else {
                    return;
                };
                if host_tx.write_all(&out[..len]).await.is_err() {
                    return;
                }
            }
        }
    };
    tokio::select! {
        _ = down => {}
        _ = up => {}
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn handshake_and_mismatched_schemas_over_the_binarys_ptys() {
    let _one = one_at_a_time().await;
    let robot = robot();
    let mut rig = HilMock::start(TASK, &["--ideal-current-loop", "--seed", "2"]);
    println!(
        "hil-mock pid {} printed {} ptys",
        rig.pid(),
        rig.boards.len()
    );
    assert_eq!(rig.boards.len(), 2 * robot.boards().len());
    let (id, config) = robot.board_configs()[0].clone();
    let path = rig.pty(ArmSide::Follower, id).to_string();

    // This build's host: accepted.
    let session = BoardSession::connect(open_pty(&path), id, Duration::from_secs(2))
        .await
        .expect("handshake over the pty");
    let info = *session.info();
    println!("follower board {id} on {path}: {info:?}");
    assert_eq!(
        (info.board_id, info.protocol_version, info.schema_hash),
        (id, PROTOCOL_VERSION, SCHEMA_HASH)
    );
    assert_eq!(info.servo_hz, robot.boards.servo_hz);
    drop(session);

    // Another build's host (foreign schema hash in Hello): the board answers with its own
    // identity but refuses to arm.
    let mut link = FramedLink::new(open_pty(&path), id);
    link.send_raw(&[0]).await.expect("delimiter");
    link.send(&ToBoard::Hello(Hello {
        protocol_version: PROTOCOL_VERSION,
        schema_hash: SCHEMA_HASH ^ FOREIGN,
    }))
    .await
    .expect("send Hello");
    assert_eq!(hello_ack(&mut link).await.schema_hash, SCHEMA_HASH);
    link.send(&ToBoard::Stop).await.expect("Stop");
    link.send(&ToBoard::Configure(config.clone()))
        .await
        .expect("Configure");
    link.send(&ToBoard::Arm(ArmMode::PositionHold))
        .await
        .expect("Arm");
    let refused = modes_for(&mut link, Duration::from_millis(300)).await;
    println!(
        "foreign Hello then Arm: {} telemetry frames, modes {:?}",
        refused.len(),
        distinct(&refused)
    );
    assert!(refused.len() > 50, "the board keeps streaming");
    assert!(
        refused.iter().all(|m| *m == Mode::Stopped),
        "a board must not arm for a host of another schema"
    );
    // Control: after a matching Hello the same Arm is obeyed, so the refusal was the schema.
    link.send(&ToBoard::Hello(Hello {
        protocol_version: PROTOCOL_VERSION,
        schema_hash: SCHEMA_HASH,
    }))
    .await
    .expect("send Hello");
    hello_ack(&mut link).await;
    link.send(&ToBoard::Arm(ArmMode::PositionHold))
        .await
        .expect("Arm");
    let armed = modes_for(&mut link, Duration::from_millis(300)).await;
    println!("matching Hello then Arm: modes {:?}", distinct(&armed));
    assert!(
        armed.iter().any(|m| *m != Mode::Stopped),
        "the board arms after a matching Hello"
    );
    link.send(&ToBoard::Stop).await.expect("Stop");
    let after = modes_for(&mut link, Duration::from_millis(200)).await;
    assert_eq!(after.last(), Some(&Mode::Stopped));
    drop(link);

    // A board of another build (foreign schema hash in HelloAck): the host refuses it.
    let (host_end, relay_end) = tokio::io::duplex(4096);
    let relay = tokio::spawn(foreign_build_board(open_pty(&path), relay_end));
    let err = BoardSession::connect(host_end, id, Duration::from_secs(2))
        .await
        .err()
        .expect("the host must refuse a board of another schema");
    println!("refusal: {err}");
    assert!(
        matches!(err, LinkError::SchemaMismatch { board, board_hash, host_hash }
            if board == id && board_hash == SCHEMA_HASH ^ FOREIGN && host_hash == SCHEMA_HASH),
        "{err}"
    );
    assert!(
        err.to_string()
            .contains(&format!("{:#018x}", SCHEMA_HASH ^ FOREIGN)),
        "{err}"
    );
    relay.abort();
    stop_rig(&mut rig);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_killed_rig_process_is_reported_at_once() {
    let _one = one_at_a_time().await;
    let robot = robot();
    let mut rig = HilMock::start(TASK, &["--lockstep", "--ideal-current-loop", "--seed", "6"]);
    let mut links = pty_links(&rig, &robot, false);
    links
        .wait_ready(Duration::from_secs(10))
        .await
        .expect("boards ready");
    let mut pair = bilateral(links, &robot);
    pair.engage(EngageOptions::default())
        .await
        .expect("engaged");
    for _ in 0..200 {
        pair.cycle().await.expect("cycle");
    }
    // SIGKILL mid-episode: the ptys' master ends vanish with the process.
    let killed = Instant::now();
    let status = std::process::Command::new("kill")
        .args(["-9", &rig.pid().to_string()])
        .status()
        .expect("kill");
    assert!(status.success());
    let err = loop {
        if let Err(e) = pair.cycle().await {
            break e;
        }
    };
    let took = killed.elapsed();
    println!(
        "after kill -9 of hil-mock: {err} ({:.0} ms)",
        took.as_secs_f64() * 1e3
    );
    assert!(
        matches!(&err, host::error::HostError::LostWhileArmed { reason, .. } if !reason.contains("no frame")),
        "{err}"
    );
    // Stated bound: seen when the port fails, far inside the backstop of a hung rig.
    assert!(took < host::pair::LOCKSTEP_BACKSTOP / 6, "{took:?}");
    let _ = rig.stop(Duration::from_secs(5));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn teleoperation_over_the_binarys_ptys() {
    let _one = one_at_a_time().await;
    let robot = robot();
    let mut rig = HilMock::start(TASK, &["--lockstep", "--ideal-current-loop", "--seed", "5"]);
    let t0 = Instant::now();
    let mut links = pty_links(&rig, &robot, false);
    links
        .wait_ready(Duration::from_secs(10))
        .await
        .expect("every board handshaken and configured over its pty");
    println!(
        "{} boards ready after {:.2} s",
        links.boards().len(),
        t0.elapsed().as_secs_f64()
    );
    assert!(links.boards().iter().all(|b| b.ready
        && b.info
            .is_some_and(|i| i.board_id == b.board && i.schema_hash == SCHEMA_HASH)));
    let mut pair = bilateral(links, &robot);
    let engage = pair
        .engage(EngageOptions::default())
        .await
        .expect("safe start over ptys");
    assert_eq!(pair.coupling.phase(), Phase::Coupled);
    pair.links.reset_timing();
    let start = pair.links.leader.theta.clone();
    let (mut worst, mut moved) = (0.0f32, 0.0f32);
    let t1 = Instant::now();
    for k in 0..1500 {
        pair.cycle().await.expect("coupled cycle");
        if k >= 300 {
            let (gap, _) = pair
                .coupling
                .largest_gap(&pair.links.leader, &pair.links.follower);
            worst = worst.max(gap);
        }
        for (a, b) in pair.links.leader.theta.iter().zip(&start) {
            moved = moved.max((a - b).abs());
        }
    }
    let c = pair.links.cycle_summary();
    println!(
        "safe start {:.2} s; 1500 coupled cycles in {:.2} s; lateness {}; leader moved up to {moved:.3} rad (need > 0.01); largest |θl − θf| after 0.3 s {worst:.4} rad (bound 0.1)",
        engage.as_secs_f64(),
        t1.elapsed().as_secs_f64(),
        c.lateness
    );
    assert!(moved > 0.01, "the scripted operator moves the leader");
    assert!(worst < 0.1, "the follower tracks the leader");
    assert!(pair
        .links
        .all_in(ArmSide::Follower, Mode::BilateralFollower));
    for (arm, board, s) in pair.links.link_summaries() {
        assert!(s.round_trip.count > 1000, "{arm} {board}: {s:?}");
        assert_eq!(s.host_crc_rejects, 0, "{arm} {board}");
    }
    let first = &pair.links.link_summaries()[0];
    println!(
        "  {} board {}: rtt {}",
        first.0, first.1, first.2.round_trip
    );
    assert!(
        pair.disengage(Duration::from_secs(1)).await,
        "both arms stop"
    );
    pair.links.shutdown().await;
    stop_rig(&mut rig);
}

/// One episode of `frames` frames through the library against a fresh lockstep rig,
/// appended to `dir`; `faults`: a `hil-mock --faults` spec (its cycles with a dropped frame
/// are closed by the lossy deadline). Returns the frames pushed and the episode's report.
async fn record_through_library(
    dir: &Path,
    robot: &Robot,
    seed: u64,
    frames: usize,
    faults: Option<&str>,
) -> (Recorded, host::record::EpisodeReport) {
    let seed = seed.to_string();
    let mut args = vec!["--lockstep", "--ideal-current-loop", "--seed", &seed];
    if let Some(spec) = faults {
        args.extend(["--faults", spec]);
    }
    let mut rig = HilMock::start(TASK, &args);
    let mut links = pty_links(&rig, robot, faults.is_some());
    links
        .wait_ready(Duration::from_secs(10))
        .await
        .expect("ready");
    let mut pair = bilateral(links, robot);
    let layout = ArmLayout::of(robot);
    let spec = host::record::spec_for(robot, &layout.names);
    let task = host::task::TaskInfo::load(workspace_root().join(TASK)).expect("task");
    let mut writer = dataset::DatasetWriter::create_or_open(dir, &spec).expect("reopen dataset");
    let mut pushed = Recorded::default();
    let report = host::record::record_episode(
        &mut pair,
        &mut writer,
        &task.name,
        frames,
        EngageOptions::default(),
        |_, t| {
            pushed.push(t);
            None
        },
        || None,
        host::record::unlabelled,
    )
    .await
    .expect("episode over ptys");
    println!(
        "library episode {}: {} frames ({} held), safe start {:.2} s",
        report.index.expect("kept"),
        report.ticks,
        report.held_frames,
        report.engage_s
    );
    pair.links.shutdown().await;
    stop_rig(&mut rig);
    (pushed, report)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn hpm_teleop_and_record_over_the_binarys_ptys() {
    let _one = one_at_a_time().await;
    let robot = robot();
    let layout = ArmLayout::of(&robot);
    let task = host::task::TaskInfo::load(workspace_root().join(TASK)).expect("task");
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("demos");
    let out_s = out.to_string_lossy().into_owned();
    let robot_s = robot_path().to_string_lossy().into_owned();
    let task_s = workspace_root().join(TASK).to_string_lossy().into_owned();
    let t0 = Instant::now();
    {
        // Lockstep: hpm treats the ptys as boards; the rig's virtual time waits for it, so a
        // loaded machine cannot trip the boards' 100 ms watchdog (real time is exercised by
        // the handshake test).
        let mut rig = HilMock::start(TASK, &["--lockstep", "--ideal-current-loop", "--seed", "9"]);
        let lp = rig.ports(ArmSide::Leader).join(",");
        let fp = rig.ports(ArmSide::Follower).join(",");
        let ports = [
            "--robot",
            robot_s.as_str(),
            "--task",
            task_s.as_str(),
            "--leader-ports",
            lp.as_str(),
            "--follower-ports",
            fp.as_str(),
        ];
        let mut args = vec!["teleop"];
        args.extend(ports);
        args.extend(["--duration", "1", "--lockstep"]);
        let text = hpm(&args, Duration::from_secs(120));
        println!("hpm teleop:\n{}", text.trim());
        assert!(
            text.contains("both arms stopped"),
            "teleop ends with both arms stopped"
        );

        stop_rig(&mut rig);
    }
    {
        // A fresh rig for the recording (one task run per rig, as the in-process rig).
        let mut rig = HilMock::start(
            TASK,
            &["--lockstep", "--ideal-current-loop", "--seed", "10"],
        );
        let lp = rig.ports(ArmSide::Leader).join(",");
        let fp = rig.ports(ArmSide::Follower).join(",");
        let ports = [
            "--robot",
            robot_s.as_str(),
            "--task",
            task_s.as_str(),
            "--leader-ports",
            lp.as_str(),
            "--follower-ports",
            fp.as_str(),
        ];
        let mut args = vec!["record"];
        args.extend(ports);
        args.extend([
            "--episodes",
            "2",
            "--duration",
            "1",
            "--out",
            out_s.as_str(),
            "--lockstep",
        ]);
        let text = hpm(&args, Duration::from_secs(180));
        println!("hpm record:\n{}", text.trim());
        for e in 0..2 {
            assert!(
                text.contains(&format!("episode {e} committed: 1000 frames at 1000 fps")),
                "episode {e} committed"
            );
        }
        stop_rig(&mut rig);
    }
    println!("hpm teleop + record: {:.1} s", t0.elapsed().as_secs_f64());

    // The binary's two episodes: the dataset crate and the raw Parquet columns agree.
    let ds = dataset::Dataset::open(&out).expect("open the recorded dataset");
    assert_eq!(ds.episodes().len(), 2);
    assert_eq!(ds.spec().joint_names, layout.names);
    for e in 0..2 {
        let ep = ds.load(e).expect("load");
        assert_eq!(ep.meta.task, task.name);
        assert_columns_are(
            &lerobot::columns(&ds.data_path(e)),
            &ep,
            &format!("episode {e}"),
        );
        let range = leader_range(&ep, layout.joints());
        println!("hpm record episode {e}: leader joint range up to {range:.3} rad");
        if e == 0 {
            assert!(range > 0.01, "the operator moved the leader in episode 0");
        }
    }

    // Recording again appends; a library episode reads back to exactly what was pushed.
    let (pushed, _) = record_through_library(&out, &robot, 21, 600, None).await;
    let ds = dataset::Dataset::open(&out).expect("reopen");
    assert_eq!(ds.episodes().len(), 3);
    let ep = ds.load(2).expect("load episode 2");
    assert_episode_is(&ep, &pushed, "episode 2");
    assert_columns_are(&lerobot::columns(&ds.data_path(2)), &ep, "episode 2");

    lerobot::check(
        &out,
        &Expected {
            robot: &robot.name,
            joints: &layout.names,
            fps: u64::from(robot.boards.servo_hz),
            lengths: &[1000, 1000, 600],
            tasks: &[&task.name, &task.name, &task.name],
        },
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn board_reset_injected_by_the_binary_is_recovered_without_motion() {
    let _one = one_at_a_time().await;
    let robot = robot();
    // Follower board 3 resets 0.5 s into the episode (episode time starts when all are armed).
    let (mut rig, mut pair) = faulty_pair(&robot, 3, "reset=follower:3@0.5s").await;
    common::reset::expect_reset_recovered(&mut pair, ArmSide::Follower, 3).await;
    pair.links.shutdown().await;
    let output = stop_rig(&mut rig);
    assert!(
        output
            .iter()
            .any(|l| l.contains("follower board 3 faults") && l.contains("resets: 1")),
        "hil-mock reports the reset it injected: {output:#?}"
    );
}

/// Follower board 3's line is dead for 0.3 s (a pty stays open and silent: no end of file,
/// no error): the pair stops both arms in the cycle the board missed its
/// `missed_cycles_limit`-th servo cycle. Its Stop never reached it (the line was dead), so
/// its watchdog latched Timeout; when it talks again the host Stops it, without a reconnect.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_dead_line_stops_both_arms_within_the_missed_cycles_limit() {
    let _one = one_at_a_time().await;
    let robot = robot();
    let k = robot.missed_cycles_limit();
    let (mut rig, mut pair) = faulty_pair(&robot, 8, "loss=follower:3@1s+0.3s").await;
    let t = common::silence::expect_stop_after_missed_cycles(&mut pair, ArmSide::Follower, 3).await;
    let ms = |c: u32| f64::from(c) * 1e3 / f64::from(robot.boards.servo_hz);
    println!(
        "over ptys (lockstep): limit {k} cycles; stopped {} cycles after the last one the board was in, {} ticks after \
         its last frame ({:.0} ms of rig time); every other board Stopped {} ticks after it \
         ({:.0} ms)",
        t.missed,
        t.detected,
        ms(t.detected),
        t.stopped,
        ms(t.stopped)
    );
    t.assert_within(k);
    let is_3 = |s: &&host::pair::BoardStatus| s.arm == ArmSide::Follower && s.board == 3;
    let mut modes = Vec::new();
    let back = pair
        .links
        .wait_until(Duration::from_secs(20), |l| {
            let m = l.boards().iter().find(is_3).and_then(|s| s.mode());
            if modes.last() != Some(&m) {
                modes.push(m);
            }
            l.boards().iter().all(|s| s.mode() == Some(Mode::Stopped))
        })
        .await
        .expect("links");
    println!("follower board 3 after the outage: {modes:?}");
    assert!(back, "every board Stopped after the outage: {modes:?}");
    let board3 = pair.links.boards().iter().find(is_3).expect("board 3");
    assert_eq!(board3.losses, 0, "stopped by the host, not by a reconnect");
    pair.links.shutdown().await;
    stop_rig(&mut rig);
}

/// Outages of the episode clock's board (follower board 1; over a pty a `loss` is silence,
/// the port stays open): every row sits at `frame_index / fps`, and each frame whose
/// telemetry was lost is a row holding the values last recorded, counted in `held_frames`.
/// An outside reader (pyarrow) checks the folder.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn telemetry_outages_keep_frames_at_their_time() {
    let _one = one_at_a_time().await;
    let robot = robot();
    let fps = f64::from(robot.boards.servo_hz);
    let layout = ArmLayout::of(&robot);
    // 5 ms outages (5 frames at 1 kHz) every 0.25 s from 1.5 s of episode time, after the
    // safe start; the 2000 frames (2 s) recorded span at least two of them.
    let outages: Vec<String> = (6..16)
        .map(|i| format!("loss=follower:1@{}ms+5ms", 250 * i))
        .collect();
    let dir = tempfile::tempdir().expect("tempdir");
    let frames = 2000;
    let (pushed, report) =
        record_through_library(dir.path(), &robot, 23, frames, Some(&outages.join(","))).await;
    assert_eq!(report.ticks, frames);
    // The safe start takes about 0.5 s of rig time (its coupling ramp), well before the first
    // outage at 1.5 s; `engage_s` is wall time, which a loaded machine stretches, so it is
    // printed, not judged: an outage inside the safe start would show as too few held frames.
    println!("safe start {:.2} s of wall time", report.engage_s);
    // Each outage of 5 ticks loses the 5 (or, at its edges, 6) frames due in it.
    assert!(
        (5 * 2..=6 * 10).contains(&report.held_frames),
        "{} frames held for 2-10 outages of 5-6 frames",
        report.held_frames
    );
    let ds = dataset::Dataset::open(dir.path()).expect("open");
    assert_eq!(ds.spec().fps, fps);
    let ep = ds.load(0).expect("load");
    assert_eq!(ep.timestamps.len(), frames);
    for (k, t) in ep.timestamps.iter().enumerate() {
        assert_eq!(*t, f64::from((k as f64 / fps) as f32), "row {k} at k / fps");
    }
    assert_eq!(
        pushed.follower, ep.follower,
        "the rows pushed, held ones too, were stored"
    );
    // A held row repeats the row before it exactly; a fresh one never does (sensor noise).
    let w = 3 * layout.joints();
    let repeated = (1..frames)
        .filter(|&k| {
            ep.follower[k * w..(k + 1) * w] == ep.follower[(k - 1) * w..k * w]
                && ep.leader[k * w..(k + 1) * w] == ep.leader[(k - 1) * w..k * w]
        })
        .count();
    assert_eq!(
        repeated, report.held_frames,
        "held rows are the lost frames"
    );
    common::outside_reader::check(dir.path(), &["--fps", "1000", "--episodes", "1"]);
}

/// The board lines of `hpm status`'s table: (arm, board id, mode column).
fn status_modes(table: &str) -> Vec<(String, u8, String)> {
    table
        .lines()
        .filter_map(|l| {
            let mut cols = l.split_whitespace();
            let arm = cols.next()?;
            if arm != "leader" && arm != "follower" {
                return None;
            }
            let id = cols.next()?.parse().ok()?;
            let mode = cols.nth(2)?.to_string();
            Some((arm.to_string(), id, mode))
        })
        .collect()
}

/// `hpm teleop` killed with SIGKILL while coupled leaves every board in Timeout (the
/// boards' watchdog), and `hpm status` afterwards shows exactly that and changes nothing: a
/// second `hpm status` still finds every board in Timeout. A session that controls the
/// boards then finds them in Timeout, says so, Stops them and can arm them.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_killed_teleop_leaves_timeout_and_status_shows_it_unchanged() {
    let _one = one_at_a_time().await;
    let robot = robot();
    // `--host-timeout 2`: the lockstep rig gives up waiting for a dead host after 2 s of
    // wall time (its default is a 30 s backstop), then runs on.
    let mut rig = HilMock::start(
        TASK,
        &[
            "--lockstep",
            "--ideal-current-loop",
            "--seed",
            "13",
            "--host-timeout",
            "2",
        ],
    );
    let (lp, fp) = (
        rig.ports(ArmSide::Leader).join(","),
        rig.ports(ArmSide::Follower).join(","),
    );
    let robot_s = robot_path().to_string_lossy().into_owned();
    let ports = [
        "--robot",
        robot_s.as_str(),
        "--leader-ports",
        lp.as_str(),
        "--follower-ports",
        fp.as_str(),
        "--lockstep",
    ];
    let dir = tempfile::tempdir().expect("tempdir");
    let err_path = dir.path().join("teleop.stderr");
    let mut teleop = Command::new(env!("CARGO_BIN_EXE_hpm"))
        .current_dir(workspace_root())
        .arg("teleop")
        .args(ports)
        .args(["--duration", "600"])
        .env("RUST_LOG", "info")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&err_path).expect("stderr file"))
        .spawn()
        .expect("run hpm teleop");
    let deadline = Instant::now() + Duration::from_secs(120);
    loop {
        let log = std::fs::read_to_string(&err_path).unwrap_or_default();
        if log.contains("coupled after") {
            break;
        }
        let exited = teleop.try_wait().expect("wait for hpm");
        assert!(
            exited.is_none() && Instant::now() < deadline,
            "hpm teleop did not couple (exit {exited:?}):\n{log}"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    std::thread::sleep(Duration::from_millis(500));
    // SIGKILL: the host sends nothing more, not even Stop.
    teleop.kill().expect("kill -9 hpm teleop");
    let _ = teleop.wait();
    // The rig gives up on the dead host after 2 s, then runs on: the boards' 100 ms
    // watchdog expires in its virtual time.
    std::thread::sleep(Duration::from_secs(3));

    let mut status_args = vec!["status"];
    status_args.extend(ports);
    for pass in ["first", "second"] {
        let text = hpm(&status_args, Duration::from_secs(120));
        println!("hpm status ({pass}):\n{}", text.trim());
        let modes = status_modes(&text);
        assert_eq!(modes.len(), robot.boards().len() * 2, "a line per board");
        for (arm, id, mode) in &modes {
            assert_eq!(mode, "Timeout", "{arm} board {id} ({pass} status)");
        }
        let left: Vec<&str> = text
            .lines()
            .filter(|l| l.contains(", left as found;"))
            .collect();
        assert_eq!(
            left.len(),
            modes.len(),
            "status says it left every board as found"
        );
        assert!(
            left.iter().all(|l| l.contains("found in Timeout")),
            "{left:?}"
        );
    }

    // A session that controls the boards reports what it found, then Stops them.
    let mut links = pty_links(&rig, &robot, false);
    links
        .wait_ready(Duration::from_secs(10))
        .await
        .expect("ready");
    for s in links.boards() {
        assert_eq!(
            s.found.map(|f| f.mode),
            Some(Mode::Timeout),
            "{} board {} found as the dead host left it",
            s.arm,
            s.board
        );
        assert!(!s.left_as_found, "a controlling session Stops it");
    }
    let mut pair = bilateral(links, &robot);
    pair.engage(EngageOptions::default())
        .await
        .expect("a new session arms boards found in Timeout");
    assert!(
        pair.disengage(Duration::from_secs(2)).await,
        "both arms stop"
    );
    pair.links.shutdown().await;
    stop_rig(&mut rig);
}

/// `hpm ports` on the rig's ptys and a port that does not exist: every board answers the
/// broadcast Hello with its own id and is compatible; the missing port is named as such.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn hpm_ports_names_the_board_on_every_pty() {
    let _one = one_at_a_time().await;
    let mut rig = HilMock::start(TASK, &["--ideal-current-loop", "--seed", "5"]);
    let missing = "/dev/hpm-no-such-port";
    let mut args = vec!["ports".to_string()];
    for arm in [ArmSide::Leader, ArmSide::Follower] {
        args.extend(rig.ports(arm));
    }
    args.push(missing.into());
    let refs: Vec<&str> = args.iter().map(String::as_str).collect();
    let text = hpm(&refs, Duration::from_secs(60));
    println!("hpm ports:\n{}", text.trim());
    for arm in [ArmSide::Leader, ArmSide::Follower] {
        for (k, port) in rig.ports(arm).iter().enumerate() {
            let line = text
                .lines()
                .find(|l| l.starts_with(&format!("{port}:")))
                .unwrap_or_else(|| panic!("a line for {port}:\n{text}"));
            assert!(
                line.contains(&format!(": board {},", k + 1))
                    && line.contains("compatible with this host")
                    && !line.contains("NOT compatible"),
                "{arm} board {}: {line}",
                k + 1
            );
        }
    }
    assert!(
        text.lines()
            .any(|l| l.starts_with(&format!("{missing}: cannot open"))),
        "{text}"
    );
    stop_rig(&mut rig);
}
