//! A second core for the MC-MPC update ([`super::SamplingPlanner::with_helper`]): one
//! persistent worker thread that runs the second half of the primitive bank and the second
//! half of the L-to-F batch while the planner's thread runs the first halves. Inputs and
//! results pass through buffers allocated once; nothing is spawned or allocated per update.
//! Every row is computed by the same kernel code on the same inputs as on one thread, and the
//! L-to-F split falls on a multiple of [`ROW_ALIGN`] rows, so the kernels' row blocking is
//! unchanged: the commands are bit-identical to the one-thread planner (tested).

use crate::kernels::Mlp;
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// The L-to-F rows the planner's thread keeps are a multiple of this (kernels block rows by at
/// most this many).
pub const ROW_ALIGN: usize = 64;

/// What the worker is asked to do.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Task {
    /// Nothing (results of the last task, if any, are ready).
    Idle,
    /// Its primitives on `lower_in`.
    Primitives,
    /// Its L-to-F rows of `ltof_in`.
    LToF,
    /// End the thread.
    Quit,
}

/// The worker's networks and buffers.
#[derive(Debug, Clone)]
struct Work {
    prims: Vec<Mlp>,
    l_to_f: Mlp,
    lower_in: Vec<f32>,
    prim_out: Vec<f32>,
    ltof_in: Vec<f32>,
    ltof_out: Vec<f32>,
    rows: usize,
}

#[derive(Debug)]
struct Slot {
    task: Task,
    /// The worker's buffers; `None` while it runs a task on them.
    work: Option<Work>,
}

#[derive(Debug)]
struct Shared {
    slot: Mutex<Slot>,
    /// Signalled when a task is posted (worker waits) and when it is done (planner waits).
    changed: Condvar,
}

/// The worker thread and what it shares with the planner.
#[derive(Debug)]
pub struct Helper {
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
    /// State width D.
    dim: usize,
    /// Primitives the worker runs.
    primitives: usize,
}

fn lock(shared: &Shared) -> MutexGuard<'_, Slot> {
    // A panic on the worker poisons the lock; the planner then panics too, as it would have
    // had the kernel panicked on its own thread.
    shared.slot.lock().expect("MC-MPC helper thread panicked")
}

impl Helper {
    /// A worker that owns `prims` (the second half of the bank) and its own copy of `l_to_f`,
    /// for states of width `dim`, plans of `lower_inputs` values and at most `max_rows`
    /// L-to-F rows.
    pub fn spawn(
        prims: Vec<Mlp>,
        l_to_f: Mlp,
        dim: usize,
        lower_inputs: usize,
        max_rows: usize,
    ) -> Self {
        let work = Work {
            prim_out: vec![0.0; prims.len() * dim],
            prims,
            l_to_f,
            lower_in: vec![0.0; lower_inputs],
            ltof_in: vec![0.0; max_rows * 2 * dim],
            ltof_out: vec![0.0; max_rows * dim],
            rows: 0,
        };
        Self::start(work, dim)
    }

    fn start(work: Work, dim: usize) -> Self {
        let primitives = work.prims.len();
        let shared = Arc::new(Shared {
            slot: Mutex::new(Slot {
                task: Task::Idle,
                work: Some(work),
            }),
            changed: Condvar::new(),
        });
        let theirs = shared.clone();
        let thread = std::thread::Builder::new()
            .name(super::HELPER_THREAD.into())
            .spawn(move || run(&theirs))
            .expect("spawning the MC-MPC helper thread");
        Self {
            shared,
            thread: Some(thread),
            dim,
            primitives,
        }
    }

    /// Primitives the worker runs.
    pub fn primitives(&self) -> usize {
        self.primitives
    }

