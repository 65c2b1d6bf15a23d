//! The in-process emulated rig (hil-mock) as a source of board connectors.
//!
//! Each rig board's stream becomes a [`Connector::Streams`]; when a link-loss fault closes a
//! stream, the rig's replacement arrives on the same connector, as a re-plugged cable would.

use crate::link::{ArmSide, BoxIo, Connector};
use hil_mock::rig::{Rig, RigError, RigHandle};
use hil_mock::Arm;
use std::collections::HashMap;
use std::path::Path;

pub use hil_mock::link_faults::LinkFaults;
pub use hil_mock::rig::{Clock, RigOptions};

/// The rig's arm for ours.
pub fn arm_of(arm: Arm) -> ArmSide {
    match arm {
        Arm::Leader => ArmSide::Leader,
        Arm::Follower => ArmSide::Follower,
    }
}

/// A running in-process rig and the connectors of its boards.
pub struct InProcessRig {
    /// The rig (world, outcome, stop).
    pub handle: RigHandle,
    connectors: HashMap<(ArmSide, u8), Connector>,
}

impl InProcessRig {
    /// Builds and starts a rig of `robot` doing `task`.
    pub fn spawn(robot: &Path, task: &Path, options: RigOptions) -> Result<InProcessRig, RigError> {
        InProcessRig::start(Rig::load(robot, task, options)?)
    }

    /// Builds and starts a rig of a loaded `robot` doing a loaded `task` (e.g. a task with
    /// its execution objects, [`hil_mock::task::Task::with_variant`]).
    pub fn spawn_task(
        robot: robot::Robot,
        task: hil_mock::task::Task,
        options: RigOptions,
    ) -> Result<InProcessRig, RigError> {
        InProcessRig::start(Rig::new(robot, task, options)?)
    }

    fn start(rig: Rig) -> Result<InProcessRig, RigError> {
        InProcessRig::from_rig(rig, false)
    }

    /// Starts a built rig; with `ptys` every board is behind a pty (reached as a serial
    /// device, as the `hil-mock` binary offers them), else an in-process stream. Either way
    /// [`InProcessRig::take`] hands out each board's connector.
    pub fn from_rig(rig: Rig, ptys: bool) -> Result<InProcessRig, RigError> {
        if ptys {
            let handle = rig.spawn_ptys()?;
            // A pty ignores the baud rate; the boards' own is as good as any.
            let connectors = handle
                .ptys()
                .iter()
                .map(|p| {
                    let c = Connector::from_port(&p.path, robot::LinkSettings::DEFAULT_BAUD);
                    ((arm_of(p.arm), p.board_id), c)
                })
                .collect();
            return Ok(InProcessRig { handle, connectors });
        }
        let mut handle = rig.spawn_in_process()?;
        let mut connectors = HashMap::new();
        for port in handle.ports() {
            let (tx, connector) = Connector::streams();
            let _ = tx.send(Box::pin(port.stream) as BoxIo);
            let mut replugs = port.replugs;
            tokio::spawn(async move {
                while let Some(s) = replugs.recv().await {
                    if tx.send(Box::pin(s) as BoxIo).is_err() {
                        break;
                    }
                }
            });
            connectors.insert((arm_of(port.arm), port.board_id), connector);
        }
        Ok(InProcessRig { handle, connectors })
    }

    /// Builds and starts a rig of `robot` doing `task` with every board behind a pty; the
    /// boards are then reached as serial devices ([`InProcessRig::pty_paths`], or their
    /// connectors from [`InProcessRig::take`]).
    pub fn spawn_ptys(
        robot: &Path,
        task: &Path,
        options: RigOptions,
    ) -> Result<InProcessRig, RigError> {
        InProcessRig::from_rig(Rig::load(robot, task, options)?, true)
    }

    /// The pty paths of `arm`'s boards, in board-id order (empty for in-process streams).
    pub fn pty_paths(&self, arm: ArmSide) -> Vec<String> {
        let mut p: Vec<(u8, String)> = self
            .handle
            .ptys()
            .iter()
            .filter(|p| arm_of(p.arm) == arm)
            .map(|p| (p.board_id, p.path.clone()))
            .collect();
        p.sort();
        p.into_iter().map(|x| x.1).collect()
    }

    /// Takes the connector of one board (once).
    pub fn take(&mut self, arm: ArmSide, board: u8) -> Result<Connector, String> {
        self.connectors
            .remove(&(arm, board))
            .ok_or_else(|| format!("the rig has no {arm} board {board} (or it was taken already)"))
    }

    /// The success detector's verdict now, as an outcome label (`success` or the reason).
    pub fn outcome_label(&self) -> String {
        match self.handle.outcome() {
            hil_mock::success::Outcome::Success => "success".into(),
            hil_mock::success::Outcome::Failed(f) => format!("failure: {f:?}"),
        }
    }
}

/// Cycle deadline on a lockstep rig that injects link faults (a frame it dropped never
/// comes, and the rig holds its next tick until every armed board is commanded).
pub const LOSSY_LOCKSTEP_DEADLINE: std::time::Duration = std::time::Duration::from_millis(200);

/// Links to every board of both arms of `rig` (all boards on the rig), with the host's
/// cycle options for `robot`'s servo rate and the rig's clock; `deadline` overrides the
/// cycle deadline.
pub fn rig_links(
    robot: &robot::Robot,
    rig: &mut InProcessRig,
    deadline: Option<std::time::Duration>,
) -> Result<crate::pair::PairLinks, crate::setup::SetupError> {
    rig_links_with(robot, rig, |options| {
        if let Some(d) = deadline {
            options.deadline = d;
        }
    })
}

/// As [`rig_links`], with `adjust` applied to the link options (chosen for the rig's clock
/// and faults) before the links are spawned.
pub fn rig_links_with(
    robot: &robot::Robot,
    rig: &mut InProcessRig,
    adjust: impl FnOnce(&mut crate::pair::LinkOptions),
) -> Result<crate::pair::PairLinks, crate::setup::SetupError> {
    let ports = crate::setup::board_ports(
        robot,
        &[ArmSide::Leader, ArmSide::Follower],
        crate::setup::Placement::Rig,
    )?;
    let conns =
        crate::setup::connectors(ports, robot.link.baud, |arm, board| rig.take(arm, board))?;
    let rig_options = rig.handle.options();
    use crate::pair::{LinkClock, LinkOptions};
    let mut options = match rig_options.clock {
        Clock::Lockstep => {
            let mut o = LinkOptions::for_robot(robot, LinkClock::Lockstep);
            if !rig_options.link_faults.is_none() {
                // Frames the rig drops or corrupts on purpose never come: the only wall-clock
                // verdict left on a lockstep rig closes such a cycle.
                o.deadline = LOSSY_LOCKSTEP_DEADLINE;
            }
            o
        }
        Clock::RealTime => LinkOptions::for_robot(robot, LinkClock::RealTime),
    };
    adjust(&mut options);
    Ok(crate::pair::PairLinks::spawn(
        crate::state::ArmLayout::of(robot),
        conns,
        options,
    ))
}
