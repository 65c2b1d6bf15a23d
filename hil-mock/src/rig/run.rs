//! The rig loop: takes the host's bytes, applies the link faults, steps the core one servo
//! tick, sends the boards' bytes back, and paces itself by the clock (real time, or lockstep
//! with the host). See the [module docs](super) for the clock rules.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use protocol::{Decoder, ToBoard};
use tokio::sync::{watch, Notify};

use super::transport::{Incoming, Links};
use super::{Clock, RigCore, RigOptions, RigReport, RigStatus};
use crate::link_faults::{FaultEvent, FaultyLink, LinkFaultCounters};
use crate::world::Arm;

/// Bytes read from a board per `transmit` call.
const TX_CHUNK: usize = 2048;

fn lock(core: &Mutex<RigCore>) -> MutexGuard<'_, RigCore> {
    core.lock().unwrap_or_else(|e| e.into_inner())
}

/// A fault event of one board in episode ticks: `[start, end)`.
#[derive(Debug, Clone, Copy)]
struct Window {
    start: u64,
    end: u64,
}

fn windows(events: &[FaultEvent], arm: Arm, id: u8, dt: f64) -> Vec<Window> {
    events
        .iter()
        .filter(|e| e.target.matches(arm, id))
        .map(|e| {
            let start = (e.at / dt).round() as u64;
            let end = start + ((e.duration / dt).round() as u64).max(1);
            Window { start, end }
        })
        .collect()
}

/// Per-board link state of the loop.
struct BoardLink {
    to_board: FaultyLink,
    to_host: FaultyLink,
    sniffer: Box<Decoder<ToBoard>>,
    commanded: bool,
    arm_seen: bool,
    lost: bool,
    off: bool,
    losses: Vec<Window>,
    resets: Vec<Window>,
    counters: LinkFaultCounters,
}

/// Asks the rig loop to end, waking it from a lockstep wait.
#[derive(Default)]
pub(crate) struct StopSignal {
    requested: AtomicBool,
    wake: Notify,
}

impl StopSignal {
    /// Requests the end of the loop.
    pub fn request(&self) {
        self.requested.store(true, Ordering::SeqCst);
        self.wake.notify_one();
    }

    fn requested(&self) -> bool {
        self.requested.load(Ordering::SeqCst)
    }
}

struct Loop {
    boards: Vec<BoardLink>,
    stop: Arc<StopSignal>,
    links: Links,
    host_gone: bool,
    /// Lockstep: the host let a barrier time out (it stopped streaming); the rig runs on
    /// without waiting until the host sends a Command again.
    host_silent: bool,
    tick: u64,
}

impl Loop {
    /// Takes bytes from the host: sniffs Command and Arm frames (for lockstep), then queues
    /// them on the faulty host → board direction.
    fn ingest(&mut self, m: Incoming) {
        let Some(b) = self.boards.get_mut(m.board) else {
            return;
        };
        if m.generation != self.links.ends[m.board].generation() || b.lost {
            return;
        }
        let (commanded, arm_seen) = (&mut b.commanded, &mut b.arm_seen);
        let silent = &mut self.host_silent;
        b.sniffer.feed_slice(&m.bytes, |r| match r {
            // A Stop answers the tick too: the host will not command that board again.
            Ok(f) if matches!(f.msg, ToBoard::Command(_) | ToBoard::Stop) => {
                *commanded = true;
                *silent = false;
            }
            Ok(f) if matches!(f.msg, ToBoard::Arm(_)) => *arm_seen = true,
            _ => {}
        });
        b.to_board.send(self.tick, &m.bytes);
    }

    fn drain(&mut self) {
        while let Some(m) = self.links.try_recv() {
            self.ingest(m);
        }
    }

    /// Waits for one more message from the host, at most `limit`; false on timeout or when
    /// the host is gone.
    async fn wait(&mut self, limit: Duration) -> bool {
        let stop = self.stop.clone();
        let next = tokio::select! {
            m = tokio::time::timeout(limit, self.links.recv()) => m,
            _ = stop.wake.notified() => return false,
        };
        match next {
            Ok(Some(m)) => {
                self.ingest(m);
                self.drain();
                true
            }
            Ok(None) => {
                self.host_gone = true;
                false
            }
            Err(_) => false,
        }
    }
}

