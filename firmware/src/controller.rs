//! The joint controller: link in, servo step, link out. One per board.
//!
//! [`Controller`] owns everything above the current loops: the decoder, the configuration,
//! the mode state machine, the watchdog, fault latching, one [`JointServo`] per joint and the
//! outgoing telemetry. The board feeds it received bytes ([`Controller::receive`]), calls
//! [`Controller::servo_tick`] at the servo rate with each joint's latest
//! [`CurrentFeedback`] and drains [`Controller::transmit`] into its UART / USB.
//!
//! Behaviour before the first accepted Configure: the board answers Hello and Ping, sends
//! Telemetry (with no joint entries, since the angle conversion is not yet known) every tick
//! and Diagnostics every 10 ticks at 1 kHz (or the current-loop rate, if 1 kHz does not divide
//! it), and refuses Arm. No joint parameters are assumed. Arm also needs a Hello whose
//! protocol version and schema hash match ours (the HelloAck always carries ours, so a host
//! can say what differed).
//!
//! Frames are taken when their header's board id is ours or [`BROADCAST_BOARD_ID`]; others
//! are ignored (several boards may share a bus).
//!
//! Settings and calibration: the controller holds the board's [`BoardSettings`] (loaded from
//! its store at boot by the board, [`Controller::with_settings`]) and answers GetSettings;
//! SetSettings and a finished calibration leave a write request
//! ([`Controller::pending_store`]) that the board carries out in the background and confirms
//! with [`Controller::store_finished`], which sends the answer. The id in frame headers is the
//! one the board booted with (a new id takes effect at the next boot). Calibrate is checked
//! here and handed to the board ([`Controller::take_calibration_start`]); while it runs Arm,
//! Configure and SetSettings are refused, and Stop or AbortCalibration ask the board to abort
//! it ([`Controller::calibration_abort_requested`]). Stored settings that were refused at boot
//! ([`SettingsLoad::Refused`]) make Arm refused until valid settings are set.
//!
//! Homing: Home is checked here and started at the next servo tick with fresh angles; the
//! board reports Mode::Homing, runs the search ([`crate::homing`]) on one joint while the
//! others hold, needs no commands meanwhile, and Stops when it ends (Stop aborts it). The
//! whole motor turns it finds are kept per joint until the next boot, across Configure.

use crate::bilateral::{Side, SideState};
use crate::config::{validate, BoardLimits, BOARD_LEVEL};
use crate::current_loop::{CurrentCommand, CurrentFeedback, PowerStage};
use crate::faults::{measurement_fault, motion_fault, output_fault, tracking_fault, BusLimits};
use crate::homing::{self, HomingProgress, HomingSearch};
use crate::link::TxQueue;
use crate::modes::{self, ArmRefusal};
use crate::reference::{CommandError, StreamedReference};
use crate::servo::{JointServo, Law};
use crate::settings;
use crate::telemetry::{LimitAccumulator, StreamSchedule};
use crate::timing::LoopTimer;
use crate::watchdog::Watchdog;
use protocol::{
    ArmMode, BoardConfig, BoardSettings, CalibrationFailure, CalibrationReport, CalibrationRequest,
    CalibrationResult, CalibrationStatus, CalibrationStep, ConfigField, ConfigRejection,
    ConfigureResult, Decoder, Diagnostics, Fault, FaultCode, Frame, HelloAck, HomingFailure,
    HomingReport, HomingRequest, HomingStatus, JointConfig, JointState, LimitFlags, LoopTiming,
    Mode, MotorConfig, Pong, ReferenceMode, RejectReason, SettingsField, SettingsLoad,
    SettingsOutcome, SettingsRejection, SettingsReport, Telemetry, TimeoutAction, ToBoard, ToHost,
    MAX_JOINTS, PROTOCOL_VERSION, SCHEMA_HASH,
};

/// A frame with this board id in its header is for every board.
pub use protocol::BROADCAST_BOARD_ID;

/// Servo rate before any configuration, Hz.
pub const DEFAULT_SERVO_HZ: u32 = 1000;
/// Diagnostics decimation before any configuration, servo ticks.
pub const DEFAULT_DIAGNOSTICS_DECIMATION: u16 = 10;

/// Who the board is: fixed by its firmware build and hardware.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BoardIdentity {
    /// The id of a never-configured board (its factory default); stored settings replace
    /// it (see [`Controller::board_id`]).
    pub board_id: u8,
    /// How many joints this board drives (≤ [`MAX_JOINTS`]).
    pub joint_count: u8,
    /// The current (FOC) loop rate, Hz.
    pub current_loop_hz: u32,
    /// Firmware version, (major, minor, patch).
    pub firmware_version: [u8; 3],
}

/// Counters of things the controller refused, for tests and diagnostics.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RefusalCounters {
    /// Commands with the wrong joint count.
    pub commands_wrong_joint_count: u32,
    /// Commands with a NaN or infinite value.
    pub commands_non_finite: u32,
    /// Arm requests refused.
    pub arms_refused: u32,
    /// Configure messages rejected.
    pub configs_rejected: u32,
    /// Valid frames addressed to another board.
    pub frames_for_other_boards: u32,
}

