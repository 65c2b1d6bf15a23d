//! Calibration and stored settings over the link, on `Board` driving sim-board's `SimMotor`
//! at 20 kHz: a calibration started, aborted by Stop, refused, and completed (finding the
//! motor's true offsets, R, L and encoder offset); settings written, surviving a reset; an
//! invalid stored block refused and reported.

mod support;

use firmware::calibration::{Calibration, Progress, INDEX_SEARCH_TURNS, RAMP_S, SWEEP_S};
use firmware::hardware::{BusVoltage, CurrentSense, Encoder, EncoderError, GateDriver, PhasePwm};
use firmware::modes::ArmRefusal;
use firmware::settings::{self, MemoryStore, SETTINGS_BLOCK_LEN};
use firmware::Board;
use protocol::{
    ArmMode, BoardSettings, CalibrationFailure, CalibrationRequest, CalibrationResult,
    CalibrationStatus, CalibrationStep, Hello, Mode, RejectReason, SettingsFault, SettingsField,
    SettingsLoad, SettingsOutcome, SettingsRejection, ToBoard, ToHost, PROTOCOL_VERSION,
    SCHEMA_HASH,
};
use sim_board::{DelayedPwm, IndexedEncoder, SimMotor, SimMotorParams, StageState};
use support::sim::{sim_joint_config, CURRENT_HZ, TS};
use support::{board_config, identity, Host};

/// The motor as it really is: offsets, resistance, inductance and encoder offset differ
/// from what the Configure claims (see [`configured`]).
fn true_motor() -> SimMotorParams {
    SimMotorParams {
        resistance: 0.5,
        inductance: 0.3e-3,
        encoder_offset: 1.0,
        adc_offset: [0.12, -0.07, 0.03],
        ..SimMotorParams::default()
    }
}

/// What the host configures: the nominal datasheet motor (R 0.6 Ω, L 0.4 mH, offset 0).
fn configured() -> protocol::BoardConfig {
    let mut joint = sim_joint_config(3, &true_motor());
    joint.motor.resistance = 0.6;
    joint.motor.inductance = 0.4e-3;
    joint.motor.encoder_offset = 0.0;
    board_config(&[joint])
}

struct Bench {
    board: Board<DelayedPwm, 1, MemoryStore>,
    host: Host,
}

fn hardware(params: SimMotorParams) -> DelayedPwm {
    DelayedPwm::new(SimMotor::new(params, 7).expect("valid SimMotor parameters"))
}

fn board_identity() -> firmware::BoardIdentity {
    let mut id = identity(1, 1);
    id.current_loop_hz = CURRENT_HZ;
    id
}

impl Bench {
    /// Boots a board on `store` and says Hello to it as board `id`.
    fn boot(hw: DelayedPwm, store: MemoryStore, id: u8) -> Self {
        let board = Board::with_store(board_identity(), [hw], store);
        let mut bench = Self {
            board,
            host: Host::new(id),
        };
        bench.send(&ToBoard::Hello(Hello {
            protocol_version: PROTOCOL_VERSION,
            schema_hash: SCHEMA_HASH,
        }));
        bench
    }

    fn configured(store: MemoryStore) -> Self {
        let mut bench = Self::boot(hardware(true_motor()), store, 1);
        let c = bench.board.controller_mut();
        bench.host.open(c, &configured());
        bench.host.inbox.clear();
        bench
    }

    fn send(&mut self, msg: &ToBoard) {
        self.host.send(self.board.controller_mut(), msg);
    }

    /// `n` current-loop periods (the motor advancing after each), polling the link.
    fn run(&mut self, n: u32) {
        for k in 0..n {
            self.board.tick();
            if let Some(hw) = self.board.hardware_mut(0) {
                hw.step(TS);
            }
            if k % 20 == 19 {
                self.host.poll(self.board.controller_mut());
            }
        }
        self.host.poll(self.board.controller_mut());
    }

    fn seconds(&mut self, s: f32) {
        self.run((s * CURRENT_HZ as f32) as u32);
    }

    fn calibration_reports(&self) -> Vec<(u8, CalibrationStatus)> {
        self.host
            .inbox
            .iter()
            .filter_map(|m| match m {
                ToHost::Calibration(r) => Some((r.joint, r.status)),
                _ => None,
            })
            .collect()
    }

