//! The emulated boards: the real firmware core on emulated motors, coupled to the world.
//!
//! Each robot board ([`robot::Robot::boards`]) becomes one [`EmulatedBoard`] per arm, in one
//! of two forms:
//!
//! - **full electrical** ([`firmware::Board`]`<`[`SimMotor`]`, J>`): every servo period runs
//!   `current_loop_hz / servo_hz` (20) periods of the real FOC current loop against
//!   sim-board's inverter + PMSM model ([`SimMotor::step_electrical`], no mechanics in the
//!   motor: the world integrates the arm, including rotor inertia and joint friction), and
//!   hands the world the mean joint torque of those periods;
//! - **ideal current loop** (a [`Controller`] alone): the FOC is skipped, the q current
//!   follows its reference at once, so the joint torque is `iq_ref·kt·gear·direction`
//!   (Brake: the shorted-winding torque `−gear²·kt²/(1.5·R)·ω`; Off: 0). Much faster, for
//!   tests that need many task runs.
//!
//! Absolute joint angles. The firmware counts motor turns from its first encoder reading
//! (as on hardware), and the host configures each joint's `joint_offset` from the robot file
//! ("joint angle at encoder zero"). So a full-electrical board powers up the way a
//! calibrated real one is used: with every joint at its file `joint_offset` (rotor angle 0,
//! turn 0; the [`SimMotor`] is built with the same `joint_offset`), and the arm is then
//! carried to the task's start pose while the (still unconfigured, unpowered) current loops
//! run and count the turns ([`EmulatedBoard::power_up`]). The host's unmodified
//! `board_configs()` then yields absolute angles, over a pty as in process. A reset board
//! goes through the same power-up at the arm's present pose. The ideal-current-loop form
//! reports the rotor position computed from the true joint angle with the configured
//! `joint_offset`, which is the same thing.
//!
//! Settings and calibration (`ToBoard::GetSettings`/`SetSettings`/`Calibrate`): every board
//! keeps its settings in an in-RAM store for the rig's lifetime; the full-electrical form
//! runs the firmware's calibration on its emulated motor, which needs the arm free to turn
//! (`RigOptions::hold_until_armed` false and, for a leader board, an operator: `hpm calibrate
//! --rig` runs the follower arm unheld), else it ends in `NoMotion`; the ideal form answers
//! Calibrate with `Unsupported`.

use firmware::current_loop::{CurrentCommand, CurrentFeedback, MotorPosition, PowerStage};
use firmware::settings::{self, MemoryStore, SettingsStore, SETTINGS_BLOCK_LEN};
use firmware::{Board, BoardIdentity, Controller, JointUnits};
use protocol::{Mode, MotorConfig};
use robot::{BoardInfo, Robot};
use sim_board::{ParamError, SimMotor, SimMotorParams};

/// Firmware version the emulated boards report.
pub const FIRMWARE_VERSION: [u8; 3] = [0, 1, 0];

/// Largest rotor turn per current-loop period while the arm is carried at power-up, rad
/// (well below π, so the firmware's unwrapping never skips a turn).
const POWER_UP_ROTOR_STEP: f64 = 0.5;

/// One emulated board, seen from the rig.
pub trait EmulatedBoard: Send {
    /// Link in: bytes from the host.
    fn receive(&mut self, bytes: &[u8]);
    /// Link out: pending bytes to the host into `out`; returns how many.
    fn transmit(&mut self, out: &mut [u8]) -> usize;
    /// The firmware's controller.
    fn controller(&self) -> &Controller;
    /// One servo period with the board's joints at `angles` (rad) moving at `velocities`
    /// (rad/s), in the board's joint order; writes each joint's mean motor torque over the
    /// period (N·m) into `torques`.
    fn servo_period(&mut self, angles: &[f64], velocities: &[f64], torques: &mut [f64]);
    /// Power-up with the arm at `angles` (rad): see the module docs.
    fn power_up(&mut self, angles: &[f64]);
    /// Joint `j`'s emulated motor (full electrical form only), for fault plans and checks.
    fn motor_mut(&mut self, j: usize) -> Option<&mut SimMotor>;
    /// Re-seeds the emulated sensors' noise (full electrical form), so that an episode's
    /// noise does not depend on how long the board idled before it.
    fn reseed(&mut self, seed: u64);
    /// Whether this is the ideal-current-loop form.
    fn is_ideal(&self) -> bool;
}

/// Whether a mode is armed in the lockstep sense: energised and expecting a command every
/// tick.
pub fn is_armed(mode: Mode) -> bool {
    matches!(
        mode,
        Mode::PositionHold | Mode::Torque | Mode::BilateralFollower | Mode::BilateralLeader
    )
}

/// How to build boards.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoardBuild {
    /// Current-loop rate, Hz.
    pub current_loop_hz: u32,
    /// Servo rate, Hz.
    pub servo_hz: u32,
    /// Skip the FOC (see the module docs).
    pub ideal_current_loop: bool,
    /// DC bus voltage, V.
    pub bus_voltage: f32,
    /// Longest electrical integration sub-step of the emulated motors, s (`None`: sim-board's
    /// default, 12.5 µs, four per 20 kHz PWM period). It applies only with the power stage
    /// off or a phase open: a driven or braked period is solved exactly in one step.
    pub electrical_substep: Option<f32>,
}