/// Board-level settings from the accepted configuration (or the defaults).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Settings {
    servo_hz: u32,
    telemetry_decimation: u16,
    diagnostics_decimation: u16,
    watchdog_timeout_ms: u16,
    timeout_action: TimeoutAction,
    reference: ReferenceMode,
    bus: BusLimits,
}

/// Where a calibration is, as the controller sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
enum CalibrationSession {
    Idle,
    /// Accepted, not yet taken by the board.
    Requested(CalibrationRequest),
    /// Taken by the board; `done` has a bit set per joint that finished.
    Running {
        done: u16,
    },
    /// Stop or AbortCalibration arrived while running: the board must abort.
    Aborting,
}

/// What a pending settings write answers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum StoreReason {
    /// A SetSettings: answer with a Settings report.
    Set,
    /// A finished calibration: answer with the joints' Done reports.
    Calibration,
}

/// Whether a Hello has been received and whether it matched.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Handshake {
    None,
    Matched,
    Mismatched,
}

/// The joint controller. See the module documentation.
pub struct Controller {
    identity: BoardIdentity,
    joint_count: usize,
    decoder: Decoder<ToBoard>,
    tx: TxQueue,
    settings: Settings,
    joints: [Option<JointServo>; MAX_JOINTS],
    configured: bool,
    config_generation: u32,
    mode: Mode,
    fault: Fault,
    pending_arm: Option<ArmMode>,
    last_arm_refusal: Option<ArmRefusal>,
    handshake: Handshake,
    watchdog: Watchdog,
    reference: StreamedReference,
    timer: LoopTimer,
    tick: u32,
    last_host_seq: u32,
    limits: LimitAccumulator,
    last_limits: LimitFlags,
    streams: StreamSchedule,
    /// The outgoing Telemetry message, always the Telemetry variant: refilled in place each
    /// time (moving a ~150-byte message per tick costs more than encoding half of it).
    telemetry_msg: ToHost,
    bus_voltage: f32,
    board_temperature: Option<f32>,
    refusals: RefusalCounters,
    board_id: u8,
    board_settings: BoardSettings,
    settings_loaded: SettingsLoad,
    settings_refused: bool,
    pending_store: Option<(BoardSettings, StoreReason)>,
    calibration: CalibrationSession,
    calibration_step: [Option<CalibrationStep>; MAX_JOINTS],
    calibration_done: [Option<CalibrationResult>; MAX_JOINTS],
    /// An accepted Home, started at the next servo tick (with fresh angles).
    pending_home: Option<HomingRequest>,
    /// The running homing search and its joint (Mode::Homing while `Some`).
    homing: Option<(u8, HomingSearch)>,
    /// Whole motor turns homing added to each joint's count; kept across Configure until
    /// the next boot.
    turn_corrections: [i32; MAX_JOINTS],
}

impl Controller {
    /// A controller for a never-configured board `identity` (settings: [`settings::defaults`]
    /// with the identity's id), Stopped and unconfigured.
    pub fn new(identity: BoardIdentity) -> Self {
        let joints = usize::from(identity.joint_count).min(MAX_JOINTS);
        let defaults = settings::defaults(identity.board_id, joints);
        Self::with_settings(identity, defaults, SettingsLoad::NeverConfigured)
    }

    /// A controller for the board `identity` running on `board_settings`, which its store
    /// gave as `loaded` at boot (see [`settings::load`]); the frame id is
    /// `board_settings.board_id`.
    pub fn with_settings(
        identity: BoardIdentity,
        board_settings: BoardSettings,
        loaded: SettingsLoad,
    ) -> Self {
        let joint_count = usize::from(identity.joint_count).min(MAX_JOINTS);
        let servo_hz = if identity.current_loop_hz.is_multiple_of(DEFAULT_SERVO_HZ) {
            DEFAULT_SERVO_HZ
        } else {
            identity.current_loop_hz.max(1)
        };
        let settings = Settings {
            servo_hz,
            telemetry_decimation: 1,
            diagnostics_decimation: DEFAULT_DIAGNOSTICS_DECIMATION,
            watchdog_timeout_ms: 100,
            timeout_action: TimeoutAction {
                damping: 0.0,
                torque_limit: 0.0,
            },
            reference: ReferenceMode::Hold,
            bus: BusLimits { min: 0.0, max: 0.0 },
        };
        Self {
            identity,
            joint_count,
            decoder: Decoder::new(),
            tx: TxQueue::new(),
            settings,
            joints: [None; MAX_JOINTS],
            configured: false,
            config_generation: 0,
            mode: Mode::Stopped,
            fault: Fault::NONE,
            pending_arm: None,
            last_arm_refusal: None,
            handshake: Handshake::None,
            watchdog: Watchdog::new(settings.watchdog_timeout_ms, servo_hz),
            reference: StreamedReference::new(),
            timer: LoopTimer::new(),
            tick: 0,
            last_host_seq: 0,
            limits: LimitAccumulator::default(),
            last_limits: LimitFlags(0),
            streams: StreamSchedule::new(
                settings.telemetry_decimation,
                settings.diagnostics_decimation,
            ),
            telemetry_msg: ToHost::Telemetry(Telemetry {
                tick: 0,
                last_host_seq: 0,
                mode: Mode::Stopped,
                fault: Fault::NONE,
                limits: LimitFlags(0),
                joints: heapless::Vec::new(),
            }),
            bus_voltage: 0.0,
            board_temperature: None,
            refusals: RefusalCounters::default(),
            board_id: board_settings.board_id,
            board_settings,
            settings_loaded: loaded,
            settings_refused: matches!(loaded, SettingsLoad::Refused(_)),
            pending_store: None,
            calibration: CalibrationSession::Idle,
            calibration_step: [None; MAX_JOINTS],
            calibration_done: [None; MAX_JOINTS],
            pending_home: None,
            homing: None,
            turn_corrections: [0; MAX_JOINTS],
        }
    }

