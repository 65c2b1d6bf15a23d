//! Shared by the protocol's integration tests: proptest strategies for every message, one
//! sample message per variant, worst-case messages, and helpers to build frames by hand.
#![allow(dead_code)] // each test binary uses its own part

use postcard_schema::schema::DataModelType;
use postcard_schema::Schema;
use proptest::prelude::*;
use protocol::frame::{CRC, CRC_LEN, HEADER_LEN};
use protocol::*;
use serde::de::DeserializeOwned;
use serde::Serialize;

// ---------------------------------------------------------------------------------------
// Strategies
// ---------------------------------------------------------------------------------------

/// Any f32 bit pattern, NaNs (quiet and signalling, any payload) and infinities included.
pub fn any_f32() -> impl Strategy<Value = f32> {
    any::<u32>().prop_map(f32::from_bits)
}

/// Any variant of a field-less enum, picked by its index so no variant can be forgotten.
pub fn unit_variant<T: Schema + DeserializeOwned + core::fmt::Debug>() -> impl Strategy<Value = T> {
    let count = match T::SCHEMA.ty {
        DataModelType::Enum(variants) => variants.len() as u8,
        other => panic!("{} is no enum: {other:?}", T::SCHEMA.name),
    };
    (0..count).prop_map(|i| postcard::from_bytes::<T>(&[i]).expect("a unit variant index"))
}

/// Between 0 and MAX_JOINTS values.
pub fn joints<T: core::fmt::Debug>(
    elem: impl Strategy<Value = T>,
) -> impl Strategy<Value = Joints<T>> {
    prop::collection::vec(elem, 0..=MAX_JOINTS).prop_map(|v| v.into_iter().collect())
}

pub fn joint_command() -> impl Strategy<Value = JointCommand> {
    (any_f32(), any_f32(), any_f32(), any_f32()).prop_map(|(position, velocity, torque, c)| {
        JointCommand {
            position,
            velocity,
            torque,
            compensation_torque: c,
        }
    })
}

pub fn joint_state() -> impl Strategy<Value = JointState> {
    (any_f32(), any_f32(), any_f32(), any_f32()).prop_map(
        |(position, velocity, torque, current_q)| JointState {
            position,
            velocity,
            torque,
            current_q,
        },
    )
}

pub fn joint_config() -> impl Strategy<Value = JointConfig> {
    let gains = prop::array::uniform5(any_f32()).prop_map(|g| ServoGains {
        kp: g[0],
        kd: g[1],
        kf: g[2],
        observer_cutoff: g[3],
        velocity_cutoff: g[4],
    });
    let dynamics = prop::array::uniform3(any_f32()).prop_map(|d| JointDynamics {
        inertia: d[0],
        viscous: d[1],
        coulomb: d[2],
    });
    let limits = prop::array::uniform6(any_f32()).prop_map(|l| JointLimits {
        position_min: l[0],
        position_max: l[1],
        velocity_max: l[2],
        torque_max: l[3],
        current_max: l[4],
        tracking_error_max: l[5],
    });
    let motor = (any::<u8>(), any::<i8>(), prop::array::uniform7(any_f32())).prop_map(
        |(pole_pairs, direction, f)| MotorConfig {
            pole_pairs,
            resistance: f[0],
            inductance: f[1],
            torque_constant: f[2],
            gear_ratio: f[3],
            direction,
            encoder_offset: f[4],
            joint_offset: f[5],
            current_bandwidth: f[6],
        },
    );
    (gains, dynamics, limits, motor).prop_map(|(gains, dynamics, limits, motor)| JointConfig {
        gains,
        dynamics,
        limits,
        motor,
    })
}