    fn last_settings_report(&self) -> Option<protocol::SettingsReport> {
        self.host.inbox.iter().rev().find_map(|m| match m {
            ToHost::Settings(r) => Some(r.clone()),
            _ => None,
        })
    }

    fn hello_ack(&self) -> Option<protocol::HelloAck> {
        self.host.inbox.iter().rev().find_map(|m| match m {
            ToHost::HelloAck(a) => Some(*a),
            _ => None,
        })
    }

    fn stage(&self) -> StageState {
        self.board
            .hardware(0)
            .map_or(StageState::Off, |h| h.sim().stage())
    }
}

fn circular_error(a: f32, b: f32) -> f32 {
    let d = (a - b).rem_euclid(core::f32::consts::TAU);
    d.min(core::f32::consts::TAU - d)
}

fn calibrate(bench: &mut Bench) -> CalibrationResult {
    bench.send(&ToBoard::Calibrate(CalibrationRequest { current: 3.0 }));
    bench.seconds(2.0);
    let reports = bench.calibration_reports();
    println!("calibration reports: {reports:?}");
    let steps: Vec<CalibrationStep> = reports
        .iter()
        .filter_map(|(_, s)| match s {
            CalibrationStatus::Running(step) => Some(*step),
            _ => None,
        })
        .collect();
    assert_eq!(
        steps,
        [
            CalibrationStep::CurrentOffsets,
            CalibrationStep::Resistance,
            CalibrationStep::Encoder,
            CalibrationStep::Inductance
        ]
    );
    match reports.last() {
        Some((0, CalibrationStatus::Done(r))) => *r,
        other => panic!("no Done report for joint 0: {other:?}"),
    }
}

#[test]
fn a_calibration_over_the_link_finds_the_true_motor_and_is_stored() {
    let mut bench = Bench::configured(MemoryStore::erased());
    let r = calibrate(&mut bench);
    let truth = true_motor();
    println!(
        "calibrated: offsets {:?} (true {:?}), R {:.4} Ω (0.5), L {:.3e} H (3e-4), encoder \
         offset {:.4} rad (1.0), direction {}",
        r.current_offsets,
        truth.adc_offset,
        r.resistance,
        r.inductance,
        r.encoder_offset,
        r.encoder_direction
    );
    for (got, want) in r.current_offsets.iter().zip(truth.adc_offset) {
        assert!((got - want).abs() < 0.02, "offset {got} vs {want}");
    }
    assert!((r.resistance - 0.5).abs() < 0.05, "R {}", r.resistance);
    assert!(
        (r.inductance - 0.3e-3).abs() < 0.06e-3,
        "L {}",
        r.inductance
    );
    assert!(
        circular_error(r.encoder_offset, 1.0) < 0.05,
        "{}",
        r.encoder_offset
    );
    assert_eq!(r.encoder_direction, 1);
    assert_eq!(
        bench.stage(),
        StageState::Off,
        "power off after the calibration"
    );
    // Stored: the store was written once and holds the result.
    assert_eq!(bench.board.store().writes, 1);
    let mut store = bench.board.store().clone();
    let (stored, loaded) = settings::load(&mut store, 1, 1);
    assert_eq!(loaded, SettingsLoad::Stored);
    assert_eq!(stored.joints[0].calibration, Some(r));
    // The next Configure uses it: the corrected offsets are applied and the joint holds.
    let c = bench.board.controller_mut();
    bench.host.open(c, &configured());
    bench.run(20);
    let correction = bench.board.correction(0).expect("one joint");
    assert_eq!(correction.offsets, r.current_offsets);
    let c = bench.board.controller_mut();
    bench.host.arm(c, ArmMode::PositionHold);
    for _ in 0..300 {
        let c = bench.board.controller_mut();
        bench.host.command(c, &[protocol::JointCommand::default()]);
        bench.run(20);
    }
    assert_eq!(bench.board.controller().mode(), Mode::PositionHold);
}

/// The sim motor with its encoder wired backwards (reads `TAU − angle`).
struct Reversed(DelayedPwm);

