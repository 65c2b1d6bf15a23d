//! The rig's deterministic core: both arms' emulated boards and the world, stepped one
//! servo tick at a time, with no transport and no clock. [`RigCore::step`] is everything
//! the rig simulates in one tick; the run loop (`run.rs`) feeds it bytes and paces it.

use protocol::Mode;
use robot::{BoardInfo, Robot};

use crate::boards::{self, BoardBuild, EmulatedBoard};
use crate::operator::Operator;
use crate::success::{Outcome, SuccessDetector};
use crate::task::Task;
use crate::world::{Arm, World};

use super::{RigError, RigOptions};

/// One emulated board of one arm.
pub struct BoardSlot {
    /// The arm.
    pub arm: Arm,
    /// Id, port and joints (indices into the robot's joints, in board order).
    pub info: BoardInfo,
    board: Box<dyn EmulatedBoard>,
    powered: bool,
    seed: u64,
    angles: Vec<f64>,
    velocities: Vec<f64>,
    torques: Vec<f64>,
}

impl BoardSlot {
    /// The board's firmware (its controller), or `None` while it is powered off.
    pub fn board(&self) -> Option<&dyn EmulatedBoard> {
        self.powered.then_some(self.board.as_ref())
    }

    /// The board's firmware, mutable (fault plans on its motors), `None` while powered off.
    pub fn board_mut(&mut self) -> Option<&mut (dyn EmulatedBoard + 'static)> {
        if self.powered {
            Some(self.board.as_mut())
        } else {
            None
        }
    }

    /// The board's mode (`None` while powered off).
    pub fn mode(&self) -> Option<Mode> {
        self.board().map(|b| b.controller().mode())
    }

    /// Energised and expecting a command every tick.
    pub fn is_armed(&self) -> bool {
        self.mode().is_some_and(boards::is_armed)
    }
}

/// One recorded instant of an episode (see [`RigOptions::record_every`]).
#[derive(Debug, Clone, PartialEq)]
pub struct TrajectorySample {
    /// Episode time, s.
    pub time: f64,
    /// Leader joint angles, rad.
    pub leader: Vec<f64>,
    /// Follower joint angles, rad.
    pub follower: Vec<f64>,
    /// Object centres, m.
    pub objects: Vec<[f64; 3]>,
}

/// Both arms, their boards, the operator and the success detector.
pub struct RigCore {
    robot: Robot,
    task: Task,
    world: World,
    operator: Operator,
    detector: SuccessDetector,
    slots: Vec<BoardSlot>,
    build: BoardBuild,
    dt: f64,
    tick: u64,
    hold_until_armed: bool,
    operator_on: bool,
    started_at: Option<u64>,
    motor: [Vec<f64>; 2],
    leader_total: Vec<f64>,
    record_every: u32,
    trajectory: Vec<TrajectorySample>,
    timing: StepTiming,
}

/// Where [`RigCore::step`] spent its time, wall seconds.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StepTiming {
    /// In the boards' servo periods (firmware current loops + servo, motor emulation).
    pub boards: f64,
    /// In the world (both arms' dynamics, contacts, operator, success detector).
    pub world: f64,
}

/// A seed for one board: the rig seed mixed with the arm and the board id.
fn board_seed(seed: u64, arm: Arm, id: u8) -> u64 {
    let a = match arm {
        Arm::Leader => 1u64,
        Arm::Follower => 2,
    };
    let x = seed ^ (a << 40 | u64::from(id) << 8).wrapping_mul(0x9e37_79b9_7f4a_7c15);
    x.rotate_left(17).wrapping_mul(0xbf58_476d_1ce4_e5b9)
}