    // ----- link in -------------------------------------------------------------------------

    /// Link in: feeds received bytes (any chunking). Complete frames are handled at once:
    /// Hello, Ping and Configure are answered, Stop takes effect, a Command becomes the
    /// reference, and Arm is applied at the start of the next servo tick (with fresh angles).
    pub fn receive(&mut self, bytes: &[u8]) {
        for &b in bytes {
            if let Some(Ok(frame)) = self.decoder.feed(b) {
                self.handle_frame(frame);
            }
        }
    }

    fn handle_frame(&mut self, frame: Frame<ToBoard>) {
        if frame.board_id != self.board_id && frame.board_id != BROADCAST_BOARD_ID {
            self.refusals.frames_for_other_boards =
                self.refusals.frames_for_other_boards.saturating_add(1);
            return;
        }
        self.last_host_seq = frame.seq;
        match frame.msg {
            ToBoard::Hello(hello) => {
                let matched = protocol::is_compatible(hello.protocol_version, hello.schema_hash);
                self.handshake = if matched {
                    Handshake::Matched
                } else {
                    Handshake::Mismatched
                };
                let ack = HelloAck {
                    protocol_version: PROTOCOL_VERSION,
                    schema_hash: SCHEMA_HASH,
                    board_id: self.board_id,
                    joint_count: self.joint_count as u8,
                    firmware_version: self.identity.firmware_version,
                    current_loop_hz: self.identity.current_loop_hz,
                    servo_hz: self.settings.servo_hz,
                    settings: self.settings_loaded,
                };
                self.send(&ToHost::HelloAck(ack));
            }
            ToBoard::Configure(config) => {
                let result = self.configure(&config);
                if result != ConfigureResult::Accepted {
                    self.refusals.configs_rejected =
                        self.refusals.configs_rejected.saturating_add(1);
                }
                self.send(&ToHost::ConfigureResult(result));
            }
            ToBoard::Arm(mode) => self.pending_arm = Some(mode),
            ToBoard::Stop => self.stop(),
            ToBoard::Command(cmd) => match self.reference.update(&cmd, self.joint_count) {
                Ok(()) => self.watchdog.feed(),
                Err(CommandError::JointCount) => {
                    let n = &mut self.refusals.commands_wrong_joint_count;
                    *n = n.saturating_add(1);
                }
                Err(CommandError::NonFinite(joint)) => {
                    self.refusals.commands_non_finite =
                        self.refusals.commands_non_finite.saturating_add(1);
                    if modes::is_energised(self.mode) {
                        self.latch_fault(FaultCode::NonFinite, joint);
                    }
                }
            },
            ToBoard::Ping(nonce) => {
                let tick = self.tick;
                self.send(&ToHost::Pong(Pong { nonce, tick }));
            }
            ToBoard::Calibrate(request) => self.request_calibration(request),
            ToBoard::AbortCalibration => self.abort_calibration(),
            ToBoard::GetSettings => self.send_settings(SettingsOutcome::Read),
            ToBoard::SetSettings(new) => self.set_settings(new),
            ToBoard::Home(request) => self.request_homing(request),
        }
    }

    fn send_settings(&mut self, outcome: SettingsOutcome) {
        let report = SettingsReport {
            loaded: self.settings_loaded,
            outcome,
            settings: self.board_settings.clone(),
        };
        self.send(&ToHost::Settings(report));
    }

    fn busy(&self) -> bool {
        self.mode != Mode::Stopped
            || self.pending_arm.is_some()
            || self.calibration != CalibrationSession::Idle
            || self.pending_store.is_some()
            || self.pending_home.is_some()
    }

    fn set_settings(&mut self, new: BoardSettings) {
        if self.busy() {
            let rejection = SettingsRejection {
                joint: BOARD_LEVEL,
                field: SettingsField::Mode,
                reason: RejectReason::NotStopped,
            };
            return self.send_settings(SettingsOutcome::Rejected(rejection));
        }
        match settings::validate(&new, self.joint_count) {
            Ok(()) => self.pending_store = Some((new, StoreReason::Set)),
            Err(rejection) => self.send_settings(SettingsOutcome::Rejected(rejection)),
        }
    }