pub fn board_config() -> impl Strategy<Value = BoardConfig> {
    (
        any::<u32>(),
        any::<[u16; 3]>(),
        (any_f32(), any_f32()),
        unit_variant::<ReferenceMode>(),
        (any_f32(), any_f32()),
        joints(joint_config()),
    )
        .prop_map(
            |(servo_hz, u, (damping, torque_limit), reference, (vmin, vmax), joints)| BoardConfig {
                servo_hz,
                telemetry_decimation: u[0],
                diagnostics_decimation: u[1],
                watchdog_timeout_ms: u[2],
                timeout_action: TimeoutAction {
                    damping,
                    torque_limit,
                },
                reference,
                bus_voltage_min: vmin,
                bus_voltage_max: vmax,
                joints,
            },
        )
}

/// Every host → board message.
pub fn to_board() -> impl Strategy<Value = ToBoard> {
    prop_oneof![
        (any::<u8>(), any::<u64>()).prop_map(|(protocol_version, schema_hash)| ToBoard::Hello(
            Hello {
                protocol_version,
                schema_hash
            }
        )),
        board_config().prop_map(ToBoard::Configure),
        unit_variant::<ArmMode>().prop_map(ToBoard::Arm),
        Just(ToBoard::Stop),
        joints(joint_command()).prop_map(|joints| ToBoard::Command(Command { joints })),
        any::<u32>().prop_map(ToBoard::Ping),
        any_f32().prop_map(|current| ToBoard::Calibrate(CalibrationRequest { current })),
        Just(ToBoard::AbortCalibration),
        Just(ToBoard::GetSettings),
        board_settings().prop_map(ToBoard::SetSettings),
        (any::<u8>(), homing_joint())
            .prop_map(|(joint, search)| ToBoard::Home(HomingRequest { joint, search })),
    ]
}

pub fn homing_joint() -> impl Strategy<Value = HomingJoint> {
    (any::<i8>(), any::<[u32; 4]>()).prop_map(|(direction, bits)| HomingJoint {
        direction,
        velocity: f32::from_bits(bits[0]),
        torque: f32::from_bits(bits[1]),
        stop_position: f32::from_bits(bits[2]),
        travel_max: f32::from_bits(bits[3]),
    })
}

pub fn homing_report() -> impl Strategy<Value = HomingReport> {
    let failure = prop_oneof![
        Just(HomingFailure::NotStopped),
        Just(HomingFailure::NotConfigured),
        Just(HomingFailure::BadRequest),
        Just(HomingFailure::NoStop),
        (any_f32(), any_f32())
            .prop_map(|(turns, reading)| HomingFailure::Ambiguous { turns, reading }),
        (unit_variant::<FaultCode>(), any::<u8>())
            .prop_map(|(code, joint)| HomingFailure::Fault(Fault { code, joint })),
    ];
    let status = prop_oneof![
        Just(HomingStatus::Searching),
        (any::<i32>(), any_f32()).prop_map(|(turn_correction, stop_error)| {
            HomingStatus::Done(HomingResult {
                turn_correction,
                stop_error,
            })
        }),
        failure.prop_map(HomingStatus::Failed),
        Just(HomingStatus::Aborted),
    ];
    (any::<u8>(), status).prop_map(|(joint, status)| HomingReport { joint, status })
}

pub fn calibration_result() -> impl Strategy<Value = CalibrationResult> {
    (
        [any_f32(), any_f32(), any_f32()],
        any_f32(),
        any::<i8>(),
        (any_f32(), any_f32()),
    )
        .prop_map(
            |(current_offsets, encoder_offset, encoder_direction, (resistance, inductance))| {
                CalibrationResult {
                    current_offsets,
                    encoder_offset,
                    encoder_direction,
                    resistance,
                    inductance,
                }
            },
        )
}

pub fn board_settings() -> impl Strategy<Value = BoardSettings> {
    let joint = (
        any::<u32>(),
        any::<i8>(),
        proptest::option::of(calibration_result()),
    )
        .prop_map(
            |(encoder_counts, encoder_direction, calibration)| JointSettings {
                encoder_counts,
                encoder_direction,
                calibration,
            },
        );
    (any::<u8>(), any::<u32>(), joints(joint)).prop_map(|(board_id, baud, joints)| BoardSettings {
        board_id,
        baud,
        joints,
    })
}

