//! The Foxglove live view, seen by a WebSocket client speaking the Foxglove protocol:
//! serverInfo and advertise arrive, a subscription brings binary message-data frames whose
//! JSON holds exactly the published follower angles; the server listens on loopback only;
//! publishing is rate-limited, never waits, and counts what it drops.
#![cfg(feature = "foxglove")]

#[cfg(feature = "rig")]
mod common;

#[cfg(feature = "rig")]
use common::rig_pair::rig_pair;
use futures_util::{SinkExt, StreamExt};
use host::live::{
    LiveFrame, LiveOptions, LiveView, COMMAND_TOPIC, FOLLOWER_TOPIC, LEADER_TOPIC, STATUS_TOPIC,
};
use host::state::ArmState;
use protocol::JointCommand;
use serde::Deserialize;
use std::collections::HashMap;
use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::time::timeout;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;
use tokio_tungstenite::tungstenite::http::HeaderValue;
use tokio_tungstenite::tungstenite::Message;

/// The subprotocol the SDK's server speaks (the ws-protocol's v1 messages with inline schemas;
/// the SDK no longer accepts the older `foxglove.websocket.v1` name).
const SUBPROTOCOL: &str = "foxglove.sdk.v1";

const TOPICS: [&str; 4] = [LEADER_TOPIC, FOLLOWER_TOPIC, COMMAND_TOPIC, STATUS_TOPIC];

const NAMES: [&str; 3] = ["joint1", "joint2", "joint4"];

fn names() -> Vec<String> {
    NAMES.iter().map(|s| s.to_string()).collect()
}

/// Frame `k`: every value distinct per tick and joint, so a decoded message names its tick.
fn frame(k: usize) -> LiveFrame {
    let arm = |base: f32| ArmState {
        theta: (0..3)
            .map(|j| base + 0.001 * k as f32 + 0.1 * j as f32)
            .collect(),
        omega: (0..3).map(|j| -(j as f32) - 0.5 * k as f32).collect(),
        tau: (0..3).map(|j| 0.25 * j as f32 + k as f32).collect(),
    };
    let follower = arm(0.3);
    LiveFrame {
        time_s: k as f64 * 1e-3,
        leader: arm(-0.7),
        follower_command: follower
            .theta
            .iter()
            .map(|&t| JointCommand {
                position: t + 0.01,
                ..Default::default()
            })
            .collect(),
        follower,
        status: None,
    }
}

#[derive(Deserialize)]
struct JointMsg {
    name: String,
    theta: f32,
    omega: f32,
    tau: f32,
}

#[derive(Deserialize)]
struct StateMsg {
    time_s: f64,
    joints: Vec<JointMsg>,
}

/// Default options on port 0 (any free port).
fn loopback_options() -> LiveOptions {
    let mut o = LiveOptions::default();
    o.addr.set_port(0);
    o
}

type Ws =
    tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