    fn calibration_report(&mut self, joint: u8, status: CalibrationStatus) {
        self.send(&ToHost::Calibration(CalibrationReport { joint, status }));
    }

    fn request_calibration(&mut self, request: CalibrationRequest) {
        let failure = if self.busy() {
            Some(CalibrationFailure::NotStopped)
        } else if !self.configured {
            Some(CalibrationFailure::NotConfigured)
        } else {
            let limit = self
                .joints
                .iter()
                .flatten()
                .map(|j| j.config().limits.current_max)
                .fold(f32::INFINITY, |a, b| if b < a { b } else { a });
            let ok = request.current.is_finite() && request.current > 0.0;
            (!ok || request.current > limit).then_some(CalibrationFailure::BadCurrent)
        };
        match failure {
            Some(f) => self.calibration_report(BOARD_LEVEL, CalibrationStatus::Failed(f)),
            None => {
                self.calibration = CalibrationSession::Requested(request);
                self.calibration_step = [None; MAX_JOINTS];
                self.calibration_done = [None; MAX_JOINTS];
            }
        }
    }

    #[inline(never)]
    fn homing_report(&mut self, joint: u8, status: HomingStatus) {
        self.send(&ToHost::Homing(HomingReport { joint, status }));
    }

    /// Checks a Home request; an accepted one starts at the next servo tick.
    #[inline(never)]
    fn request_homing(&mut self, request: HomingRequest) {
        let joint = usize::from(request.joint);
        let valid = joint < self.joint_count
            && self.joints[joint]
                .is_some_and(|servo| homing::request_is_valid(&request.search, servo.config()));
        let failure = if self.busy() {
            Some(HomingFailure::NotStopped)
        } else if !self.configured {
            Some(HomingFailure::NotConfigured)
        } else if !valid {
            Some(HomingFailure::BadRequest)
        } else {
            None
        };
        match failure {
            Some(f) => self.homing_report(BOARD_LEVEL, HomingStatus::Failed(f)),
            None => self.pending_home = Some(request),
        }
    }

    /// Starts the accepted `request` with the angles just measured: every joint holds where
    /// it is, and the requested one searches.
    fn start_homing(&mut self, request: &HomingRequest) {
        let i = usize::from(request.joint);
        let Some(servo) = self.joints[i].filter(|s| s.position_valid()) else {
            let fault = Fault {
                code: FaultCode::EncoderLoss,
                joint: request.joint,
            };
            let status = HomingStatus::Failed(HomingFailure::Fault(fault));
            return self.homing_report(request.joint, status);
        };
        for servo in self.joints.iter_mut().flatten() {
            servo.start_hold();
        }
        let position = servo.state().position;
        let search = HomingSearch::new(
            &request.search,
            servo.config(),
            position,
            self.settings.servo_hz,
        );
        self.homing = Some((request.joint, search));
        self.mode = Mode::Homing;
        self.homing_report(request.joint, HomingStatus::Searching);
    }

    /// One tick of the running search. Once it has finished, its joint's turns are
    /// corrected (or it reports why not) and the board Stops.
    fn homing_tick(&mut self, dt: f32) {
        let Some((joint, search)) = self.homing.as_mut() else {
            return;
        };
        let Some(servo) = self.joints[usize::from(*joint)].as_mut() else {
            return;
        };
        let HomingProgress::Finished(result) = search.step(&servo.state(), servo.units(), dt)
        else {
            return;
        };
        let joint = *joint;
        let status = match result {
            Ok(found) => {
                servo.correct_turns(found.turn_correction);
                self.turn_corrections[usize::from(joint)] = servo.turn_correction();
                HomingStatus::Done(found)
            }
            Err(failure) => HomingStatus::Failed(failure),
        };
        self.homing = None;
        self.mode = Mode::Stopped;
        self.homing_report(joint, status);
    }

    /// Ends the running search, if any, with `status` (Stop, or a fault).
    fn end_homing(&mut self, status: HomingStatus) {
        if let Some((joint, _)) = self.homing.take() {
            self.homing_report(joint, status);
        }
    }

    fn abort_calibration(&mut self) {
        match self.calibration {
            CalibrationSession::Idle | CalibrationSession::Aborting => {}
            CalibrationSession::Requested(_) => {
                self.calibration = CalibrationSession::Idle;
                self.calibration_report(BOARD_LEVEL, CalibrationStatus::Aborted);
            }
            CalibrationSession::Running { .. } => self.calibration = CalibrationSession::Aborting,
        }
    }