pub fn settings_rejection() -> impl Strategy<Value = SettingsRejection> {
    (
        any::<u8>(),
        unit_variant::<SettingsField>(),
        unit_variant::<RejectReason>(),
    )
        .prop_map(|(joint, field, reason)| SettingsRejection {
            joint,
            field,
            reason,
        })
}

pub fn settings_load() -> impl Strategy<Value = SettingsLoad> {
    let fault = prop_oneof![
        Just(SettingsFault::BadMagic),
        any::<u16>().prop_map(SettingsFault::WrongVersion),
        any::<u16>().prop_map(SettingsFault::BadLength),
        Just(SettingsFault::BadCrc),
        Just(SettingsFault::Malformed),
        settings_rejection().prop_map(SettingsFault::Invalid),
        Just(SettingsFault::ReadFailed),
    ];
    prop_oneof![
        Just(SettingsLoad::Stored),
        Just(SettingsLoad::NeverConfigured),
        fault.prop_map(SettingsLoad::Refused),
    ]
}

pub fn calibration_report() -> impl Strategy<Value = CalibrationReport> {
    let failure = prop_oneof![
        Just(CalibrationFailure::NotStopped),
        Just(CalibrationFailure::NotConfigured),
        Just(CalibrationFailure::BadCurrent),
        any_f32().prop_map(CalibrationFailure::OffsetTooLarge),
        any_f32().prop_map(CalibrationFailure::NoCurrent),
        Just(CalibrationFailure::NoMotion),
        any_f32().prop_map(CalibrationFailure::PolePairMismatch),
        Just(CalibrationFailure::InductanceUnmeasurable),
        Just(CalibrationFailure::EncoderFailed),
        unit_variant::<FaultCode>().prop_map(CalibrationFailure::Fault),
        Just(CalibrationFailure::StoreFailed),
        Just(CalibrationFailure::Unsupported),
    ];
    let status = prop_oneof![
        unit_variant::<CalibrationStep>().prop_map(CalibrationStatus::Running),
        calibration_result().prop_map(CalibrationStatus::Done),
        failure.prop_map(CalibrationStatus::Failed),
        Just(CalibrationStatus::Aborted),
    ];
    (any::<u8>(), status).prop_map(|(joint, status)| CalibrationReport { joint, status })
}

pub fn settings_report() -> impl Strategy<Value = SettingsReport> {
    let outcome = prop_oneof![
        Just(SettingsOutcome::Read),
        Just(SettingsOutcome::Written),
        settings_rejection().prop_map(SettingsOutcome::Rejected),
        Just(SettingsOutcome::StoreFailed),
    ];
    (settings_load(), outcome, board_settings()).prop_map(|(loaded, outcome, settings)| {
        SettingsReport {
            loaded,
            outcome,
            settings,
        }
    })
}

pub fn link_counters() -> impl Strategy<Value = LinkCounters> {
    any::<[u32; 7]>().prop_map(|c| LinkCounters {
        ok: c[0],
        cobs: c[1],
        crc: c[2],
        oversize: c[3],
        version: c[4],
        unknown_kind: c[5],
        malformed: c[6],
    })
}

pub fn telemetry() -> impl Strategy<Value = Telemetry> {
    (
        any::<u32>(),
        any::<u32>(),
        unit_variant::<Mode>(),
        (unit_variant::<FaultCode>(), any::<u8>()),
        any::<u16>(),
        joints(joint_state()),
    )
        .prop_map(
            |(tick, last_host_seq, mode, (code, joint), limits, joints)| Telemetry {
                tick,
                last_host_seq,
                mode,
                fault: Fault { code, joint },
                limits: LimitFlags(limits),
                joints,
            },
        )
}