/// The emulated motor parameters of a joint of `robot`: the file's motor (pole pairs, R, L,
/// λ = kt/(1.5·p), gear, direction, offsets), its rotor inertia, the file's bus voltage, and
/// no friction (the world has it); the sensors are sim-board's defaults.
pub fn motor_params(robot: &Robot, joint: usize) -> SimMotorParams {
    let cfg = robot::boards::joint_config(&robot.joints[joint]);
    let mut p = SimMotorParams::matching(&cfg.motor, &cfg.dynamics);
    p.rotor_inertia = robot.joints[joint].motor.rotor_inertia as f32;
    p.viscous = 0.0;
    p.coulomb = 0.0;
    p.static_friction = 0.0;
    p.bus_voltage = robot.boards.bus_voltage as f32;
    p
}

fn file_motor(robot: &Robot, joint: usize) -> MotorConfig {
    robot::boards::joint_config(&robot.joints[joint]).motor
}

/// Builds board `info` of `robot`; `seed` seeds its motors' noise.
pub fn build(
    robot: &Robot,
    info: &BoardInfo,
    build: &BoardBuild,
    seed: u64,
) -> Result<Box<dyn EmulatedBoard>, ParamError> {
    let identity = BoardIdentity {
        board_id: info.id,
        joint_count: info.joints.len() as u8,
        current_loop_hz: build.current_loop_hz,
        firmware_version: FIRMWARE_VERSION,
    };
    macro_rules! sized {
        ($($n:literal)*) => {
            match info.joints.len() {
                $($n => if build.ideal_current_loop {
                    Ok(Box::new(IdealBoard::<$n>::new(robot, info, identity, build)))
                } else {
                    Ok(Box::new(FullBoard::<$n>::new(robot, info, identity, build, seed)?))
                },)*
                // Robot validation keeps a board within protocol::MAX_JOINTS joints.
                _ => Err(ParamError::PolePairs),
            }
        };
    }
    sized!(1 2 3 4 5 6 7 8)
}

/// Seed of joint `j` of a board seeded `seed`.
fn joint_seed(seed: u64, j: usize) -> u64 {
    seed ^ (j as u64 + 1).wrapping_mul(0xd1b5_4a32_d192_ed03)
}

/// The real firmware board on emulated motors.
pub struct FullBoard<const J: usize> {
    board: Board<SimMotor, J>,
    divider: u32,
    dt: f32,
    sums: [f64; J],
}

impl<const J: usize> FullBoard<J> {
    fn new(
        robot: &Robot,
        info: &BoardInfo,
        identity: BoardIdentity,
        build: &BoardBuild,
        seed: u64,
    ) -> Result<Self, ParamError> {
        let mut motors = Vec::with_capacity(J);
        for (j, &joint) in info.joints.iter().enumerate() {
            let mut params = motor_params(robot, joint);
            if let Some(h) = build.electrical_substep {
                params.electrical_max_substep = h;
            }
            motors.push(SimMotor::new(params, joint_seed(seed, j))?);
        }
        let hardware: [SimMotor; J] = motors.try_into().map_err(|_| ParamError::PolePairs)?;
        let divider = (build.current_loop_hz / build.servo_hz.max(1)).max(1);
        Ok(FullBoard {
            board: Board::new(identity, hardware),
            divider,
            dt: 1.0 / build.current_loop_hz as f32,
            sums: [0.0; J],
        })
    }
}

impl<const J: usize> EmulatedBoard for FullBoard<J> {
    fn receive(&mut self, bytes: &[u8]) {
        self.board.receive(bytes);
    }

    fn transmit(&mut self, out: &mut [u8]) -> usize {
        self.board.transmit(out)
    }

    fn controller(&self) -> &Controller {
        self.board.controller()
    }

    fn servo_period(&mut self, angles: &[f64], velocities: &[f64], torques: &mut [f64]) {
        self.sums = [0.0; J];
        for (j, (&angle, &velocity)) in angles.iter().zip(velocities).enumerate() {
            if let Some(m) = self.board.hardware_mut(j) {
                m.set_joint_state(angle, velocity);
            }
        }
        for _ in 0..self.divider {
            self.board.tick();
            for (j, (sum, &velocity)) in self.sums.iter_mut().zip(velocities).enumerate() {
                if let Some(m) = self.board.hardware_mut(j) {
                    let angle = m.joint_angle();
                    *sum += m.step_electrical(self.dt, angle, velocity);
                }
            }
        }
        for (torque, sum) in torques.iter_mut().zip(&self.sums) {
            *torque = sum / self.divider as f64;
        }
    }