impl PhasePwm for Reversed {
    const DUTY_MAX: f32 = DelayedPwm::DUTY_MAX;
    fn set_duties(&mut self, duties: [f32; 3]) {
        self.0.set_duties(duties)
    }
    fn enable(&mut self) {
        self.0.enable()
    }
    fn disable(&mut self) {
        self.0.disable()
    }
    fn brake(&mut self) {
        self.0.brake()
    }
    fn is_enabled(&self) -> bool {
        self.0.is_enabled()
    }
}
impl CurrentSense for Reversed {
    fn phase_currents(&mut self) -> [f32; 3] {
        self.0.phase_currents()
    }
}
impl BusVoltage for Reversed {
    fn bus_voltage(&mut self) -> f32 {
        self.0.bus_voltage()
    }
}
impl Encoder for Reversed {
    fn angle(&mut self) -> Result<f32, EncoderError> {
        self.0
            .angle()
            .map(|a| (core::f32::consts::TAU - a) % core::f32::consts::TAU)
    }
}
impl GateDriver for Reversed {
    fn fault(&mut self) -> bool {
        self.0.fault()
    }
}

#[test]
fn a_reversed_encoder_is_found_stored_and_corrected_at_the_next_configure() {
    let mut board = Board::new(board_identity(), [Reversed(hardware(true_motor()))]);
    let mut host = Host::new(1);
    host.open(board.controller_mut(), &configured());
    host.send(
        board.controller_mut(),
        &ToBoard::Calibrate(CalibrationRequest { current: 3.0 }),
    );
    let run = |board: &mut Board<Reversed, 1>, host: &mut Host, n: u32| {
        for _ in 0..n {
            board.tick();
            if let Some(hw) = board.hardware_mut(0) {
                hw.0.step(TS);
            }
        }
        host.poll(board.controller_mut());
    };
    for _ in 0..2000 {
        run(&mut board, &mut host, 20);
    }
    let done = host.inbox.iter().find_map(|m| match m {
        ToHost::Calibration(protocol::CalibrationReport {
            status: CalibrationStatus::Done(r),
            ..
        }) => Some(*r),
        _ => None,
    });
    let r = done.expect("the calibration finished");
    println!("reversed encoder: {r:?}");
    assert_eq!(r.encoder_direction, -1);
    // Seen through the reversed reading θ' = 2π − θ: electrical = 7·θ + 1 = −7·θ' + 1, so
    // with the direction corrected back the offset is the true one again.
    assert!(
        circular_error(r.encoder_offset, 1.0) < 0.05,
        "{}",
        r.encoder_offset
    );
    let stored = board.controller().board_settings().joints[0];
    assert_eq!(stored.encoder_direction, -1);
    // Next Configure: the encoder is read corrected and the joint holds position.
    host.open(board.controller_mut(), &configured());
    run(&mut board, &mut host, 20);
    assert_eq!(board.correction(0).map(|c| c.reversed), Some(true));
    host.arm(board.controller_mut(), ArmMode::PositionHold);
    let start = board.hardware(0).map_or(0.0, |h| h.0.sim().joint_angle());
    for _ in 0..500 {
        host.command(board.controller_mut(), &[protocol::JointCommand::default()]);
        run(&mut board, &mut host, 20);
    }
    let end = board.hardware(0).map_or(0.0, |h| h.0.sim().joint_angle());
    assert_eq!(board.controller().mode(), Mode::PositionHold);
    assert!((end - start).abs() < 0.01, "held: {start} → {end}");
}