    /// Validates and, if valid, applies `config`; the answer to send.
    fn configure(&mut self, config: &BoardConfig) -> ConfigureResult {
        if self.busy() {
            return ConfigureResult::Rejected(ConfigRejection {
                joint: BOARD_LEVEL,
                field: ConfigField::Mode,
                reason: RejectReason::NotStopped,
            });
        }
        let limits = BoardLimits {
            joint_count: self.joint_count as u8,
            current_loop_hz: self.identity.current_loop_hz,
        };
        if let Err(rejection) = validate(config, &limits) {
            return ConfigureResult::Rejected(rejection);
        }
        self.settings = Settings {
            servo_hz: config.servo_hz,
            telemetry_decimation: config.telemetry_decimation,
            diagnostics_decimation: config.diagnostics_decimation,
            watchdog_timeout_ms: config.watchdog_timeout_ms,
            timeout_action: config.timeout_action,
            reference: config.reference,
            bus: BusLimits {
                min: config.bus_voltage_min,
                max: config.bus_voltage_max,
            },
        };
        self.joints = [None; MAX_JOINTS];
        for ((slot, joint), turns) in self
            .joints
            .iter_mut()
            .zip(config.joints.iter())
            .zip(self.turn_corrections)
        {
            *slot = Some(JointServo::new(joint).with_turn_correction(turns));
        }
        self.watchdog = Watchdog::new(config.watchdog_timeout_ms, config.servo_hz);
        self.streams =
            StreamSchedule::new(config.telemetry_decimation, config.diagnostics_decimation);
        self.configured = true;
        self.config_generation = self.config_generation.wrapping_add(1);
        ConfigureResult::Accepted
    }

    fn stop(&mut self) {
        self.abort_calibration();
        self.pending_home = None;
        self.end_homing(HomingStatus::Aborted);
        self.mode = Mode::Stopped;
        self.fault = Fault::NONE;
        self.pending_arm = None;
        self.reference.clear();
    }

    fn latch_fault(&mut self, code: FaultCode, joint: u8) {
        if self.mode != Mode::Fault {
            self.mode = Mode::Fault;
            self.fault = Fault { code, joint };
            self.pending_arm = None;
            self.end_homing(HomingStatus::Failed(HomingFailure::Fault(self.fault)));
        }
    }

    fn send(&mut self, msg: &ToHost) {
        self.tx.push(self.board_id, msg);
    }

    // ----- servo ---------------------------------------------------------------------------

    /// One servo step: takes each joint's latest [`CurrentFeedback`] (a missing entry counts
    /// as a silent encoder) and writes each joint's [`CurrentCommand`] into `out`.
    pub fn servo_tick(&mut self, feedback: &[CurrentFeedback], out: &mut [CurrentCommand]) {
        self.tick = self.tick.wrapping_add(1);
        self.reference.tick();
        let dt = 1.0 / self.settings.servo_hz as f32;
        let missing = CurrentFeedback::default();
        let feedback_of = |i: usize| feedback.get(i).unwrap_or(&missing);

        // 1. Estimation, in every mode.
        for (i, slot) in self.joints.iter_mut().enumerate().take(self.joint_count) {
            if let Some(servo) = slot {
                servo.measure(feedback_of(i), dt);
            }
        }
        if let Some(fb) = feedback.first() {
            self.bus_voltage = fb.bus_voltage;
        }

        // 2. Mode requests.
        if let Some(request) = self.pending_arm.take() {
            self.apply_arm(request);
        }
        if let Some(request) = self.pending_home.take() {
            self.start_homing(&request);
        }
        // A homing search needs no commands (it ends by itself, or by Stop).
        if modes::is_energised(self.mode)
            && !matches!(self.mode, Mode::Timeout | Mode::Homing)
            && self.watchdog.tick()
        {
            self.mode = modes::on_watchdog_expired(self.mode);
        }

        // 3. Faults from the measurements.
        if modes::is_energised(self.mode) {
            if self.timer.take_new_overrun() {
                self.latch_fault(FaultCode::InterruptOverrun, BOARD_LEVEL);
            }
            // Homing finds the angle: the joint limits cannot be judged yet.
            let position_known = self.mode != Mode::Homing;
            for i in 0..self.joint_count {
                let Some(servo) = &self.joints[i] else {
                    continue;
                };
                let cfg = servo.config();
                let fb = feedback_of(i);
                let fault = measurement_fault(fb, &cfg.limits, &self.settings.bus).or_else(|| {
                    let s = servo.state();
                    motion_fault(s.position, s.velocity, &cfg.limits, position_known)
                });
                if let Some(code) = fault {
                    self.latch_fault(code, i as u8);
                    break;
                }
            }
        } else {
            // Overruns while stopped are counted but do not latch later.
            self.timer.take_new_overrun();
        }

        if self.mode == Mode::Homing {
            self.homing_tick(dt);
        }

        // 4. Torque references. Every joint's command starts Off and only a joint whose law
        // drives gets its current.
        let off = CurrentCommand {
            iq_ref: 0.0,
            power: PowerStage::Off,
        };
        out.fill(off);
        let mut flags = 0u16;
        for i in 0..self.joint_count {
            let (law, position_clamped) = self.law_for(i, dt);
            if position_clamped {
                flags |= LimitFlags::POSITION_COMMAND;
            }
            let compensation = self.reference.compensation(i);
            let Some(servo) = self.joints[i].as_mut() else {
                continue;
            };
            let o = servo.output(law, compensation);
            let limits = servo.config().limits;
            if o.torque_clipped {
                flags |= LimitFlags::TORQUE;
            }
            if o.timeout_clipped {
                flags |= LimitFlags::TIMEOUT_TORQUE;
            }
            if feedback_of(i).voltage_limited {
                flags |= LimitFlags::VOLTAGE;
            }
            if o.drive {
                if let Some(slot) = out.get_mut(i) {
                    *slot = CurrentCommand {
                        iq_ref: o.iq_ref,
                        power: PowerStage::Drive,
                    };
                }
            }
            if modes::is_energised(self.mode) {
                let fault = o
                    .tracking_error
                    .and_then(|e| tracking_fault(e, &limits))
                    .or_else(|| output_fault(o.torque, o.iq_ref));
                if let Some(code) = fault {
                    self.latch_fault(code, i as u8);
                }
            }
        }
        // A fault found while computing the outputs turns every joint off this very tick.
        if !modes::is_energised(self.mode) {
            out.fill(off);
        }
        self.limits.add(flags);
        self.last_limits = LimitFlags(flags);

        // 5. Streams.
        let streams = self.streams.tick();
        if streams.telemetry {
            self.send_telemetry();
        }
        if streams.diagnostics {
            let msg = ToHost::Diagnostics(Diagnostics {
                tick: self.tick,
                timing: self.timer.timing(),
                link: self.decoder.counters(),
                bus_voltage: self.bus_voltage,
                board_temperature: self.board_temperature,
            });
            self.send(&msg);
        }
    }