    /// Waits until the worker is idle (its buffers back in the slot): polling for up to
    /// [`SPIN`], since a task takes a fraction of a millisecond and waking from a condition
    /// variable can take tens of microseconds, then blocking.
    fn idle(&self) -> MutexGuard<'_, Slot> {
        let started = Instant::now();
        let mut slot = lock(&self.shared);
        while slot.task != Task::Idle || slot.work.is_none() {
            if started.elapsed() < SPIN {
                drop(slot);
                spin();
                slot = lock(&self.shared);
            } else {
                // A worker that panicked in a kernel never reports back: do not wait for it.
                assert!(
                    !self.thread.as_ref().is_some_and(JoinHandle::is_finished),
                    "MC-MPC helper thread stopped"
                );
                slot = self
                    .shared
                    .changed
                    .wait_timeout(slot, Duration::from_millis(10))
                    .expect("MC-MPC helper thread panicked")
                    .0;
            }
        }
        slot
    }

    fn post(&self, task: Task, fill: impl FnOnce(&mut Work)) {
        let mut slot = self.idle();
        if let Some(w) = slot.work.as_mut() {
            fill(w);
        }
        slot.task = task;
        self.shared.changed.notify_all();
    }

    fn collect(&self, read: impl FnOnce(&Work)) {
        let slot = self.idle();
        if let Some(w) = slot.work.as_ref() {
            read(w);
        }
    }

    /// Starts the worker's primitives on the planner input `lower_in`.
    pub fn start_primitives(&self, lower_in: &[f32]) {
        self.post(Task::Primitives, |w| w.lower_in.copy_from_slice(lower_in));
    }

    /// Waits for them and writes their outputs (`[its primitives × D]`) to `out`.
    pub fn finish_primitives(&self, out: &mut [f32]) {
        self.collect(|w| out.copy_from_slice(&w.prim_out));
    }

    /// Starts the worker's L-to-F rows `rows` (`[rows × 2D]`).
    pub fn start_l_to_f(&self, rows: &[f32]) {
        let n = rows.len() / (2 * self.dim);
        self.post(Task::LToF, |w| {
            w.ltof_in[..rows.len()].copy_from_slice(rows);
            w.rows = n;
        });
    }

    /// Waits for them and writes their outputs (`[rows × D]`) to `out`.
    pub fn finish_l_to_f(&self, out: &mut [f32]) {
        self.collect(|w| out.copy_from_slice(&w.ltof_out[..out.len()]));
    }
}

/// How long either side polls for the other before it blocks: the worker after a task (the
/// next one of the same update follows within a fraction of a millisecond), the planner for a
/// result.
const SPIN: Duration = Duration::from_micros(500);

fn spin() {
    for _ in 0..64 {
        std::hint::spin_loop();
    }
}

/// The worker's loop: wait for a task, run it with the lock released, report it done.
fn run(shared: &Shared) {
    let mut slot = lock(shared);
    let mut poll_until: Option<Instant> = None;
    loop {
        match slot.task {
            Task::Idle => {
                match poll_until {
                    Some(t) if Instant::now() < t => {
                        drop(slot);
                        spin();
                        slot = lock(shared);
                    }
                    _ => {
                        poll_until = None;
                        slot = shared
                            .changed
                            .wait(slot)
                            .expect("MC-MPC planner thread panicked");
                    }
                }
                continue;
            }
            Task::Quit => return,
            task => {
                // Take the buffers out so that the planner is not blocked on the lock while
                // this runs (it only looks at `task` meanwhile).
                let Some(mut work) = slot.work.take() else {
                    slot.task = Task::Idle;
                    continue;
                };
                drop(slot);
                let d = work.prim_out.len() / work.prims.len().max(1);
                let Work {
                    prims,
                    l_to_f,
                    lower_in,
                    prim_out,
                    ltof_in,
                    ltof_out,
                    rows,
                } = &mut work;
                if task == Task::Primitives {
                    for (mlp, out) in prims.iter_mut().zip(prim_out.chunks_exact_mut(d)) {
                        mlp.forward(lower_in, 1, out);
                    }
                } else {
                    l_to_f.forward(ltof_in, *rows, ltof_out);
                }
                slot = lock(shared);
                slot.work = Some(work);
                // A Quit posted meanwhile stands.
                if slot.task == task {
                    slot.task = Task::Idle;
                }
                shared.changed.notify_all();
                poll_until = Some(Instant::now() + SPIN);
            }
        }
    }
}

impl Clone for Helper {
    /// A fresh worker with a copy of this one's networks.
    fn clone(&self) -> Self {
        let work = self
            .idle()
            .work
            .clone()
            .expect("an idle worker holds its buffers");
        Self::start(work, self.dim)
    }
}

impl Drop for Helper {
    fn drop(&mut self) {
        if let Ok(mut slot) = self.shared.slot.lock() {
            slot.task = Task::Quit;
            self.shared.changed.notify_all();
        }
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