#[test]
fn stop_aborts_a_running_calibration_and_nothing_is_stored() {
    let mut bench = Bench::configured(MemoryStore::erased());
    bench.send(&ToBoard::Calibrate(CalibrationRequest { current: 3.0 }));
    bench.seconds(0.2);
    assert_eq!(
        bench.stage(),
        StageState::Drive,
        "the resistance step drives"
    );
    assert!(bench.board.controller().is_calibrating());
    // Arm and Configure are refused meanwhile.
    let c = bench.board.controller_mut();
    bench.host.arm(c, ArmMode::PositionHold);
    bench.run(40);
    assert_eq!(
        bench.board.controller().last_arm_refusal(),
        Some(ArmRefusal::Calibrating)
    );
    bench.send(&ToBoard::Stop);
    bench.run(2);
    assert_eq!(
        bench.stage(),
        StageState::Off,
        "Stop turned the power stage off"
    );
    assert!(!bench.board.controller().is_calibrating());
    let reports = bench.calibration_reports();
    assert_eq!(
        reports.last(),
        Some(&(255, CalibrationStatus::Aborted)),
        "{reports:?}"
    );
    assert!(!reports
        .iter()
        .any(|(_, s)| matches!(s, CalibrationStatus::Done(_))));
    assert_eq!(bench.board.store().writes, 0);
    // AbortCalibration does the same, and a new calibration can start after either.
    bench.host.inbox.clear();
    bench.send(&ToBoard::Calibrate(CalibrationRequest { current: 3.0 }));
    bench.seconds(0.05);
    bench.send(&ToBoard::AbortCalibration);
    bench.run(2);
    assert_eq!(bench.stage(), StageState::Off);
    assert_eq!(
        bench.calibration_reports().first(),
        Some(&(
            0,
            CalibrationStatus::Running(CalibrationStep::CurrentOffsets)
        ))
    );
    assert_eq!(
        bench.calibration_reports().last(),
        Some(&(255, CalibrationStatus::Aborted))
    );
}

#[test]
fn a_calibration_is_refused_unconfigured_with_a_bad_current_or_while_armed() {
    let mut bench = Bench::boot(hardware(true_motor()), MemoryStore::erased(), 1);
    bench.send(&ToBoard::Calibrate(CalibrationRequest { current: 3.0 }));
    bench.run(2);
    let failed = |f| (255, CalibrationStatus::Failed(f));
    assert_eq!(
        bench.calibration_reports().last(),
        Some(&failed(CalibrationFailure::NotConfigured))
    );
    let mut bench = Bench::configured(MemoryStore::erased());
    for current in [f32::NAN, -1.0, 0.0, 1000.0] {
        bench.send(&ToBoard::Calibrate(CalibrationRequest { current }));
        bench.run(2);
        assert_eq!(
            bench.calibration_reports().last(),
            Some(&failed(CalibrationFailure::BadCurrent)),
            "{current} A"
        );
    }
    let c = bench.board.controller_mut();
    bench.host.arm(c, ArmMode::PositionHold);
    bench.run(40);
    assert_eq!(bench.board.controller().mode(), Mode::PositionHold);
    bench.send(&ToBoard::Calibrate(CalibrationRequest { current: 3.0 }));
    bench.run(2);
    assert_eq!(
        bench.calibration_reports().last(),
        Some(&failed(CalibrationFailure::NotStopped))
    );
    assert!(!bench.board.controller().is_calibrating());
}

fn new_settings() -> BoardSettings {
    let mut s = settings::defaults(5, 1);
    s.baud = 3_000_000;
    s.joints[0].encoder_counts = 2048;
    s
}

#[test]
fn settings_set_over_the_link_survive_a_reset() {
    let mut bench = Bench::boot(hardware(true_motor()), MemoryStore::erased(), 1);
    bench.run(2);
    let ack = bench.hello_ack().expect("HelloAck");
    assert_eq!(
        (ack.board_id, ack.settings),
        (1, SettingsLoad::NeverConfigured)
    );
    bench.send(&ToBoard::GetSettings);
    bench.run(2);
    let report = bench.last_settings_report().expect("Settings report");
    assert_eq!(report.outcome, SettingsOutcome::Read);
    assert_eq!(report.settings, settings::defaults(1, 1));
    bench.send(&ToBoard::SetSettings(new_settings()));
    bench.run(2);
    let report = bench.last_settings_report().expect("Settings report");
    assert_eq!(report.outcome, SettingsOutcome::Written);
    assert_eq!(report.settings, new_settings());
    assert_eq!(
        bench.board.controller().board_id(),
        1,
        "the new id applies at boot"
    );

    // Reset: a new board on the same hardware and store.
    let ([hw], store) = bench.board.into_parts();
    let mut bench = Bench::boot(hw, store, 5);
    bench.run(2);
    let ack = bench.hello_ack().expect("HelloAck from board 5");
    assert_eq!((ack.board_id, ack.settings), (5, SettingsLoad::Stored));
    bench.send(&ToBoard::GetSettings);
    bench.run(2);
    assert_eq!(
        bench.last_settings_report().map(|r| r.settings),
        Some(new_settings())
    );
    // Frames for the old id are now ignored.
    let mut old = Host::new(1);
    old.send(bench.board.controller_mut(), &ToBoard::GetSettings);
    assert_eq!(
        bench.board.controller().refusals().frames_for_other_boards,
        1
    );
}