impl RigCore {
    /// Builds the world at the task's start pose and every board of both arms, powered up
    /// there (see [`crate::boards`]).
    pub fn new(robot: Robot, task: Task, options: &RigOptions) -> Result<RigCore, RigError> {
        let world = World::new(&robot, &task, options.seed)?;
        let operator = Operator::new(&robot, &task, options.seed).ok_or_else(|| {
            RigError::Robot(format!(
                "{}: the rig needs a robot with a gripper",
                robot.source
            ))
        })?;
        let detector = SuccessDetector::new(&task);
        let build = BoardBuild {
            current_loop_hz: options.current_loop_hz,
            servo_hz: robot.boards.servo_hz,
            ideal_current_loop: options.ideal_current_loop,
            bus_voltage: robot.boards.bus_voltage as f32,
            electrical_substep: options.electrical_substep,
        };
        if !build.current_loop_hz.is_multiple_of(build.servo_hz.max(1)) {
            return Err(RigError::Options(format!(
                "current_loop_hz = {} is not a multiple of {}: boards.servo_hz = {}",
                build.current_loop_hz, robot.source, build.servo_hz
            )));
        }
        let mut slots = Vec::new();
        for arm in [Arm::Leader, Arm::Follower] {
            for info in robot.boards() {
                let seed = board_seed(options.seed, arm, info.id);
                let board = boards::build(&robot, &info, &build, seed).map_err(|e| {
                    RigError::Robot(format!(
                        "{}: board {} motor parameters: {e}",
                        robot.source, info.id
                    ))
                })?;
                let n = info.joints.len();
                slots.push(BoardSlot {
                    arm,
                    info,
                    board,
                    powered: true,
                    seed,
                    angles: vec![0.0; n],
                    velocities: vec![0.0; n],
                    torques: vec![0.0; n],
                });
            }
        }
        let n = robot.joints.len();
        let mut core = RigCore {
            dt: 1.0 / f64::from(robot.boards.servo_hz),
            robot,
            task,
            world,
            operator,
            detector,
            slots,
            build,
            tick: 0,
            hold_until_armed: options.hold_until_armed,
            operator_on: options.operator,
            started_at: None,
            motor: [vec![0.0; n], vec![0.0; n]],
            leader_total: vec![0.0; n],
            record_every: options.record_every,
            trajectory: Vec::new(),
            timing: StepTiming::default(),
        };
        for i in 0..core.slots.len() {
            core.power_up(i);
        }
        Ok(core)
    }

    fn power_up(&mut self, i: usize) {
        let slot = &mut self.slots[i];
        let q = self.world.positions(slot.arm);
        let angles: Vec<f64> = slot.info.joints.iter().map(|&j| q[j]).collect();
        slot.board.power_up(&angles);
    }

    /// Servo period, s.
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// Servo ticks simulated.
    pub fn tick(&self) -> u64 {
        self.tick
    }

    /// The robot.
    pub fn robot(&self) -> &Robot {
        &self.robot
    }

    /// The task.
    pub fn task(&self) -> &Task {
        &self.task
    }

    /// The world.
    pub fn world(&self) -> &World {
        &self.world
    }

    /// The world, mutable (tests: place objects, push arms).
    pub fn world_mut(&mut self) -> &mut World {
        &mut self.world
    }

    /// The operator.
    pub fn operator(&self) -> &Operator {
        &self.operator
    }

    /// Every board, leader arm first, each arm in board-id order.
    pub fn slots(&self) -> &[BoardSlot] {
        &self.slots
    }

    /// Every board, mutable.
    pub fn slots_mut(&mut self) -> &mut [BoardSlot] {
        &mut self.slots
    }

    /// How the boards were built.
    pub fn build(&self) -> &BoardBuild {
        &self.build
    }

    /// Whether the episode runs: every board was armed once (or holding is off). Until then
    /// both arms are held at the start pose and the operator's script waits.
    pub fn episode_started(&self) -> bool {
        self.started_at.is_some()
    }

    /// The tick at which the episode started.
    pub fn episode_start_tick(&self) -> Option<u64> {
        self.started_at
    }

    /// Episode time (the world's time), s.
    pub fn episode_time(&self) -> f64 {
        self.world.time()
    }

    /// Whether the episode has run for the task's whole duration.
    pub fn episode_finished(&self) -> bool {
        self.world.time() >= self.task.duration - 0.5 * self.dt
    }

    /// The success detector's verdict on the world as it is now.
    pub fn outcome(&self) -> Outcome {
        self.detector.verdict(&self.world)
    }

    /// Bytes from the host for board `i` (delivered now).
    pub fn receive(&mut self, i: usize, bytes: &[u8]) {
        if let Some(b) = self.slots.get_mut(i).and_then(|s| s.board_mut()) {
            b.receive(bytes);
        }
    }

    /// Bytes board `i` sends to the host; returns how many were written into `out`.
    pub fn transmit(&mut self, i: usize, out: &mut [u8]) -> usize {
        match self.slots.get_mut(i).and_then(|s| s.board_mut()) {
            Some(b) => b.transmit(out),
            None => 0,
        }
    }

    /// Cuts board `i`'s power: no torque, no link, its state is lost.
    pub fn power_off(&mut self, i: usize) {
        if let Some(s) = self.slots.get_mut(i) {
            s.powered = false;
        }
    }