    fn apply_arm(&mut self, request: ArmMode) {
        let hello = self.handshake == Handshake::Matched;
        let decided = if self.calibration != CalibrationSession::Idle {
            Err(ArmRefusal::Calibrating)
        } else if self.mode == Mode::Homing {
            Err(ArmRefusal::Homing)
        } else if self.settings_refused && !modes::is_latched(self.mode) {
            Err(ArmRefusal::SettingsRefused)
        } else {
            modes::arm(self.mode, request, self.configured, hello)
        };
        match decided {
            Ok(mode) => {
                if mode != self.mode || mode == Mode::PositionHold {
                    for servo in self.joints.iter_mut().flatten() {
                        servo.start_hold();
                    }
                }
                self.mode = mode;
                self.watchdog.feed();
                self.last_arm_refusal = None;
            }
            Err(refusal) => {
                self.refusals.arms_refused = self.refusals.arms_refused.saturating_add(1);
                self.last_arm_refusal = Some(refusal);
            }
        }
    }

    /// The law joint `i` runs in the present mode, and whether its commanded position was
    /// clamped into the joint limits.
    fn law_for(&self, i: usize, dt: f32) -> (Law, bool) {
        let Some(servo) = &self.joints[i] else {
            return (Law::Off, false);
        };
        let side = match self.mode {
            Mode::Stopped | Mode::Fault => return (Law::Off, false),
            Mode::PositionHold => return (Law::Hold, false),
            Mode::Homing => {
                // The search's law was set by this tick's `homing_tick`; the others hold.
                let law = match self.homing {
                    Some((joint, search)) if usize::from(joint) == i => search.law(),
                    _ => Law::Hold,
                };
                return (law, false);
            }
            Mode::Timeout => {
                let t = self.settings.timeout_action;
                let law = Law::Damping {
                    damping: t.damping,
                    cap: t.torque_limit,
                };
                return (law, false);
            }
            Mode::Torque => {
                let torque = self
                    .reference
                    .joint(i, ReferenceMode::Hold, dt, 0)
                    .map_or(0.0, |j| j.torque);
                return (Law::Torque { torque }, false);
            }
            Mode::BilateralFollower => Side::Follower,
            Mode::BilateralLeader => Side::Leader,
        };
        let max_age = self.watchdog.timeout_ticks();
        let (other, clamped) = match self
            .reference
            .joint(i, self.settings.reference, dt, max_age)
        {
            Some(j) => {
                let (position, clamped) = servo.clamp_position(j.position);
                let other = SideState {
                    position,
                    velocity: j.velocity,
                    torque: j.torque,
                };
                (other, clamped)
            }
            // No command since Stop: hold where armed, with no force reference.
            None => (
                SideState {
                    position: servo.hold_target(),
                    velocity: 0.0,
                    torque: 0.0,
                },
                false,
            ),
        };
        (Law::Bilateral { side, other }, clamped)
    }

    fn send_telemetry(&mut self) {
        if let ToHost::Telemetry(t) = &mut self.telemetry_msg {
            t.tick = self.tick;
            t.last_host_seq = self.last_host_seq;
            t.mode = self.mode;
            t.fault = self.fault;
            t.limits = self.limits.take();
            t.joints.clear();
            if self.configured {
                for servo in self.joints.iter().take(self.joint_count).flatten() {
                    // Capacity is MAX_JOINTS and joint_count ≤ MAX_JOINTS: push cannot fail.
                    let _ = t.joints.push(servo.telemetry());
                }
            }
        }
        self.tx.push(self.board_id, &self.telemetry_msg);
    }

