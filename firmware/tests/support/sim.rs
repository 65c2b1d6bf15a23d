//! A `Board` driving sim-board's `SimMotor` at 20 kHz / 1 kHz, and its host.

use super::{board_config, crane_joint, identity, Host, CRANE_X7};
use firmware::Board;
use protocol::{ArmMode, JointCommand, JointConfig, Mode};
use sim_board::{DelayedPwm, Gravity, SimMotor, SimMotorParams};

/// Current-loop rate, Hz.
pub const CURRENT_HZ: u32 = 20_000;
/// Current-loop period, s.
pub const TS: f32 = 1.0 / CURRENT_HZ as f32;
/// Current-loop bandwidth, rad/s (1 kHz).
pub const CURRENT_BANDWIDTH: f32 = 6283.0;

/// The firmware configuration of CRANE-X7 joint `index` (gains, limits) for the motor of
/// `params` (its torque constant, gear, inductance), with its Coulomb friction model.
pub fn sim_joint_config(index: usize, params: &SimMotorParams) -> JointConfig {
    let mut c = crane_joint(index, params.coulomb);
    c.motor = params.motor_config(CURRENT_BANDWIDTH);
    c.limits.current_max = 15.0;
    c
}

/// A leader command at `position`, rad (no velocity or force).
pub fn at(position: f32) -> JointCommand {
    JointCommand {
        position,
        ..JointCommand::default()
    }
}

/// One board of one joint on a `SimMotor`, and the host talking to it.
pub struct SimRig {
    /// The board under test.
    pub board: Board<DelayedPwm, 1>,
    /// The host.
    pub host: Host,
    /// Gravity amplitude, N·m (the host's compensation is `G·sin θ`).
    pub gravity: f32,
}

impl SimRig {
    /// CRANE-X7 joint `index`: a SimMotor whose link inertia is `inertia_ratio`·Jn, with
    /// viscous friction D, Coulomb `coulomb` (static `1.5·coulomb`), a pendulum load of
    /// `gravity` N·m, starting at `theta0` rad; the board configured and ready to arm.
    pub fn new(
        index: usize,
        inertia_ratio: f32,
        coulomb: f32,
        gravity: f32,
        theta0: f64,
        seed: u64,
    ) -> Self {
        let (jn, d, ..) = CRANE_X7[index];
        let params = SimMotorParams {
            load_inertia: jn * inertia_ratio,
            viscous: d,
            coulomb,
            static_friction: 1.5 * coulomb,
            ..SimMotorParams::default()
        };
        let config = sim_joint_config(index, &params);
        Self::with_motor(params, config, gravity, theta0, seed)
    }

    /// As [`SimRig::new`] with the motor and load given whole, and the board configured
    /// with `config` (see [`sim_joint_config`]).
    pub fn with_motor(
        params: SimMotorParams,
        config: JointConfig,
        gravity: f32,
        theta0: f64,
        seed: u64,
    ) -> Self {
        let mut sim = SimMotor::new(params, seed).expect("valid SimMotor parameters");
        sim.set_gravity(Gravity::Pendulum {
            torque: f64::from(gravity),
            hanging_angle: 0.0,
        });
        sim.set_joint_state(theta0, 0.0);
        let hardware = DelayedPwm::new(sim);
        let mut id = identity(1, 1);
        id.current_loop_hz = CURRENT_HZ;
        let mut board = Board::new(id, [hardware]);
        let mut host = Host::new(1);
        host.open(board.controller_mut(), &board_config(&[config]));
        Self {
            board,
            host,
            gravity,
        }
    }

    /// One current-loop period: board tick, then the motor advances.
    pub fn period(&mut self) {
        self.board.tick();
        if let Some(hw) = self.board.hardware_mut(0) {
            hw.step(TS);
        }
    }

    /// One servo period (20 current-loop periods) after streaming `cmd` with the gravity
    /// compensation computed from the latest telemetry angle.
    pub fn servo_period(&mut self, cmd: JointCommand) {
        let theta = self
            .host
            .telemetry
            .as_ref()
            .and_then(|t| t.joints.first().map(|j| j.position))
            .unwrap_or(0.0);
        let cmd = JointCommand {
            compensation_torque: self.gravity * theta.sin(),
            ..cmd
        };
        self.host.command(self.board.controller_mut(), &[cmd]);
        for _ in 0..self.board.divider() {
            self.period();
        }
        self.host.poll(self.board.controller_mut());
    }

    /// Boots the board for 10 servo periods with the leader at `position` (rad), arms it as
    /// a bilateral follower and holds that leader for 300 more (settled, gains ramped in).
    pub fn settle_as_follower(&mut self, position: f32) {
        for _ in 0..10 {
            self.servo_period(at(position));
        }
        self.host
            .arm(self.board.controller_mut(), ArmMode::BilateralFollower);
        for _ in 0..300 {
            self.servo_period(at(position));
        }
        assert_eq!(self.board.controller().mode(), Mode::BilateralFollower);
    }

    /// The true joint angle, rad.
    pub fn theta(&self) -> f32 {
        self.board
            .hardware(0)
            .map_or(f32::NAN, |h| h.sim().joint_angle() as f32)
    }
}