/// Every board → host message.
pub fn to_host() -> impl Strategy<Value = ToHost> {
    let hello_ack = (
        any::<u8>(),
        any::<u64>(),
        any::<[u8; 2]>(),
        any::<[u8; 3]>(),
        any::<[u32; 2]>(),
        settings_load(),
    )
        .prop_map(
            |(protocol_version, schema_hash, ids, firmware_version, rates, settings)| HelloAck {
                protocol_version,
                schema_hash,
                board_id: ids[0],
                joint_count: ids[1],
                firmware_version,
                current_loop_hz: rates[0],
                servo_hz: rates[1],
                settings,
            },
        );
    let diagnostics = (
        any::<u32>(),
        any::<[u32; 5]>(),
        link_counters(),
        any_f32(),
        proptest::option::of(any_f32()),
    )
        .prop_map(
            |(tick, t, link, bus_voltage, board_temperature)| Diagnostics {
                tick,
                timing: LoopTiming {
                    current_cycles_last: t[0],
                    current_cycles_max: t[1],
                    servo_cycles_last: t[2],
                    servo_cycles_max: t[3],
                    overruns: t[4],
                },
                link,
                bus_voltage,
                board_temperature,
            },
        );
    let configure_result = prop_oneof![
        Just(ConfigureResult::Accepted),
        (
            any::<u8>(),
            unit_variant::<ConfigField>(),
            unit_variant::<RejectReason>()
        )
            .prop_map(|(joint, field, reason)| ConfigureResult::Rejected(
                ConfigRejection {
                    joint,
                    field,
                    reason
                }
            )),
    ];
    prop_oneof![
        hello_ack.prop_map(ToHost::HelloAck),
        telemetry().prop_map(ToHost::Telemetry),
        diagnostics.prop_map(ToHost::Diagnostics),
        configure_result.prop_map(ToHost::ConfigureResult),
        (any::<u32>(), any::<u32>()).prop_map(|(nonce, tick)| ToHost::Pong(Pong { nonce, tick })),
        settings_report().prop_map(ToHost::Settings),
        calibration_report().prop_map(ToHost::Calibration),
        homing_report().prop_map(ToHost::Homing),
    ]
}

// ---------------------------------------------------------------------------------------
// Comparing messages
// ---------------------------------------------------------------------------------------

/// The postcard bytes of `msg`: equal bytes mean equal messages bit for bit, NaNs included
/// (`PartialEq` says NaN != NaN).
pub fn body_bytes<M: Serialize>(msg: &M) -> Vec<u8> {
    let mut buf = [0u8; MAX_FRAME];
    postcard::to_slice(msg, &mut buf)
        .expect("every message fits in MAX_FRAME")
        .to_vec()
}

/// Whether two frames carry the same header and the bit-identical message.
pub fn same_frame<M: Serialize>(a: &Frame<M>, b: &Frame<M>) -> bool {
    a.board_id == b.board_id && a.seq == b.seq && body_bytes(&a.msg) == body_bytes(&b.msg)
}

// ---------------------------------------------------------------------------------------
// Building and decoding frames
// ---------------------------------------------------------------------------------------

/// `encode` into a fresh Vec.
pub fn frame_of<M: Serialize>(board_id: u8, seq: u32, msg: &M) -> Vec<u8> {
    let mut buf = [0u8; MAX_FRAME];
    let n = encode(board_id, seq, msg, &mut buf).expect("every message fits in MAX_FRAME");
    buf[..n].to_vec()
}

/// The raw (pre-COBS) bytes of a frame with an arbitrary version byte and body.
pub fn raw_frame(version: u8, board_id: u8, seq: u32, body: &[u8]) -> Vec<u8> {
    let mut raw = vec![version, board_id];
    raw.extend_from_slice(&seq.to_le_bytes());
    raw.extend_from_slice(body);
    let crc = CRC.checksum(&raw);
    raw.extend_from_slice(&crc.to_le_bytes());
    assert_eq!(raw.len(), HEADER_LEN + body.len() + CRC_LEN);
    raw
}