    // ----- link out, timing, accessors -----------------------------------------------------

    /// Link out: copies pending outgoing frame bytes into `out`; returns how many.
    pub fn transmit(&mut self, out: &mut [u8]) -> usize {
        self.tx.pop_into(out)
    }

    /// Link out without a copy: the oldest outgoing bytes that lie contiguous in the queue,
    /// for a DMA transfer to send from where they are. They stay queued and untouched until
    /// [`Controller::transmit_consume`].
    pub fn transmit_peek(&self) -> &[u8] {
        self.tx.peek()
    }

    /// Drops the oldest `n` outgoing bytes: a transfer of [`Controller::transmit_peek`]'s
    /// bytes has finished.
    pub fn transmit_consume(&mut self, n: usize) {
        self.tx.consume(n);
    }

    /// Outgoing bytes waiting in the queue.
    pub fn transmit_pending(&self) -> usize {
        self.tx.pending()
    }

    /// Outgoing frames dropped because the queue was full.
    pub fn transmit_dropped(&self) -> u32 {
        self.tx.dropped()
    }

    /// Records the cycle counts of the last current-loop interrupt and servo step (0 = not
    /// measured). A current-loop count above the budget (see
    /// [`Controller::set_current_cycle_budget`]) is an interrupt overrun.
    pub fn record_timing(&mut self, current_cycles: u32, servo_cycles: u32) {
        self.timer.record(current_cycles, servo_cycles);
    }

    /// Sets the current-loop period in CPU cycles (0: no cycle-based overrun detection).
    pub fn set_current_cycle_budget(&mut self, cycles: u32) {
        self.timer.set_current_budget(cycles);
    }

    /// Records the board's power-stage temperature, °C (`None`: no sensor or the sensor reads
    /// at a rail), reported in Diagnostics. The over-temperature fault itself comes through
    /// the current loop's feedback (`CurrentFeedback::over_temperature`).
    pub fn set_board_temperature(&mut self, celsius: Option<f32>) {
        self.board_temperature = celsius;
    }

    /// Reports an interrupt overrun the board detected itself; latches InterruptOverrun at
    /// the next servo tick if energised.
    pub fn record_overrun(&mut self) {
        self.timer.record_overrun();
    }

    /// The loop-timing statistics reported in Diagnostics.
    pub fn timing(&self) -> LoopTiming {
        self.timer.timing()
    }

    /// The motor parameters and over-current threshold (A) joint `joint`'s current loop must
    /// be configured with, once a configuration has been accepted.
    pub fn motor_config(&self, joint: usize) -> Option<(MotorConfig, f32)> {
        let servo = self.joints.get(joint)?.as_ref()?;
        let c = servo.config();
        Some((c.motor, c.limits.current_max))
    }

    /// The accepted configuration of joint `joint`.
    pub fn joint_config(&self, joint: usize) -> Option<&JointConfig> {
        Some(self.joints.get(joint)?.as_ref()?.config())
    }

    /// Increments each time a configuration is accepted (boards reconfigure their current
    /// loops when it changes).
    pub fn config_generation(&self) -> u32 {
        self.config_generation
    }

    /// Whether a configuration has been accepted.
    pub fn is_configured(&self) -> bool {
        self.configured
    }

    /// The servo rate in use, Hz.
    pub fn servo_hz(&self) -> u32 {
        self.settings.servo_hz
    }

    /// The board identity this controller was made with.
    pub fn identity(&self) -> &BoardIdentity {
        &self.identity
    }

    /// The present mode.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// The latched fault ([`Fault::NONE`] unless in Fault).
    pub fn fault(&self) -> Fault {
        self.fault
    }

    /// Servo ticks since boot.
    pub fn tick(&self) -> u32 {
        self.tick
    }

    /// The limit flags of the last servo tick.
    pub fn limit_flags(&self) -> LimitFlags {
        self.last_limits
    }

    /// Why the last Arm request was refused (`None` if it was accepted or none came).
    pub fn last_arm_refusal(&self) -> Option<ArmRefusal> {
        self.last_arm_refusal
    }

    /// Whether the last Hello matched our protocol version and schema hash.
    pub fn hello_matched(&self) -> bool {
        self.handshake == Handshake::Matched
    }

    /// What the controller refused so far.
    pub fn refusals(&self) -> RefusalCounters {
        self.refusals
    }

    /// The decoder's frame counters.
    pub fn link_counters(&self) -> protocol::LinkCounters {
        self.decoder.counters()
    }

    /// Joint `joint`'s estimated state (as in telemetry), once configured.
    pub fn joint_state(&self, joint: usize) -> Option<JointState> {
        Some(self.joints.get(joint)?.as_ref()?.telemetry())
    }