pub(crate) async fn run(
    core: Arc<Mutex<RigCore>>,
    links: Links,
    options: RigOptions,
    stop: Arc<StopSignal>,
    status: watch::Sender<RigStatus>,
    shared_counters: Arc<Mutex<Vec<(Arm, u8, LinkFaultCounters)>>>,
) -> RigReport {
    let (dt, ids): (f64, Vec<(Arm, u8)>) = {
        let c = lock(&core);
        (
            c.dt(),
            c.slots().iter().map(|s| (s.arm, s.info.id)).collect(),
        )
    };
    let faults = &options.link_faults;
    let boards = ids
        .iter()
        .enumerate()
        .map(|(i, &(arm, id))| BoardLink {
            to_board: FaultyLink::new(faults, dt, options.seed, 2 * i as u64),
            to_host: FaultyLink::new(faults, dt, options.seed, 2 * i as u64 + 1),
            sniffer: Box::new(Decoder::new()),
            commanded: false,
            arm_seen: false,
            lost: false,
            off: false,
            losses: windows(&faults.link_loss, arm, id, dt),
            resets: windows(&faults.board_reset, arm, id, dt),
            counters: LinkFaultCounters::default(),
        })
        .collect();
    let mut lp = Loop {
        boards,
        links,
        stop: stop.clone(),
        host_gone: false,
        host_silent: false,
        tick: 0,
    };
    let lockstep = options.clock == Clock::Lockstep;
    let mut report = RigReport::default();
    let mut chunk = vec![0u8; TX_CHUNK];
    let mut bytes = Vec::new();
    let mut released_to_armed = false;
    let start = Instant::now();
    let tokio_start = tokio::time::Instant::now();
    let period = Duration::from_secs_f64(dt);
    // Lockstep with no board armed: the pace of the last idle tick (see below).
    let mut idle_due: Option<tokio::time::Instant> = None;
    while !stop.requested() {
        lp.drain();
        let mut waited = false;
        let idle;
        if lockstep && !lp.host_gone {
            // A session's Arm frames are one event: wait for the rest of them.
            if lp.boards.iter().any(|b| b.arm_seen) {
                let deadline = Instant::now() + options.arm_timeout;
                // With the operator, a session arms both arms (the episode starts when all
                // boards are armed): wait for every board. Autonomous runs arm the follower
                // only: once one board of an arm got an Arm, wait for the rest of that arm.
                let operator = options.operator;
                let armed: Vec<bool> = lock(&core).slots().iter().map(|s| s.is_armed()).collect();
                let pending = |lp: &Loop| {
                    if operator {
                        return !lp.boards.iter().zip(&armed).all(|(b, &a)| a || b.arm_seen);
                    }
                    [Arm::Leader, Arm::Follower].iter().any(|&arm| {
                        let mut of_arm = lp.boards.iter().zip(&ids).filter(|(_, id)| id.0 == arm);
                        let any = of_arm.clone().any(|(b, _)| b.arm_seen);
                        any && !of_arm.all(|(b, _)| b.arm_seen)
                    })
                };
                while pending(&lp) {
                    let left = deadline.saturating_duration_since(Instant::now());
                    if left.is_zero() || !lp.wait(left).await {
                        break;
                    }
                    waited = true;
                }
                lp.boards.iter_mut().for_each(|b| b.arm_seen = false);
            }
            if released_to_armed && !lp.host_silent {
                let armed: Vec<bool> = lock(&core).slots().iter().map(|s| s.is_armed()).collect();
                loop {
                    let done = lp
                        .boards
                        .iter()
                        .zip(&armed)
                        .all(|(b, &a)| !a || b.commanded || b.lost || b.off);
                    if done {
                        report.lockstep_waits += 1;
                        break;
                    }
                    if !lp.wait(options.lockstep_timeout).await {
                        if !lp.host_gone && !lp.stop.requested() {
                            report.lockstep_timeouts += 1;
                            lp.host_silent = true;
                        }
                        break;
                    }
                    waited = true;
                }
            }
        }
        for b in &mut lp.boards {
            b.commanded = false;
        }
        released_to_armed = false;
        {
            let mut c = lock(&core);
            let tick = c.tick();
            if let Some(t0) = c.episode_start_tick() {
                apply_events(&mut c, &mut lp, tick - t0);
            }
            for (i, b) in lp.boards.iter_mut().enumerate() {
                bytes.clear();
                b.to_board.deliver(tick, &mut bytes);
                if !bytes.is_empty() && !b.off && !b.lost {
                    c.receive(i, &bytes);
                }
            }
            c.step();
            idle = lockstep && !c.slots().iter().any(|s| s.is_armed());
            // Bytes that arrive from now on are for the next tick.
            lp.tick = c.tick();
            for (i, b) in lp.boards.iter_mut().enumerate() {
                loop {
                    let k = c.transmit(i, &mut chunk);
                    if k == 0 {
                        break;
                    }
                    if !b.lost {
                        b.to_host.send(tick, &chunk[..k]);
                    }
                }
                bytes.clear();
                b.to_host.deliver(tick, &mut bytes);
                if !bytes.is_empty() && !b.lost {
                    lp.links.ends[i].send(bytes.clone());
                    if c.slots()[i].is_armed() {
                        released_to_armed = true;
                    }
                }
            }
            status.send_replace(RigStatus {
                tick: c.tick(),
                episode_time: c.episode_time(),
                episode_started: c.episode_started(),
                episode_finished: c.episode_finished(),
                stopped: false,
            });
            report.ticks = c.tick();
            if c.tick().is_multiple_of(64) {
                publish(&lp, &ids, &shared_counters);
            }
        }
        if !lockstep {
            let due = tokio_start + period * (report.ticks as u32);
            let now = tokio::time::Instant::now();
            if now > due + period {
                report.late_ticks += 1;
                tokio::task::yield_now().await;
            } else {
                tokio::time::sleep_until(due).await;
            }
        } else if idle {
            // No board is armed, so nothing waits for the host: idle boards tick at their
            // real rate. Run free, they would flood a host still handshaking, and a slow
            // host would read its first armed telemetry behind stale frames or lose it to
            // a full stream (seen: `hpm eval` in a debug build, "did not arm").
            let now = tokio::time::Instant::now();
            let due = idle_due.map_or(now, |d| (d + period).max(now - period));
            idle_due = Some(due);
            tokio::time::sleep_until(due).await;
        } else {
            idle_due = None;
            if !waited {
                // Let the stream readers run.
                tokio::task::yield_now().await;
            }
        }
    }
    report.wall = start.elapsed().as_secs_f64();
    report.simulated = report.ticks as f64 * dt;
    report.overflowed_to_host = lp.links.ends.iter().map(|e| e.overflowed).sum();
    publish(&lp, &ids, &shared_counters);
    report.faults = ids
        .iter()
        .zip(&lp.boards)
        .map(|(&(a, id), b)| (a, id, counters_of(b)))
        .collect();
    status.send_modify(|s| s.stopped = true);
    report
}