/// Connects as a Foxglove client: handshake with the subprotocol, `serverInfo` (name `hpm`),
/// then `advertise` until every topic of the view is known; returns the channel ids by topic.
async fn connect(addr: SocketAddr) -> (Ws, HashMap<String, u64>) {
    let mut request = format!("ws://{addr}")
        .into_client_request()
        .expect("request");
    request.headers_mut().insert(
        "sec-websocket-protocol",
        HeaderValue::from_static(SUBPROTOCOL),
    );
    let (mut ws, response) = timeout(
        Duration::from_secs(5),
        tokio_tungstenite::connect_async(request),
    )
    .await
    .expect("connect in time")
    .expect("websocket handshake");
    assert_eq!(
        response
            .headers()
            .get("sec-websocket-protocol")
            .and_then(|v| v.to_str().ok()),
        Some(SUBPROTOCOL)
    );
    let mut server_info = None;
    let mut channels = HashMap::new();
    let deadline = Instant::now() + Duration::from_secs(5);
    while channels.len() < TOPICS.len() {
        let left = deadline.saturating_duration_since(Instant::now());
        let msg = timeout(left, ws.next())
            .await
            .expect("serverInfo and advertise in time")
            .expect("stream open")
            .expect("websocket message");
        let Message::Text(text) = msg else { continue };
        let v: serde_json::Value = serde_json::from_str(&text).expect("JSON control message");
        match v["op"].as_str() {
            Some("serverInfo") => server_info = Some(v["name"].as_str().unwrap_or("").to_owned()),
            Some("advertise") => {
                assert!(server_info.is_some(), "serverInfo comes before advertise");
                for c in v["channels"].as_array().expect("channels") {
                    assert_eq!(c["encoding"], "json");
                    assert_eq!(c["schemaEncoding"], "jsonschema");
                    let topic = c["topic"].as_str().expect("topic");
                    let schema: serde_json::Value =
                        serde_json::from_str(c["schema"].as_str().expect("inline schema"))
                            .expect("the schema is JSON");
                    assert_eq!(schema["title"], c["schemaName"]);
                    if topic == FOLLOWER_TOPIC || topic == LEADER_TOPIC {
                        assert_eq!(c["schemaName"], "hpm.ArmState");
                    }
                    if TOPICS.contains(&topic) {
                        channels.insert(topic.to_owned(), c["id"].as_u64().expect("id"));
                    }
                }
            }
            _ => {}
        }
    }
    assert_eq!(server_info.as_deref(), Some("hpm"));
    (ws, channels)
}