    fn power_up(&mut self, angles: &[f64]) {
        // The motors stand at their joint_offset (rotor angle 0); carry them to `angles`.
        let mut steps = 1usize;
        for (j, &target) in angles.iter().enumerate().take(J) {
            if let Some(m) = self.board.hardware(j) {
                let p = m.params();
                let rotor = (target - m.joint_angle()).abs() * p.gear_ratio as f64;
                steps = steps.max((rotor / POWER_UP_ROTOR_STEP).ceil() as usize + 1);
            }
        }
        let start: Vec<f64> = (0..J)
            .map(|j| self.board.hardware(j).map_or(0.0, |m| m.joint_angle()))
            .collect();
        let mut sink = [0u8; 512];
        for k in 1..=steps {
            let s = k as f64 / steps as f64;
            for (j, (&from, &to)) in start.iter().zip(angles).enumerate() {
                if let Some(m) = self.board.hardware_mut(j) {
                    m.set_joint_state(from + (to - from) * s, 0.0);
                }
            }
            self.board.tick();
            // Whatever the board says before the host is there is lost.
            while self.board.transmit(&mut sink) > 0 {}
        }
        // Finish the servo period in progress so the next servo_period starts on a boundary.
        while !self.board.ticks().is_multiple_of(u64::from(self.divider)) {
            self.board.tick();
        }
        while self.board.transmit(&mut sink) > 0 {}
    }

    fn motor_mut(&mut self, j: usize) -> Option<&mut SimMotor> {
        self.board.hardware_mut(j)
    }

    fn reseed(&mut self, seed: u64) {
        for j in 0..J {
            if let Some(m) = self.board.hardware_mut(j) {
                m.reseed(joint_seed(seed, j));
            }
        }
    }

    fn is_ideal(&self) -> bool {
        false
    }
}

/// The firmware's controller with an ideal current loop.
pub struct IdealBoard<const J: usize> {
    controller: Controller,
    store: MemoryStore,
    file_motor: [MotorConfig; J],
    commands: [CurrentCommand; J],
    feedback: [CurrentFeedback; J],
    bus_voltage: f32,
}

impl<const J: usize> IdealBoard<J> {
    fn new(robot: &Robot, info: &BoardInfo, identity: BoardIdentity, build: &BoardBuild) -> Self {
        IdealBoard {
            controller: Controller::new(identity),
            store: MemoryStore::erased(),
            file_motor: core::array::from_fn(|j| file_motor(robot, info.joints[j])),
            commands: [CurrentCommand::default(); J],
            feedback: [CurrentFeedback::default(); J],
            bus_voltage: build.bus_voltage,
        }
    }

    fn motor(&self, j: usize) -> MotorConfig {
        self.controller
            .motor_config(j)
            .map_or(self.file_motor[j], |(m, _)| m)
    }
}

impl<const J: usize> EmulatedBoard for IdealBoard<J> {
    fn receive(&mut self, bytes: &[u8]) {
        self.controller.receive(bytes);
    }

    fn transmit(&mut self, out: &mut [u8]) -> usize {
        self.controller.transmit(out)
    }

    fn controller(&self) -> &Controller {
        &self.controller
    }

    fn servo_period(&mut self, angles: &[f64], velocities: &[f64], torques: &mut [f64]) {
        for (j, &theta) in angles.iter().enumerate().take(J) {
            let units = JointUnits::new(&self.motor(j));
            let (turns, angle) = units.rotor_position(theta as f32);
            let iq = match self.commands[j].power {
                PowerStage::Drive => self.commands[j].iq_ref,
                _ => 0.0,
            };
            self.feedback[j] = CurrentFeedback {
                rotor: Ok(MotorPosition { turns, angle }),
                id: 0.0,
                iq,
                bus_voltage: self.bus_voltage,
                ..CurrentFeedback::default()
            };
        }
        self.controller
            .servo_tick(&self.feedback, &mut self.commands);
        // No current loop, no calibration; settings are kept in RAM as on the full board.
        self.controller.refuse_calibration();
        if let Some(pending) = self.controller.pending_store() {
            let mut block = [0u8; SETTINGS_BLOCK_LEN];
            let ok = settings::encode(pending, J, &mut block).is_ok()
                && self.store.write(&block).is_ok();
            self.controller.store_finished(ok);
        }
        for (j, (torque, &velocity)) in torques.iter_mut().zip(velocities).enumerate().take(J) {
            let m = self.motor(j);
            let units = JointUnits::new(&m);
            *torque = match self.commands[j].power {
                PowerStage::Drive if self.commands[j].iq_ref.is_finite() => {
                    f64::from(units.iq_to_torque(self.commands[j].iq_ref))
                }
                PowerStage::Brake => {
                    let g = f64::from(m.gear_ratio);
                    let kt = f64::from(m.torque_constant);
                    -g * g * kt * kt / (1.5 * f64::from(m.resistance)) * velocity
                }
                _ => 0.0,
            };
        }
    }

    fn power_up(&mut self, _angles: &[f64]) {}

    fn motor_mut(&mut self, _j: usize) -> Option<&mut SimMotor> {
        None
    }

    fn reseed(&mut self, _seed: u64) {}

    fn is_ideal(&self) -> bool {
        true
    }
}