#[test]
fn invalid_settings_are_rejected_and_a_failing_store_is_reported() {
    let mut bench = Bench::boot(hardware(true_motor()), MemoryStore::erased(), 1);
    let mut bad = new_settings();
    bad.joints[0].encoder_direction = 0;
    bench.send(&ToBoard::SetSettings(bad));
    bench.run(2);
    let report = bench.last_settings_report().expect("Settings report");
    assert_eq!(
        report.outcome,
        SettingsOutcome::Rejected(SettingsRejection {
            joint: 0,
            field: SettingsField::EncoderDirection,
            reason: RejectReason::OutOfRange,
        })
    );
    assert_eq!(
        report.settings,
        settings::defaults(1, 1),
        "previous settings stay"
    );
    bench.board.store_mut().fail_writes = true;
    bench.send(&ToBoard::SetSettings(new_settings()));
    bench.run(2);
    let report = bench.last_settings_report().expect("Settings report");
    assert_eq!(report.outcome, SettingsOutcome::StoreFailed);
    assert_eq!(report.settings, settings::defaults(1, 1));
    assert_eq!(bench.board.store().writes, 0);
}

/// A valid block for `new_settings`, then `corrupt` applied to it.
fn stored_block(corrupt: impl Fn(&mut [u8; SETTINGS_BLOCK_LEN])) -> MemoryStore {
    let mut block = [0u8; SETTINGS_BLOCK_LEN];
    settings::encode(&new_settings(), 1, &mut block).expect("valid");
    corrupt(&mut block);
    MemoryStore::with_block(block)
}

#[test]
fn an_invalid_stored_block_is_refused_reported_and_blocks_arm_until_replaced() {
    let cases: [(&str, MemoryStore, SettingsFault); 2] = [
        (
            "bad CRC",
            stored_block(|b| b[10] ^= 0x01),
            SettingsFault::BadCrc,
        ),
        (
            "wrong version",
            stored_block(|b| b[4..6].copy_from_slice(&9u16.to_le_bytes())),
            SettingsFault::WrongVersion(9),
        ),
    ];
    for (name, store, fault) in cases {
        // Refused: the board runs on its defaults (factory id 1) and says why.
        let mut bench = Bench::boot(hardware(true_motor()), store, 1);
        bench.run(2);
        let ack = bench.hello_ack().expect("HelloAck on the default id");
        assert_eq!(ack.board_id, 1, "{name}");
        assert_eq!(ack.settings, SettingsLoad::Refused(fault), "{name}");
        let c = bench.board.controller_mut();
        bench.host.open(c, &configured());
        let c = bench.board.controller_mut();
        bench.host.arm(c, ArmMode::PositionHold);
        bench.run(40);
        assert_eq!(bench.board.controller().mode(), Mode::Stopped, "{name}");
        assert_eq!(
            bench.board.controller().last_arm_refusal(),
            Some(ArmRefusal::SettingsRefused),
            "{name}"
        );
        // Valid settings written: the refusal is lifted.
        let mut fixed = settings::defaults(1, 1);
        fixed.baud = 3_000_000;
        bench.send(&ToBoard::SetSettings(fixed));
        bench.run(2);
        assert_eq!(
            bench.last_settings_report().map(|r| (r.loaded, r.outcome)),
            Some((SettingsLoad::Refused(fault), SettingsOutcome::Written)),
            "{name}"
        );
        let c = bench.board.controller_mut();
        bench.host.arm(c, ArmMode::PositionHold);
        bench.run(40);
        assert_eq!(
            bench.board.controller().mode(),
            Mode::PositionHold,
            "{name}"
        );
    }
}