/// A message-data frame: opcode 1, subscription id (u32 LE), log time (u64 LE, ns), payload.
fn message_data(data: &[u8]) -> (u32, u64, &[u8]) {
    assert!(
        data.len() > 13,
        "message data too short: {} bytes",
        data.len()
    );
    assert_eq!(data[0], 1, "message-data opcode");
    let sub = u32::from_le_bytes(data[1..5].try_into().expect("4 bytes"));
    let log_time = u64::from_le_bytes(data[5..13].try_into().expect("8 bytes"));
    (sub, log_time, &data[13..])
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_foxglove_client_receives_the_published_follower_state() {
    assert_eq!(
        LiveOptions::default().addr.ip(),
        IpAddr::V4(Ipv4Addr::LOCALHOST),
        "the default address is loopback"
    );
    let mut live = LiveView::start(loopback_options(), names())
        .await
        .expect("live view starts");
    let addr = live.local_addr();
    assert_eq!(addr.ip(), IpAddr::V4(Ipv4Addr::LOCALHOST));
    assert_ne!(addr.port(), 0, "the free port is resolved");
    // Bound to 127.0.0.1, not to every interface: another loopback address is refused.
    let other = SocketAddr::new(IpAddr::V4(Ipv4Addr::new(127, 0, 0, 2)), addr.port());
    let refused = tokio::net::TcpStream::connect(other).await;
    assert!(
        refused.is_err(),
        "{other} must be refused when the view is bound to {addr}"
    );

    let (mut ws, channels) = connect(addr).await;
    let follower_id = channels[FOLLOWER_TOPIC];
    let subscribe = serde_json::json!({
        "op": "subscribe",
        "subscriptions": [{"id": 7, "channelId": follower_id}],
    });
    ws.send(Message::Text(subscribe.to_string().into()))
        .await
        .expect("subscribe sent");

    // The subscription takes effect asynchronously: keep publishing (at servo pace, the view
    // decimates) until a message-data frame arrives.
    let received = Arc::new(AtomicBool::new(false));
    let done = received.clone();
    let publisher = tokio::spawn(async move {
        let mut k = 0usize;
        let start = Instant::now();
        while !done.load(Ordering::Relaxed) && start.elapsed() < Duration::from_secs(5) {
            live.offer(|| frame(k));
            k += 1;
            tokio::time::sleep(Duration::from_millis(1)).await;
        }
        (live, k)
    });
    let data = loop {
        let msg = timeout(Duration::from_secs(5), ws.next())
            .await
            .expect("a message-data frame in time")
            .expect("stream open")
            .expect("websocket message");
        if let Message::Binary(b) = msg {
            received.store(true, Ordering::Relaxed);
            break b;
        }
    };
    let (sub, log_time, payload) = message_data(&data);
    assert_eq!(sub, 7, "our subscription id");
    assert!(log_time > 0, "log time set");
    let msg: StateMsg = serde_json::from_slice(payload).expect("follower state JSON");
    let k = (msg.time_s * 1e3).round() as usize;
    let sent = frame(k);
    assert_eq!(msg.time_s, sent.time_s);
    assert_eq!(msg.joints.len(), 3);
    for (j, joint) in msg.joints.iter().enumerate() {
        assert_eq!(joint.name, NAMES[j]);
        assert_eq!(
            joint.theta, sent.follower.theta[j],
            "θ of joint {j}, tick {k}"
        );
        assert_eq!(joint.omega, sent.follower.omega[j]);
        assert_eq!(joint.tau, sent.follower.tau[j]);
    }
    println!(
        "live view: follower state of tick {k} received (θ = {:?} rad)",
        msg.joints.iter().map(|j| j.theta).collect::<Vec<_>>()
    );
    let (live, offered) = publisher.await.expect("publisher");
    let counts = live.close().await;
    assert_eq!(counts.offered, offered as u64);
    assert!(counts.published >= 1, "{counts:?}");
    assert_eq!(
        counts.dropped, 0,
        "a 1 kHz offer rate never fills the queue"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn publishing_is_rate_limited_never_waits_and_counts_drops() {
    // Rate limit: ticks offered as fast as possible for 250 ms, at most 100 per second pass.
    let mut live = LiveView::start(loopback_options(), names())
        .await
        .expect("live view starts");
    let frames: Vec<LiveFrame> = (0..16).map(frame).collect();
    let start = Instant::now();
    let mut worst = Duration::ZERO;
    let mut queued = 0u64;
    let mut n = 0usize;
    while start.elapsed() < Duration::from_millis(250) {
        let t = Instant::now();
        queued += u64::from(live.offer(|| frames[n % frames.len()].clone()));
        worst = worst.max(t.elapsed());
        n += 1;
    }
    let wall = start.elapsed();
    let bound = (wall.as_secs_f64() * 100.0).floor() as u64 + 1;
    println!(
        "publish cost per servo tick: mean {:.0} ns, worst {:.1} µs over {n} ticks \
         ({queued} frames queued in {:.1} ms, bound ≤ {bound} at 100 Hz)",
        wall.as_nanos() as f64 / n as f64,
        worst.as_secs_f64() * 1e6,
        wall.as_secs_f64() * 1e3
    );
    assert!(
        queued >= 2 && queued <= bound,
        "{queued} frames, bound {bound}"
    );
    let counts = live.close().await;
    assert_eq!(counts.offered, n as u64);
    assert_eq!(counts.queued, queued);

    // Every tick due (no rate limit) and a one-frame queue: the servo side never waits,
    // what does not fit is dropped and counted, nothing is lost from the books.
    let options = LiveOptions {
        max_rate_hz: 0.0,
        queue: 1,
        ..loopback_options()
    };
    let mut live = LiveView::start(options, names())
        .await
        .expect("live view starts");
    let n = 20_000;
    let start = Instant::now();
    for i in 0..n {
        live.offer(|| frames[i % frames.len()].clone());
    }
    let wall = start.elapsed();
    let counts = live.close().await;
    println!(
        "unlimited rate, queue 1: {n} ticks in {:.1} ms ({:.0} ns per tick with a frame \
         built and try_send), {} queued, {} dropped",
        wall.as_secs_f64() * 1e3,
        wall.as_nanos() as f64 / n as f64,
        counts.queued,
        counts.dropped
    );
    assert_eq!(counts.queued + counts.dropped, n as u64);
    assert!(
        counts.dropped > 0,
        "a one-frame queue must overflow: {counts:?}"
    );
}

/// The teleoperation hook on the emulated rig (lockstep, seeded): after every coupled cycle
/// `publish_pair`; a subscribed client gets follower states equal to the pair's at those
/// ticks and a status with every board in its bilateral mode, no fault, α = 1.
#[cfg(feature = "rig")]
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_teleoperation_hook_publishes_the_pair_and_its_status() {
    use host::bilateral::EngageOptions;

    let (_rig, mut pair, _robot) = rig_pair(11).await;
    let layout = pair.links.layout().clone();
    let boards = pair.links.boards().len();
    let names = layout.names.clone();

    let mut live = LiveView::start(loopback_options(), names.clone())
        .await
        .expect("live view starts");
    let (mut ws, channels) = connect(live.local_addr()).await;
    let subscribe = serde_json::json!({
        "op": "subscribe",
        "subscriptions": [
            {"id": 1, "channelId": channels[FOLLOWER_TOPIC]},
            {"id": 2, "channelId": channels[STATUS_TOPIC]},
        ],
    });
    ws.send(Message::Text(subscribe.to_string().into()))
        .await
        .expect("subscribe sent");
    let reader = tokio::spawn(async move {
        let mut got = Vec::new();
        while let Ok(Some(Ok(msg))) = timeout(Duration::from_secs(20), ws.next()).await {
            if let Message::Binary(b) = msg {
                let (sub, _, payload) = message_data(&b);
                got.push((sub, payload.to_vec()));
            }
        }
        got
    });

    pair.engage(EngageOptions::default())
        .await
        .expect("safe start");
    let mut sent: HashMap<u64, Vec<f32>> = HashMap::new();
    let (mut cost, mut worst, mut servo) = (Duration::ZERO, Duration::ZERO, Duration::ZERO);
    let ticks = 1500u64;
    for k in 1..=ticks {
        let t = Instant::now();
        pair.cycle().await.expect("coupled cycle");
        servo += t.elapsed();
        let t = Instant::now();
        let queued = live.publish_pair(&pair, k as f64 * 1e-3);
        let dt = t.elapsed();
        cost += dt;
        worst = worst.max(dt);
        if queued {
            sent.insert(k, pair.links.follower.theta.clone());
        }
    }
    pair.disengage(Duration::from_secs(1)).await;
    pair.links.shutdown().await;
    let counts = live.close().await;
    let got = reader.await.expect("reader");
    println!(
        "rig hook: {ticks} coupled ticks, publish_pair mean {:.2} µs, worst {:.1} µs per tick \
         (servo cycle mean {:.0} µs); {counts:?}",
        cost.as_secs_f64() * 1e6 / ticks as f64,
        worst.as_secs_f64() * 1e6,
        servo.as_secs_f64() * 1e6 / ticks as f64
    );
    assert_eq!(counts.dropped, 0, "{counts:?}");

    let mut states = 0;
    let mut statuses = 0;
    for (sub, payload) in &got {
        let v: serde_json::Value = serde_json::from_slice(payload).expect("JSON");
        let k = (v["time_s"].as_f64().expect("time_s") * 1e3).round() as u64;
        match sub {
            1 => {
                let msg: StateMsg = serde_json::from_slice(payload).expect("follower state");
                let theta = &sent[&k];
                assert_eq!(msg.joints.len(), theta.len());
                for (j, joint) in msg.joints.iter().enumerate() {
                    assert_eq!(joint.name, names[j]);
                    assert_eq!(joint.theta, theta[j], "θ of {} at tick {k}", names[j]);
                }
                states += 1;
            }
            2 => {
                assert_eq!(v["phase"], "coupled", "tick {k}: {v}");
                assert_eq!(v["alpha"], 1.0);
                let b = v["boards"].as_array().expect("boards");
                assert_eq!(b.len(), boards);
                for board in b {
                    let want = match board["arm"].as_str() {
                        Some("leader") => "BilateralLeader",
                        Some("follower") => "BilateralFollower",
                        other => panic!("arm {other:?}"),
                    };
                    assert_eq!(board["mode"], want, "{board}");
                    assert!(board["fault"].is_null(), "{board}");
                    assert_eq!(board["ready"], true);
                }
                statuses += 1;
            }
            other => panic!("subscription {other}"),
        }
    }
    println!(
        "client received {states} follower states and {statuses} status messages of {} frames queued",
        counts.queued
    );
    assert!(
        states >= 1 && statuses >= 1,
        "{states} states, {statuses} statuses"
    );
}

/// The safe start made visible: with [`LiveView::engage_hook`] passed to
/// `Bilateral::engage_observed` on the emulated rig (lockstep, seeded), a subscribed client
/// sees the status go `align` (α = 0) → `ramp` (0 < α < 1, α never falling) → `coupled`
/// (α = 1, after the safe start), never backwards.
#[cfg(feature = "rig")]
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_safe_start_is_visible_in_the_live_view() {
    use host::bilateral::EngageOptions;

    let (_rig, mut pair, robot) = rig_pair(12).await;
    let layout = pair.links.layout().clone();
    let names = layout.names.clone();

    let mut live = LiveView::start(loopback_options(), names)
        .await
        .expect("live view starts");
    let (mut ws, channels) = connect(live.local_addr()).await;
    let subscribe = serde_json::json!({
        "op": "subscribe",
        "subscriptions": [{"id": 7, "channelId": channels[STATUS_TOPIC]}],
    });
    ws.send(Message::Text(subscribe.to_string().into()))
        .await
        .expect("subscribe sent");
    // The server takes the subscription in its own time, and the safe start's first (align)
    // cycles take a millisecond: wait until a status sent now reaches the client.
    let mut subscribed = false;
    for _ in 0..100 {
        live.send_status(&pair, 0.0);
        if let Ok(Some(Ok(Message::Binary(_)))) =
            timeout(Duration::from_millis(50), ws.next()).await
        {
            subscribed = true;
            break;
        }
    }
    assert!(subscribed, "the status subscription never delivered");
    // Statuses sent while waiting that arrive late are not part of the safe start.
    while let Ok(Some(Ok(_))) = timeout(Duration::from_millis(100), ws.next()).await {}
    let reader = tokio::spawn(async move {
        let mut got = Vec::new();
        while let Ok(Some(Ok(msg))) = timeout(Duration::from_secs(20), ws.next()).await {
            if let Message::Binary(b) = msg {
                let (_, _, payload) = message_data(&b);
                let v: serde_json::Value = serde_json::from_slice(payload).expect("JSON");
                got.push((
                    v["phase"].as_str().unwrap_or("?").to_string(),
                    v["alpha"].as_f64(),
                ));
            }
        }
        got
    });

    let period = 1.0 / f64::from(robot.boards.servo_hz);
    let took = pair
        .engage_observed(EngageOptions::default(), live.engage_hook(0.0, period))
        .await
        .expect("safe start");
    live.send_status(&pair, took.as_secs_f64());
    pair.disengage(Duration::from_secs(1)).await;
    pair.links.shutdown().await;
    let counts = live.close().await;
    let got = reader.await.expect("reader");
    let count = |p: &str| got.iter().filter(|(q, _)| q == p).count();
    println!(
        "safe start {:.2} s wall: client saw {} statuses ({} align, {} ramp, {} coupled); {counts:?}",
        took.as_secs_f64(),
        got.len(),
        count("align"),
        count("ramp"),
        count("coupled")
    );
    assert_eq!(counts.dropped, 0, "{counts:?}");
    let rank = |p: &str| match p {
        "align" => 0,
        "ramp" => 1,
        "coupled" => 2,
        other => panic!("phase {other:?}"),
    };
    let (mut last_rank, mut last_alpha) = (0, 0.0f64);
    for (phase, alpha) in &got {
        let alpha = alpha.expect("alpha is a number");
        let r = rank(phase);
        assert!(r >= last_rank, "phase went back to {phase}: {got:?}");
        match phase.as_str() {
            "align" => assert_eq!(alpha, 0.0),
            "ramp" => assert!((0.0..1.0).contains(&alpha), "ramp α {alpha}"),
            _ => assert_eq!(alpha, 1.0),
        }
        assert!(alpha >= last_alpha, "α fell from {last_alpha} to {alpha}");
        (last_rank, last_alpha) = (r, alpha);
    }
    assert!(count("align") >= 1, "the alignment is shown");
    assert!(count("ramp") >= 1, "the gain ramp is shown");
    assert_eq!(got.last().map(|g| g.0.as_str()), Some("coupled"));
}