    /// Powers board `i` on again: fresh firmware, power-up at the arm's present pose.
    pub fn power_on(&mut self, i: usize) -> Result<(), RigError> {
        let Some(s) = self.slots.get(i) else {
            return Ok(());
        };
        let board = boards::build(&self.robot, &s.info, &self.build, s.seed ^ self.tick)
            .map_err(|e| RigError::Robot(format!("board {}: {e}", s.info.id)))?;
        let s = &mut self.slots[i];
        s.board = board;
        s.powered = true;
        self.power_up(i);
        Ok(())
    }

    /// One servo tick: every board runs one servo period (its current loops included) at
    /// the present joint states, then — once the episode runs — the world integrates both
    /// arms one servo period under the motor torques and the operator's hand.
    pub fn step(&mut self) {
        let start = std::time::Instant::now();
        if self.started_at.is_none() {
            // Before the episode the number of idle ticks depends on the host's timing; the
            // tick in which boards get armed must not depend on it, so every idle tick draws
            // its sensor noise from the same seeds.
            self.reseed_boards();
        }
        for t in &mut self.motor {
            t.iter_mut().for_each(|x| *x = 0.0);
        }
        for slot in &mut self.slots {
            let a = match slot.arm {
                Arm::Leader => 0,
                Arm::Follower => 1,
            };
            if !slot.powered {
                continue;
            }
            let q = self.world.positions(slot.arm);
            let qd = self.world.velocities(slot.arm);
            for (k, &j) in slot.info.joints.iter().enumerate() {
                slot.angles[k] = q[j];
                slot.velocities[k] = qd[j];
            }
            slot.board
                .servo_period(&slot.angles, &slot.velocities, &mut slot.torques);
            for (k, &j) in slot.info.joints.iter().enumerate() {
                self.motor[a][j] = slot.torques[k];
            }
        }
        let boards_done = std::time::Instant::now();
        self.timing.boards += (boards_done - start).as_secs_f64();
        if self.started_at.is_some() {
            if self.operator_on {
                let t = self.world.time();
                let hand = self.operator.hand_torques(
                    t,
                    self.world.positions(Arm::Leader),
                    self.world.velocities(Arm::Leader),
                );
                for ((total, m), h) in self.leader_total.iter_mut().zip(&self.motor[0]).zip(hand) {
                    *total = m + h;
                }
            } else {
                self.leader_total.copy_from_slice(&self.motor[0]);
            }
            self.world.step(self.dt, &self.leader_total, &self.motor[1]);
            if !self.operator_on {
                // Autonomous: nobody holds the leader; keep it parked at the start pose.
                self.world.park(Arm::Leader);
            }
            self.detector.observe(&self.world);
            let ticks = (self.world.time() / self.dt).round() as u64;
            if self.record_every > 0 && ticks.is_multiple_of(u64::from(self.record_every)) {
                let w = &self.world;
                self.trajectory.push(TrajectorySample {
                    time: w.time(),
                    leader: w.positions(Arm::Leader).to_vec(),
                    follower: w.positions(Arm::Follower).to_vec(),
                    objects: w.objects().iter().map(|o| o.position.into()).collect(),
                });
            }
        }
        self.timing.world += boards_done.elapsed().as_secs_f64();
        self.tick += 1;
        if self.started_at.is_none()
            && (!self.hold_until_armed
                || self
                    .slots
                    .iter()
                    .filter(|s| self.operator_on || s.arm == Arm::Follower)
                    .all(BoardSlot::is_armed))
        {
            self.started_at = Some(self.tick);
            self.reseed_boards();
        }
    }

    /// Restarts every board's sensor noise from its episode seed.
    fn reseed_boards(&mut self) {
        for s in &mut self.slots {
            s.board.reseed(s.seed ^ 0x5eed);
        }
    }

    /// Wall time spent in [`RigCore::step`] so far, by part.
    pub fn timing(&self) -> StepTiming {
        self.timing
    }

    /// The recorded trajectory (see [`RigOptions::record_every`]).
    pub fn trajectory(&self) -> &[TrajectorySample] {
        &self.trajectory
    }

    /// The motor torques of the last tick, N·m, indexed like the robot's joints.
    pub fn motor_torques(&self, arm: Arm) -> &[f64] {
        match arm {
            Arm::Leader => &self.motor[0],
            Arm::Follower => &self.motor[1],
        }
    }
}
