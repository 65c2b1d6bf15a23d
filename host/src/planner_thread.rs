//! The planner on its own thread (DESIGN §7): the host cycle hands it `F(k)` every model
//! period and picks up `L̂(k+1)` when it is ready, never waiting for it. One job is in flight
//! at a time and its buffers go back and forth, so nothing is allocated per update.
//!
//! A result older than one model period when it arrives is late: it is dropped (the last good
//! command stays), and counted. The planners themselves never output a non-finite or
//! out-of-limit value (they hold their last command and count it, see
//! `learn::planner::PlannerStats`).

use learn::planner::Planner;
use std::sync::mpsc::{sync_channel, Receiver, SyncSender, TryRecvError};
use std::thread::JoinHandle;
use std::time::Instant;

/// Name of the planner's thread.
pub const PLANNER_THREAD: &str = "hpm-planner";

/// One planner update's buffers.
#[derive(Debug, Default)]
pub struct Job {
    /// Servo tick of the follower state.
    pub tick: u64,
    /// Follower state `F(k)`, 3·J values.
    pub state: Vec<f32>,
    /// Predicted leader state `L̂(k+1)`, 3·J values.
    pub leader: Vec<f32>,
    /// Proportions of the update.
    pub proportions: Vec<f32>,
    /// Whether the update succeeded (false: `leader` holds the last command).
    pub ok: bool,
    /// Wall time of the update, s.
    pub seconds: f64,
}

/// What the thread did so far.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ThreadCounters {
    /// Results used.
    pub used: u64,
    /// Results that arrived more than one model period late and were dropped.
    pub late: u64,
    /// Model periods skipped because the previous update was still running.
    pub busy: u64,
}

/// A planner running on its own thread.
pub struct PlannerThread {
    jobs: SyncSender<Box<Job>>,
    results: Receiver<Box<Job>>,
    idle: Option<Box<Job>>,
    thread: Option<JoinHandle<()>>,
    counters: ThreadCounters,
}

impl PlannerThread {
    /// Starts `planner` on a thread named [`PLANNER_THREAD`], for states of `dim` values.
    pub fn spawn(mut planner: Box<dyn Planner>, dim: usize) -> std::io::Result<PlannerThread> {
        let (jobs, inbox) = sync_channel::<Box<Job>>(1);
        let (outbox, results) = sync_channel::<Box<Job>>(1);
        let thread = std::thread::Builder::new()
            .name(PLANNER_THREAD.into())
            .spawn(move || {
                while let Ok(mut job) = inbox.recv() {
                    let start = Instant::now();
                    let r = planner.update(&job.state, &mut job.leader);
                    job.ok = r.is_ok();
                    job.proportions.clear();
                    if let Ok(p) = r {
                        job.proportions.extend_from_slice(p.primitives);
                    }
                    job.seconds = start.elapsed().as_secs_f64();
                    if outbox.send(job).is_err() {
                        break;
                    }
                }
            })?;
        let job = Job {
            state: Vec::with_capacity(dim),
            leader: vec![0.0; dim],
            proportions: Vec::with_capacity(64),
            ..Job::default()
        };
        Ok(PlannerThread {
            jobs,
            results,
            idle: Some(Box::new(job)),
            thread: Some(thread),
            counters: ThreadCounters::default(),
        })
    }

    /// Hands the thread `F(k)` of servo tick `tick`; skipped (and counted) while the previous
    /// update still runs.
    pub fn submit(&mut self, tick: u64, state: &[f32]) {
        match self.idle.take() {
            Some(mut job) => {
                job.tick = tick;
                job.state.clear();
                job.state.extend_from_slice(state);
                if let Err(e) = self.jobs.try_send(job) {
                    // The thread is gone or full: keep the buffers.
                    self.idle = Some(match e {
                        std::sync::mpsc::TrySendError::Full(j)
                        | std::sync::mpsc::TrySendError::Disconnected(j) => j,
                    });
                    self.counters.busy += 1;
                }
            }
            None => self.counters.busy += 1,
        }
    }

    /// The finished update, if one is ready and not late at servo tick `now` (a result older
    /// than `max_age` ticks is dropped and counted).
    pub fn poll(&mut self, now: u64, max_age: u64) -> Option<&Job> {
        match self.results.try_recv() {
            Ok(job) => {
                let late = now.saturating_sub(job.tick) > max_age;
                self.idle = Some(job);
                if late {
                    self.counters.late += 1;
                    None
                } else {
                    self.counters.used += 1;
                    self.idle.as_deref()
                }
            }
            Err(TryRecvError::Empty) | Err(TryRecvError::Disconnected) => None,
        }
    }

    /// Counters so far.
    pub fn counters(&self) -> ThreadCounters {
        self.counters
    }
}

impl Drop for PlannerThread {
    fn drop(&mut self) {
        // Closing the job channel ends the thread's loop.
        let (dead, _) = sync_channel(1);
        self.jobs = dead;
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
