//! Autonomous execution: a planner stands in for the leader arm (DESIGN §1). Every model
//! period it takes the follower state `F(k)` and predicts the leader state `L̂(k+1)`; every
//! servo tick the follower's bilateral law tracks that virtual leader through the same relay
//! ([`Coupling`]) as in teleoperation, with the same safe start. The leader arm's boards are
//! left Stopped.
//!
//! The planner runs inside the host cycle here, which keeps lockstep runs deterministic; on
//! hardware in real time the cycle's lateness statistics show whether it keeps up.

use crate::bilateral::{arm_and_wait, EngageOptions};
use crate::command_ramp::{CommandRamp, Hold};
use crate::coupling::{Coupling, Phase};
use crate::error::HostError;
use crate::link::ArmSide;
use crate::pair::{Deadline, PairLinks};
use crate::planner_thread::{PlannerThread, ThreadCounters};
use crate::reference_limit::ReferenceLimit;
use crate::state::ArmState;
use learn::planner::Planner;
use protocol::{ArmMode, Mode};
use std::time::{Duration, Instant};
use tracing::warn;

/// Counters of one execution's planner.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PlanTiming {
    /// Planner updates run.
    pub updates: u64,
    /// Updates that returned an error (the command was held).
    pub errors: u64,
    /// Total wall time in `update`, s.
    pub total_s: f64,
    /// Longest `update`, s.
    pub max_s: f64,
    /// Servo ticks in which the virtual leader was slowed to its speed limit
    /// ([`ReferenceLimit`]): the prediction moved faster than the follower may be led.
    pub slowed_ticks: u64,
}

impl PlanTiming {
    fn add(&mut self, seconds: f64) {
        self.updates += 1;
        self.total_s += seconds;
        self.max_s = self.max_s.max(seconds);
    }
}

/// Where the planner runs.
enum Run {
    /// In the host cycle (deterministic: lockstep runs and evaluation).
    Inline(Box<dyn Planner>),
    /// On its own thread (real time: a slow update never delays the servo cycle).
    Thread(PlannerThread),
}

/// A planner driving the follower arm on live links.
pub struct Executor {
    /// The links (both arms; only the follower is armed).
    pub links: PairLinks,
    /// The relay from the virtual leader to the follower.
    pub coupling: Coupling,
    run: Run,
    name: &'static str,
    decimation: u64,
    /// The virtual leader the follower tracks: the planner's prediction within `limit`.
    pub leader: ArmState,
    /// The planner's latest predicted leader state `L̂(k+1)`: where the leader will be one
    /// model period after the update that predicted it.
    pub predicted_leader: ArmState,
    /// With [`Hold::Ramp`]: the ramp towards `predicted_leader` whose present point `limit`
    /// follows instead of the prediction itself.
    ramp: Option<CommandRamp>,
    /// Speed, position and torque limits between the prediction and the virtual leader.
    pub limit: ReferenceLimit,
    /// The proportions of the latest update (empty for the baseline).
    pub proportions: Vec<f32>,
    timing: PlanTiming,
    state: Vec<f32>,
    predicted: Vec<f32>,
    armed: bool,
    halt_on_fault: bool,
    tick: u64,
}

impl Executor {
    /// An executor on ready `links`, running `planner` in the host cycle every `decimation`
    /// servo ticks (deterministic: what lockstep evaluation uses).
    pub fn new(
        links: PairLinks,
        coupling: Coupling,
        limit: ReferenceLimit,
        planner: Box<dyn Planner>,
        decimation: usize,
    ) -> Executor {
        let name = planner.name();
        let run = Run::Inline(planner);
        Executor::build(links, coupling, limit, run, name, decimation)
    }

    /// As [`Executor::new`], with the planner on its own thread ([`PlannerThread`]): its
    /// result is used in the first cycle after it arrives; one more than a model period old
    /// is dropped and counted.
    pub fn threaded(
        links: PairLinks,
        coupling: Coupling,
        limit: ReferenceLimit,
        planner: Box<dyn Planner>,
        decimation: usize,
    ) -> std::io::Result<Executor> {
        let name = planner.name();
        let dim = planner.state_dim();
        let run = Run::Thread(PlannerThread::spawn(planner, dim)?);
        Ok(Executor::build(
            links, coupling, limit, run, name, decimation,
        ))
    }