/// COBS-encodes `raw` with the reference one-shot encoder and appends the delimiter.
pub fn cobs_frame(raw: &[u8]) -> Vec<u8> {
    let mut out = vec![0u8; cobs::max_encoding_length(raw.len()) + 1];
    let n = cobs::encode(raw, &mut out);
    out.truncate(n);
    out.push(0);
    out
}

/// Every outcome the decoder reports for `bytes`, in order.
pub fn decode_all<M: MessageSet>(
    dec: &mut Decoder<M>,
    bytes: &[u8],
) -> Vec<Result<Frame<M>, DecodeError>> {
    let mut out = Vec::new();
    dec.feed_slice(bytes, |r| out.push(r));
    out
}

/// The frames among `outcomes` that were accepted.
pub fn accepted<M>(outcomes: Vec<Result<Frame<M>, DecodeError>>) -> Vec<Frame<M>> {
    outcomes.into_iter().filter_map(Result::ok).collect()
}

// ---------------------------------------------------------------------------------------
// Sample and worst-case messages
// ---------------------------------------------------------------------------------------

/// A plausible 7-joint command (positions spread around zero).
pub fn command(n: usize) -> Command {
    let joints = (0..n)
        .map(|i| JointCommand {
            position: 0.1 * i as f32 - 0.3,
            velocity: -0.5 + 0.05 * i as f32,
            torque: 0.25 * i as f32,
            compensation_torque: -1.5,
        })
        .collect();
    Command { joints }
}

pub fn telemetry_sample(n: usize) -> Telemetry {
    Telemetry {
        tick: 123_456,
        last_host_seq: 123_400,
        mode: Mode::BilateralFollower,
        fault: Fault::NONE,
        limits: LimitFlags(LimitFlags::TORQUE | LimitFlags::GAIN_RAMP),
        joints: (0..n)
            .map(|i| JointState {
                position: 0.2 * i as f32,
                velocity: 0.01,
                torque: -0.3 * i as f32,
                current_q: 1.25,
            })
            .collect(),
    }
}

pub fn joint_config_sample(i: usize) -> JointConfig {
    JointConfig {
        gains: ServoGains {
            kp: 256.0,
            kd: 40.0,
            kf: 0.7,
            observer_cutoff: 15.0,
            velocity_cutoff: 200.0,
        },
        dynamics: JointDynamics {
            inertia: 0.012258 + i as f32 * 0.001,
            viscous: 0.0501,
            coulomb: 0.05,
        },
        limits: JointLimits {
            position_min: -2.8,
            position_max: 2.8,
            velocity_max: 6.0,
            torque_max: 4.0,
            current_max: 10.0,
            tracking_error_max: 0.5,
        },
        motor: MotorConfig {
            pole_pairs: 7,
            resistance: 0.1,
            inductance: 5e-5,
            torque_constant: 0.05,
            gear_ratio: 100.0,
            direction: [1, -1][i % 2],
            encoder_offset: 0.3,
            joint_offset: -0.1,
            current_bandwidth: 6000.0,
        },
    }
}

pub fn board_config_sample(n: usize) -> BoardConfig {
    BoardConfig {
        servo_hz: 1000,
        telemetry_decimation: 1,
        diagnostics_decimation: 10,
        watchdog_timeout_ms: 100,
        timeout_action: TimeoutAction {
            damping: 0.5,
            torque_limit: 2.0,
        },
        reference: ReferenceMode::Interpolate,
        bus_voltage_min: 10.0,
        bus_voltage_max: 28.0,
        joints: (0..n).map(joint_config_sample).collect(),
    }
}