fn counters_of(b: &BoardLink) -> LinkFaultCounters {
    LinkFaultCounters {
        corrupted_to_board: b.to_board.corrupted,
        corrupted_to_host: b.to_host.corrupted,
        dropped_to_board: b.to_board.dropped,
        dropped_to_host: b.to_host.dropped,
        delayed: b.to_board.delayed + b.to_host.delayed,
        ..b.counters
    }
}

fn publish(lp: &Loop, ids: &[(Arm, u8)], shared: &Mutex<Vec<(Arm, u8, LinkFaultCounters)>>) {
    let mut s = shared.lock().unwrap_or_else(|e| e.into_inner());
    *s = ids
        .iter()
        .zip(&lp.boards)
        .map(|(&(a, id), b)| (a, id, counters_of(b)))
        .collect();
}

/// Starts and ends link losses and board resets due at episode tick `et`.
fn apply_events(core: &mut RigCore, lp: &mut Loop, et: u64) {
    for (i, b) in lp.boards.iter_mut().enumerate() {
        for w in &b.losses {
            if w.start == et && !b.lost {
                b.lost = true;
                b.counters.link_losses += 1;
                b.to_board.clear();
                b.to_host.clear();
                lp.links.ends[i].unplug();
            }
            if w.end == et && b.lost {
                b.lost = false;
                lp.links.ends[i].replug();
            }
        }
        for w in &b.resets {
            if w.start == et && !b.off {
                b.off = true;
                b.counters.resets += 1;
                b.to_board.clear();
                b.to_host.clear();
                core.power_off(i);
            }
            if w.end == et && b.off {
                b.off = false;
                // Board construction was checked when the rig was built.
                let _ = core.power_on(i);
            }
        }
    }
}