    fn build(
        links: PairLinks,
        coupling: Coupling,
        limit: ReferenceLimit,
        run: Run,
        name: &'static str,
        decimation: usize,
    ) -> Executor {
        let j = links.layout().joints();
        Executor {
            links,
            coupling,
            run,
            name,
            decimation: decimation.max(1) as u64,
            leader: ArmState::zeros(j),
            predicted_leader: ArmState::zeros(j),
            ramp: None,
            limit,
            proportions: Vec::new(),
            timing: PlanTiming::default(),
            state: Vec::with_capacity(3 * j),
            predicted: vec![0.0; 3 * j],
            armed: false,
            halt_on_fault: true,
            tick: 0,
        }
    }

    /// How the virtual leader moves between model updates (default [`Hold::Step`]).
    pub fn set_hold(&mut self, hold: Hold) {
        let j = self.leader.theta.len();
        self.ramp = match hold {
            Hold::Step => None,
            Hold::Ramp => Some(CommandRamp::new(j, self.decimation, self.coupling.dt())),
        };
    }

    /// After this, a cycle that finds a fault or a follower board out of its mode returns the
    /// error without stopping the boards: the caller stops them ([`Executor::disengage`]) —
    /// after, for example, reading a lockstep rig's scene, which the rig holds at the failing
    /// tick until it is answered (once stopped, it runs on for a wall-time-dependent while).
    pub fn defer_stop_on_fault(&mut self) {
        self.halt_on_fault = false;
    }

    /// The planner's counters so far.
    pub fn timing(&self) -> PlanTiming {
        PlanTiming {
            slowed_ticks: self.limit.slowed_ticks,
            ..self.timing
        }
    }

    /// The planner thread's counters (zero when the planner runs inline).
    pub fn thread_counters(&self) -> ThreadCounters {
        match &self.run {
            Run::Thread(t) => t.counters(),
            Run::Inline(_) => ThreadCounters::default(),
        }
    }