/// Steps `cal` on `hw` at the loop rate until it finishes (at most `seconds`): the steps it
/// went through, in order, and its result.
fn run_direct(
    cal: &mut Calibration,
    hw: &mut IndexedEncoder<DelayedPwm>,
    seconds: f32,
) -> (
    Vec<CalibrationStep>,
    Option<Result<CalibrationResult, CalibrationFailure>>,
) {
    let mut steps = Vec::new();
    for _ in 0..(seconds * CURRENT_HZ as f32) as u32 {
        let progress = cal.step(hw);
        hw.inner_mut().step(TS);
        match progress {
            Progress::Running(step) => {
                if steps.last() != Some(&step) {
                    steps.push(step);
                }
            }
            Progress::Finished(r) => return (steps, Some(r)),
        }
    }
    (steps, None)
}

#[test]
fn an_encoder_without_its_index_is_found_by_the_index_search_first() {
    let truth = true_motor();
    let motor = configured().joints[0].motor;
    // The index sits 0.8 rad after where the rotor rests: the angle is read from it.
    let index = 0.8;
    let mut hw = IndexedEncoder::new(hardware(truth), index);
    let mut cal = Calibration::new(&motor, 3.0, 15.0, CURRENT_HZ as f32).searching_index();
    let (steps, result) = run_direct(&mut cal, &mut hw, 8.0);
    println!("steps {steps:?}, result {result:?}");
    assert_eq!(
        steps,
        [
            CalibrationStep::IndexSearch,
            CalibrationStep::CurrentOffsets,
            CalibrationStep::Resistance,
            CalibrationStep::Encoder,
            CalibrationStep::Inductance
        ]
    );
    let r = match result {
        Some(Ok(r)) => r,
        other => panic!("no result: {other:?}"),
    };
    assert!(hw.indexed());
    // electrical = 7·θ + 1 with θ = θ_index + 0.8: the offset from the index is 1 + 7·0.8.
    let want = 1.0 + 7.0 * index;
    assert!(
        circular_error(r.encoder_offset, want) < 0.05,
        "{} vs {want}",
        r.encoder_offset
    );
    assert_eq!(r.encoder_direction, 1);
    assert!((r.resistance - 0.5).abs() < 0.05, "R {}", r.resistance);
    for (got, want) in r.current_offsets.iter().zip(truth.adc_offset) {
        assert!((got - want).abs() < 0.02, "offset {got} vs {want}");
    }
    assert!(!hw.inner().is_enabled(), "power off at the end");
}

#[test]
fn the_index_search_gives_up_after_one_and_a_half_turns_and_skips_an_absolute_encoder() {
    let motor = configured().joints[0].motor;
    // An encoder that never answers: the vector turns 1.5 mechanical turns, then fails.
    let mut hw = IndexedEncoder::without_index(hardware(true_motor()));
    let mut cal = Calibration::new(&motor, 3.0, 15.0, CURRENT_HZ as f32).searching_index();
    let mut periods = 0u32;
    let result = loop {
        periods += 1;
        match cal.step(&mut hw) {
            Progress::Running(step) => assert_eq!(step, CalibrationStep::IndexSearch),
            Progress::Finished(r) => break r,
        }
        hw.inner_mut().step(TS);
        assert!(periods < 20 * CURRENT_HZ, "no end");
    };
    assert_eq!(result, Err(CalibrationFailure::EncoderFailed));
    let seconds = periods as f32 / CURRENT_HZ as f32;
    // Ramp 0.1 s, then 1.5 · 7 electrical turns at 0.5 s each.
    let want = RAMP_S + INDEX_SEARCH_TURNS * 7.0 * SWEEP_S;
    assert!((seconds - want).abs() < 0.01, "{seconds} s vs {want} s");
    // An encoder that answers at once goes straight to the offsets.
    let mut plain = hardware(true_motor());
    let mut cal = Calibration::new(&motor, 3.0, 15.0, CURRENT_HZ as f32).searching_index();
    assert_eq!(cal.step_name(), CalibrationStep::IndexSearch);
    assert_eq!(
        cal.step(&mut plain),
        Progress::Running(CalibrationStep::CurrentOffsets)
    );
}