/// One host → board message of every variant (Command and Configure with 7 joints).
pub fn to_board_samples() -> Vec<ToBoard> {
    vec![
        ToBoard::Hello(Hello {
            protocol_version: PROTOCOL_VERSION,
            schema_hash: SCHEMA_HASH,
        }),
        ToBoard::Configure(board_config_sample(7)),
        ToBoard::Arm(ArmMode::BilateralFollower),
        ToBoard::Stop,
        ToBoard::Command(command(7)),
        ToBoard::Ping(0xDEAD_BEEF),
        ToBoard::Calibrate(CalibrationRequest { current: 2.0 }),
        ToBoard::AbortCalibration,
        ToBoard::GetSettings,
        ToBoard::SetSettings(settings_sample(1)),
        ToBoard::Home(HomingRequest {
            joint: 1,
            search: HomingJoint {
                direction: -1,
                velocity: 0.2,
                torque: 1.5,
                stop_position: -2.9,
                travel_max: 6.0,
            },
        }),
    ]
}

/// Board settings with `n` joints, the first one calibrated.
pub fn settings_sample(n: usize) -> BoardSettings {
    BoardSettings {
        board_id: 3,
        baud: 2_000_000,
        joints: (0..n)
            .map(|i| JointSettings {
                encoder_counts: 4000,
                encoder_direction: 1,
                calibration: (i == 0).then_some(calibration_sample()),
            })
            .collect(),
    }
}

/// A plausible calibration result.
pub fn calibration_sample() -> CalibrationResult {
    CalibrationResult {
        current_offsets: [0.01, -0.02, 0.005],
        encoder_offset: 1.25,
        encoder_direction: -1,
        resistance: 0.51,
        inductance: 0.31e-3,
    }
}

/// One board → host message of every variant (Telemetry with 7 joints).
pub fn to_host_samples() -> Vec<ToHost> {
    vec![
        ToHost::HelloAck(HelloAck {
            protocol_version: PROTOCOL_VERSION,
            schema_hash: SCHEMA_HASH,
            board_id: 3,
            joint_count: 7,
            firmware_version: [0, 1, 0],
            current_loop_hz: 20_000,
            servo_hz: 1000,
            settings: SettingsLoad::Stored,
        }),
        ToHost::Telemetry(telemetry_sample(7)),
        ToHost::Diagnostics(Diagnostics {
            tick: 5000,
            timing: LoopTiming {
                current_cycles_last: 900,
                current_cycles_max: 1400,
                servo_cycles_last: 3000,
                servo_cycles_max: 4100,
                overruns: 0,
            },
            link: LinkCounters {
                ok: 4990,
                crc: 2,
                ..LinkCounters::default()
            },
            bus_voltage: 24.1,
            board_temperature: Some(41.5),
        }),
        ToHost::ConfigureResult(ConfigureResult::Rejected(ConfigRejection {
            joint: 2,
            field: ConfigField::Kp,
            reason: RejectReason::OutOfRange,
        })),
        ToHost::Pong(Pong {
            nonce: 0xDEAD_BEEF,
            tick: 5001,
        }),
        ToHost::Settings(SettingsReport {
            loaded: SettingsLoad::Refused(SettingsFault::WrongVersion(7)),
            outcome: SettingsOutcome::Written,
            settings: settings_sample(1),
        }),
        ToHost::Calibration(CalibrationReport {
            joint: 0,
            status: CalibrationStatus::Done(calibration_sample()),
        }),
        ToHost::Homing(HomingReport {
            joint: 1,
            status: HomingStatus::Done(HomingResult {
                turn_correction: -37,
                stop_error: 0.004,
            }),
        }),
    ]
}

// ---------------------------------------------------------------------------------------
// Deterministic randomness for the corruption tests
// ---------------------------------------------------------------------------------------

/// SplitMix64: a tiny seeded generator, so corruption runs are the same on every machine.
pub struct SplitMix64(pub u64);

impl SplitMix64 {
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `lo..=hi`.
    pub fn range(&mut self, lo: usize, hi: usize) -> usize {
        lo + (self.next_u64() % (hi - lo + 1) as u64) as usize
    }
}