    /// The planner's short name.
    pub fn planner_name(&self) -> &'static str {
        self.name
    }

    /// One servo cycle: waits for telemetry, checks the follower, runs the planner when
    /// `plan` is set and a model period has passed, and sends the follower its command. A
    /// fault, a follower board out of its mode, a link lost (reset, transport, or too many
    /// servo cycles missed in a row) or every board silent while armed stops every board and
    /// is returned.
    pub async fn cycle(&mut self, plan: bool) -> Result<(), HostError> {
        self.step(plan, true).await
    }

    /// [`Executor::cycle`]; with `send` false the cycle only takes telemetry (the safe start
    /// before the follower is armed).
    async fn step(&mut self, plan: bool, send: bool) -> Result<(), HostError> {
        if let Err(e) = self.links.control_cycle(self.armed).await {
            if self.armed {
                self.halt();
            }
            return Err(e);
        }
        if self.armed {
            let check = self.links.fault().or_else(|| {
                self.links
                    .off_mode(ArmSide::Follower, Mode::BilateralFollower)
            });
            if let Some(e) = check {
                if self.halt_on_fault {
                    self.halt();
                }
                return Err(e);
            }
        }
        if plan {
            self.plan();
        }
        self.tick += 1;
        if send {
            self.respond();
        }
        self.links.finish_cycle();
        Ok(())
    }

    /// The follower's command from the present virtual leader and follower state, sent.
    fn respond(&mut self) {
        let target = match &mut self.ramp {
            Some(ramp) => ramp.step(),
            None => &self.predicted_leader,
        };
        self.limit.step(target, &mut self.leader);
        self.coupling.step(&self.leader, &self.links.follower);
        self.links
            .send(ArmSide::Follower, &self.coupling.follower_cmd);
    }

    fn plan(&mut self) {
        let due = self.tick.is_multiple_of(self.decimation);
        let ok = match &mut self.run {
            Run::Inline(planner) => {
                if !due {
                    return;
                }
                self.links.follower.write_flat(&mut self.state);
                let start = Instant::now();
                let result = planner.update(&self.state, &mut self.predicted);
                self.timing.add(start.elapsed().as_secs_f64());
                match result {
                    Ok(p) => {
                        self.proportions.clear();
                        self.proportions.extend_from_slice(p.primitives);
                        true
                    }
                    Err(e) => {
                        if self.timing.errors < 3 {
                            warn!("planner update failed, command held: {e}");
                        }
                        false
                    }
                }
            }
            Run::Thread(thread) => {
                let ready = thread.poll(self.tick, self.decimation).map(|job| {
                    self.timing.add(job.seconds);
                    if job.ok {
                        self.predicted.copy_from_slice(&job.leader);
                        self.proportions.clone_from(&job.proportions);
                    }
                    job.ok
                });
                if due {
                    self.links.follower.write_flat(&mut self.state);
                    thread.submit(self.tick, &self.state);
                }
                match ready {
                    Some(ok) => ok,
                    None => return,
                }
            }
        };
        if !ok {
            self.timing.errors += 1;
            return;
        }
        let (j, p) = (self.leader.theta.len(), &self.predicted);
        let prediction = &mut self.predicted_leader;
        prediction.theta.copy_from_slice(&p[..j]);
        prediction.omega.copy_from_slice(&p[j..2 * j]);
        prediction.tau.copy_from_slice(&p[2 * j..3 * j]);
        if let Some(ramp) = &mut self.ramp {
            ramp.retarget(&self.predicted_leader);
        }
    }

    fn halt(&mut self) {
        self.links.stop_all();
        self.armed = false;
        self.coupling.restart();
    }

    /// Arms the follower onto a virtual leader resting where the follower is, and runs the
    /// safe start until fully coupled; the planner then takes over ([`Executor::cycle`] with
    /// `plan`). Returns how long the safe start took (wall).
    pub async fn engage(&mut self, options: EngageOptions) -> Result<Duration, HostError> {
        let start = Instant::now();
        self.coupling.restart();
        if let Run::Inline(p) = &mut self.run {
            p.reset();
        }
        self.tick = 0;
        // Telemetry only until armed (see `arm_and_wait`).
        for _ in 0..3 {
            self.step(false, false).await?;
        }
        let arms = [(ArmSide::Follower, ArmMode::BilateralFollower)];
        if let Err(e) = arm_and_wait(&mut self.links, &arms, options.arm_timeout).await {
            self.halt();
            return Err(e);
        }
        self.armed = true;
        // The cycle that saw the follower armed sent nothing: answer it now (a lockstep rig
        // waits for this answer before its next tick).
        self.rest_on_follower();
        self.respond();
        let coupled_by = Deadline::start(&self.links, options.align_timeout);
        while self.coupling.phase() != Phase::Coupled {
            self.cycle(false).await?;
            if coupled_by.expired(&self.links) {
                let (gap, k) = self
                    .coupling
                    .largest_gap(&self.leader, &self.links.follower);
                let joint = self
                    .links
                    .layout()
                    .names
                    .get(k)
                    .cloned()
                    .unwrap_or_default();
                self.halt();
                return Err(HostError::NotAligned {
                    timeout: options.align_timeout,
                    gap,
                    joint,
                });
            }
        }
        self.tick = 0;
        Ok(start.elapsed())
    }

    /// The safe start from its beginning, with the virtual leader resting at the follower's
    /// pose and pushing back what the follower feels.
    fn rest_on_follower(&mut self) {
        self.coupling.restart();
        self.leader.theta.clone_from(&self.links.follower.theta);
        self.leader.omega.iter_mut().for_each(|w| *w = 0.0);
        for (l, f) in self.leader.tau.iter_mut().zip(&self.links.follower.tau) {
            *l = -f;
        }
        self.predicted_leader.clone_from(&self.leader);
        if let Some(ramp) = &mut self.ramp {
            ramp.rest_at(&self.leader);
        }
    }

    /// Stops every board and waits (up to `limit`) until they report Stopped.
    pub async fn disengage(&mut self, limit: Duration) -> bool {
        self.armed = false;
        self.coupling.restart();
        self.links.stop_and_wait(limit).await
    }
}