    /// Joint `joint`'s servo (observers, hold target), once configured.
    pub fn joint_servo(&self, joint: usize) -> Option<&JointServo> {
        self.joints.get(joint)?.as_ref()
    }

    // ----- settings and calibration (the board's side) -------------------------------------

    /// The id in the frame headers this board sends and accepts (from the settings it
    /// booted with).
    pub fn board_id(&self) -> u8 {
        self.board_id
    }

    /// The settings the board holds now (stored ones or defaults).
    pub fn board_settings(&self) -> &BoardSettings {
        &self.board_settings
    }

    /// What the board's store held at boot.
    pub fn settings_loaded(&self) -> SettingsLoad {
        self.settings_loaded
    }

    /// Settings the board must write to its store (then call
    /// [`Controller::store_finished`]).
    pub fn pending_store(&self) -> Option<&BoardSettings> {
        self.pending_store.as_ref().map(|(s, _)| s)
    }

    /// The board wrote (`ok`) or failed to write the [`Controller::pending_store`] settings:
    /// adopts them if written and sends the answer.
    pub fn store_finished(&mut self, ok: bool) {
        let Some((written, reason)) = self.pending_store.take() else {
            return;
        };
        if ok {
            self.board_settings = written;
            self.settings_refused = false;
        }
        match reason {
            StoreReason::Set => self.send_settings(if ok {
                SettingsOutcome::Written
            } else {
                SettingsOutcome::StoreFailed
            }),
            StoreReason::Calibration => {
                for j in 0..self.joint_count {
                    if let Some(result) = self.calibration_done[j].take() {
                        let status = if ok {
                            CalibrationStatus::Done(result)
                        } else {
                            CalibrationStatus::Failed(CalibrationFailure::StoreFailed)
                        };
                        self.calibration_report(j as u8, status);
                    }
                }
            }
        }
    }

    /// A calibration the board should start now (taken once); `None` if none was asked for.
    pub fn take_calibration_start(&mut self) -> Option<CalibrationRequest> {
        match self.calibration {
            CalibrationSession::Requested(request) => {
                self.calibration = CalibrationSession::Running { done: 0 };
                Some(request)
            }
            _ => None,
        }
    }

    /// For boards that cannot calibrate: refuses a requested calibration with
    /// [`CalibrationFailure::Unsupported`] (call it every servo tick).
    pub fn refuse_calibration(&mut self) {
        if self.take_calibration_start().is_some() {
            self.calibration = CalibrationSession::Idle;
            let failed = CalibrationStatus::Failed(CalibrationFailure::Unsupported);
            self.calibration_report(BOARD_LEVEL, failed);
        }
    }

    /// Whether a calibration is requested, running or aborting (the board drives the
    /// calibrating joints itself meanwhile).
    pub fn is_calibrating(&self) -> bool {
        self.calibration != CalibrationSession::Idle
    }

    /// Whether the running calibration must be aborted (then call
    /// [`Controller::calibration_aborted`]).
    pub fn calibration_abort_requested(&self) -> bool {
        self.calibration == CalibrationSession::Aborting
    }

    /// The board aborted the calibration (power stage off): sends the Aborted report.
    pub fn calibration_aborted(&mut self) {
        if self.calibration != CalibrationSession::Idle {
            self.calibration = CalibrationSession::Idle;
            self.calibration_report(BOARD_LEVEL, CalibrationStatus::Aborted);
        }
    }

    /// Joint `joint`'s calibration is in `step`: reported when the step changes.
    pub fn calibration_progress(&mut self, joint: usize, step: CalibrationStep) {
        if joint < self.joint_count && self.calibration_step[joint] != Some(step) {
            self.calibration_step[joint] = Some(step);
            self.calibration_report(joint as u8, CalibrationStatus::Running(step));
        }
    }

    /// Joint `joint`'s calibration finished with `result`. A success is stored in the
    /// settings (and written, the Done report following the write); a failure is reported
    /// at once. The session ends when every joint finished.
    pub fn calibration_finished(
        &mut self,
        joint: usize,
        result: Result<CalibrationResult, CalibrationFailure>,
    ) {
        let CalibrationSession::Running { done } = self.calibration else {
            return;
        };
        if joint >= self.joint_count {
            return;
        }
        match result {
            Ok(r) => {
                self.calibration_done[joint] = Some(r);
                let mut next = match &self.pending_store {
                    Some((s, _)) => s.clone(),
                    None => self.board_settings.clone(),
                };
                if let Some(j) = next.joints.get_mut(joint) {
                    j.encoder_direction = r.encoder_direction;
                    j.calibration = Some(r);
                }
                self.pending_store = Some((next, StoreReason::Calibration));
            }
            Err(f) => self.calibration_report(joint as u8, CalibrationStatus::Failed(f)),
        }
        let done = done | (1 << joint);
        let all = (1u16 << self.joint_count) - 1;
        self.calibration = if done & all == all {
            CalibrationSession::Idle
        } else {
            CalibrationSession::Running { done }
        };
    }
}
