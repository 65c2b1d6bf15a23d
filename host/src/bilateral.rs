//! Bilateral teleoperation on live links: arming both arms, the safe start, the per-tick
//! relay, and stopping — with every mode, fault and link loss checked each tick.

use crate::coupling::{Coupling, Phase};
use crate::error::HostError;
use crate::link::ArmSide;
use crate::pair::{Deadline, PairLinks};
use protocol::{ArmMode, JointCommand, Mode};
use std::future::Future;
use std::time::{Duration, Instant};
use tracing::info;

/// Limits of the safe start, on the boards' clock ([`Deadline`]: wall time on hardware,
/// board ticks on a lockstep rig).
#[derive(Debug, Clone, Copy)]
pub struct EngageOptions {
    /// How long the boards may take to report their armed mode.
    pub arm_timeout: Duration,
    /// How long alignment and the coupling ramp may take.
    pub align_timeout: Duration,
}

impl Default for EngageOptions {
    fn default() -> Self {
        Self {
            arm_timeout: Duration::from_millis(500),
            align_timeout: Duration::from_secs(15),
        }
    }
}

/// How the arms held while [`Bilateral::hold_while`] waited.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct HoldReport {
    /// Servo cycles held.
    pub cycles: u64,
    /// Largest distance of any leader joint from where it was when the hold began, rad
    /// (the operator's hand may push it).
    pub leader_drift: f32,
    /// Largest distance of any follower joint from where it was when the hold began, rad.
    pub follower_drift: f32,
}

/// A bilateral pair on live links.
pub struct Bilateral {
    /// The links.
    pub links: PairLinks,
    /// The relay.
    pub coupling: Coupling,
    armed: bool,
}

impl Bilateral {
    /// Wraps ready links and a relay.
    pub fn new(links: PairLinks, coupling: Coupling) -> Bilateral {
        Bilateral {
            links,
            coupling,
            armed: false,
        }
    }

    /// Whether the arms were armed (and not stopped since).
    pub fn is_armed(&self) -> bool {
        self.armed
    }

    /// One servo cycle: waits for telemetry, checks the boards, relays. A fault, a board
    /// out of its mode, a link lost (a board reset, its transport gone, or
    /// [`crate::pair::LinkOptions::missed_cycles_limit`] servo cycles missed in a row) or
    /// every board silent while armed stops both arms and is returned.
    pub async fn cycle(&mut self) -> Result<(), HostError> {
        self.step(true).await
    }

    /// [`Bilateral::cycle`]; with `send` false it only takes telemetry (before arming).
    async fn step(&mut self, send: bool) -> Result<(), HostError> {
        if let Err(e) = self.links.control_cycle(self.armed).await {
            if self.armed {
                self.halt();
            }
            return Err(e);
        }
        if self.armed {
            let check = self.links.fault().or_else(|| {
                self.links
                    .off_mode(ArmSide::Leader, Mode::BilateralLeader)
                    .or_else(|| {
                        self.links
                            .off_mode(ArmSide::Follower, Mode::BilateralFollower)
                    })
            });
            if let Some(e) = check {
                self.halt();
                return Err(e);
            }
        }
        if send {
            self.respond();
        }
        self.links.finish_cycle();
        Ok(())
    }

    /// Both arms' commands from the present states, sent.
    fn respond(&mut self) {
        self.coupling.step(&self.links.leader, &self.links.follower);
        self.links.send(ArmSide::Leader, &self.coupling.leader_cmd);
        self.links
            .send(ArmSide::Follower, &self.coupling.follower_cmd);
    }

    fn halt(&mut self) {
        self.links.stop_all();
        self.armed = false;
        self.coupling.restart();
    }

    /// Arms both arms and runs the safe start until fully coupled; returns how long it took.
    pub async fn engage(&mut self, options: EngageOptions) -> Result<Duration, HostError> {
        self.engage_observed(options, |_| {}).await
    }

    /// [`Bilateral::engage`], calling `on_cycle` after every cycle of the safe start
    /// (arming, aligning, ramping the gains in), e.g. to show it in a live view.
    pub async fn engage_observed(
        &mut self,
        options: EngageOptions,
        mut on_cycle: impl FnMut(&Bilateral),
    ) -> Result<Duration, HostError> {
        let start = Instant::now();
        self.coupling.restart();
        for _ in 0..3 {
            self.step(false).await?;
            on_cycle(self);
        }
        let arms = [
            (ArmSide::Leader, ArmMode::BilateralLeader),
            (ArmSide::Follower, ArmMode::BilateralFollower),
        ];
        arm_and_wait(&mut self.links, &arms, options.arm_timeout).await?;
        on_cycle(self);
        self.armed = true;
        self.coupling.restart();
        self.respond();
        info!("armed; aligning the follower to the leader");
        let aligned_by = Deadline::start(&self.links, options.align_timeout);
        while self.coupling.phase() != Phase::Coupled {
            self.cycle().await?;
            on_cycle(self);
            if aligned_by.expired(&self.links) {
                let (gap, k) = self
                    .coupling
                    .largest_gap(&self.links.leader, &self.links.follower);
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
        info!("coupled after {:.2} s", start.elapsed().as_secs_f64());
        Ok(start.elapsed())
    }

    /// Holds both arms where they are — PositionHold, gravity compensation streamed every
    /// cycle — until `until` completes (an operator's answer); returns its output and how
    /// the arms held. The arms stay in PositionHold afterwards, until
    /// [`Bilateral::disengage`] or the next [`Bilateral::engage`]. A fault, a link lost or a
    /// board out of PositionHold stops both arms and is returned.
    pub async fn hold_while<T>(
        &mut self,
        until: impl Future<Output = T>,
    ) -> Result<(T, HoldReport), HostError> {
        let (out, report) = self.hold_until(until, |_| false).await?;
        match out {
            Some(out) => Ok((out, report)),
            None => unreachable!("only `until` ends a hold without a `done`"),
        }
    }

    /// [`Bilateral::hold_while`], also ended (with `None`) by `done`, asked after every cycle
    /// held (e.g. a [`Deadline`] on the boards' clock).
    pub async fn hold_until<T>(
        &mut self,
        until: impl Future<Output = T>,
        done: impl FnMut(&PairLinks) -> bool,
    ) -> Result<(Option<T>, HoldReport), HostError> {
        self.armed = false;
        hold_until(&mut self.links, &mut self.coupling, until, done).await
    }

    /// Commands that keep `arm` where it is ([`hold_commands`]).
    pub fn hold_commands(&mut self, arm: ArmSide) -> Vec<JointCommand> {
        hold_commands(&self.links, &mut self.coupling, arm)
    }

    /// Stops both arms and waits (up to `limit`) until every board reports Stopped.
    pub async fn disengage(&mut self, limit: Duration) -> bool {
        self.armed = false;
        self.coupling.restart();
        self.links.stop_and_wait(limit).await
    }
}

/// Holds both arms of `links` where they are — PositionHold, each arm's gravity
/// compensation (`coupling`'s model) streamed every cycle — until `until` completes (its
/// output) or `done` holds after a cycle (`None`); returns that and how the arms held. The
/// arms stay in PositionHold afterwards. A fault, a link lost or a board out of
/// PositionHold stops both arms and is returned. Shared by teleoperation ([`Bilateral`]) and
/// autonomous execution ([`crate::execute::Executor`]).
pub async fn hold_until<T>(
    links: &mut PairLinks,
    coupling: &mut Coupling,
    until: impl Future<Output = T>,
    mut done: impl FnMut(&PairLinks) -> bool,
) -> Result<(Option<T>, HoldReport), HostError> {
    coupling.restart();
    let send = |links: &mut PairLinks, coupling: &mut Coupling| {
        for arm in [ArmSide::Leader, ArmSide::Follower] {
            let cmds = hold_commands(links, coupling, arm);
            links.send(arm, &cmds);
        }
    };
    // Arm PositionHold while answering every telemetry with hold commands: boards still
    // energised in another mode need commands meanwhile (their watchdog, and a lockstep rig
    // that holds its next tick until every energised board is commanded, which under load
    // left the Arm undelivered and both sides waiting 30 s). A hold command is safe in any
    // mode: it asks for the pose the arm is at.
    let timeout = EngageOptions::default().arm_timeout;
    let holding = |l: &PairLinks| {
        l.all_in(ArmSide::Leader, Mode::PositionHold)
            && l.all_in(ArmSide::Follower, Mode::PositionHold)
    };
    let deadline = Deadline::start(links, timeout);
    let mut asked: Option<Instant> = None;
    while !holding(links) {
        if asked.is_none_or(|t| t.elapsed() >= Duration::from_millis(100)) {
            for arm in [ArmSide::Leader, ArmSide::Follower] {
                if !links.all_in(arm, Mode::PositionHold) {
                    links.arm(arm, ArmMode::PositionHold);
                }
            }
            asked = Some(Instant::now());
        }
        send(links, coupling);
        let cycle = links.control_cycle(true).await;
        if let Some(e) = cycle.err().or_else(|| links.fault()) {
            links.stop_all();
            return Err(e);
        }
        links.finish_cycle();
        if !holding(links) && (deadline.expired(links) || deadline.wall_left().is_zero()) {
            let (arm, board, mode) = links
                .boards()
                .iter()
                .find_map(|s| {
                    let mode = s.mode().unwrap_or(Mode::Stopped);
                    (mode != Mode::PositionHold).then_some((s.arm, s.board, mode))
                })
                .unwrap_or((ArmSide::Leader, 0, Mode::Stopped));
            links.stop_all();
            return Err(HostError::ArmRefused {
                arm,
                board,
                mode,
                timeout,
            });
        }
    }
    let start = [links.leader.theta.clone(), links.follower.theta.clone()];
    let mut report = HoldReport::default();
    // The first command in PositionHold answers its first telemetry.
    send(links, coupling);
    let mut until = std::pin::pin!(until);
    loop {
        let cycle = tokio::select! {
            biased;
            out = &mut until => return Ok((Some(out), report)),
            r = links.control_cycle(true) => r,
        };
        let check = cycle.err().or_else(|| {
            links.fault().or_else(|| {
                links
                    .off_mode(ArmSide::Leader, Mode::PositionHold)
                    .or_else(|| links.off_mode(ArmSide::Follower, Mode::PositionHold))
            })
        });
        if let Some(e) = check {
            links.stop_all();
            return Err(e);
        }
        send(links, coupling);
        links.finish_cycle();
        report.cycles += 1;
        let drift = |now: &[f32], then: &[f32]| {
            now.iter()
                .zip(then)
                .fold(0.0f32, |m, (a, b)| m.max((a - b).abs()))
        };
        report.leader_drift = report
            .leader_drift
            .max(drift(&links.leader.theta, &start[0]));
        report.follower_drift = report
            .follower_drift
            .max(drift(&links.follower.theta, &start[1]));
        if done(links) {
            return Ok((None, report));
        }
    }
}

/// Commands that keep `arm` where it is: every joint's present angle as its reference and
/// the gravity compensation there (`coupling`'s model; what PositionHold uses).
pub fn hold_commands(
    links: &PairLinks,
    coupling: &mut Coupling,
    arm: ArmSide,
) -> Vec<JointCommand> {
    let theta = &links.state(arm).theta;
    let mut g = vec![0.0; theta.len()];
    coupling.gravity(theta, &mut g);
    theta
        .iter()
        .zip(&g)
        .map(|(&position, &compensation_torque)| JointCommand {
            position,
            compensation_torque,
            ..JointCommand::default()
        })
        .collect()
}

/// Arms every board of each `(arm, mode)` and takes link events until all of them report
/// that mode. Nothing is sent to the boards meanwhile: they arm holding where they are (no
/// stale reference), and the caller's first command answers the first armed telemetry —
/// which a lockstep rig holds its next tick for, so what follows does not depend on how many
/// idle ticks the host saw before. A fault or a timeout stops every board and is returned.
pub(crate) async fn arm_and_wait(
    links: &mut PairLinks,
    arms: &[(ArmSide, ArmMode)],
    timeout: Duration,
) -> Result<(), HostError> {
    for &(arm, mode) in arms {
        links.arm(arm, mode);
    }
    let armed_in = |l: &PairLinks| {
        arms.iter()
            .all(|&(arm, mode)| l.all_in(arm, Mode::from(mode)))
    };
    // Ask again every 100 ms for boards not armed yet (an Arm on an armed board changes
    // nothing): one Arm that did not get through must not leave a lockstep rig, which holds
    // its ticks until every Arm of the session has arrived, and us waiting on each other.
    let deadline = Deadline::start(links, timeout);
    let mut armed = false;
    while !armed {
        let left = deadline.wall_left();
        if left.is_zero() || deadline.expired(links) {
            break;
        }
        let slice = left.min(Duration::from_millis(100));
        armed = links
            .wait_until(slice, |l| armed_in(l) || l.fault().is_some())
            .await?;
        if !armed {
            for &(arm, mode) in arms {
                if !links.all_in(arm, Mode::from(mode)) {
                    links.arm(arm, mode);
                }
            }
        }
    }
    links.finish_cycle();
    if let Some(e) = links.fault() {
        links.stop_all();
        return Err(e);
    }
    if !armed {
        let (arm, board, mode) = links
            .boards()
            .iter()
            .find_map(|s| {
                let &(_, want) = arms.iter().find(|(a, _)| *a == s.arm)?;
                let mode = s.mode().unwrap_or(Mode::Stopped);
                (mode != Mode::from(want)).then_some((s.arm, s.board, mode))
            })
            .unwrap_or((arms[0].0, 0, Mode::Stopped));
        links.stop_all();
        return Err(HostError::ArmRefused {
            arm,
            board,
            mode,
            timeout,
        });
    }
    Ok(())
}
