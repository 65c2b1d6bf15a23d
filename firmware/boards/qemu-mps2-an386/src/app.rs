//! The firmware's main loop: link in, one current-loop period, link out, and when to stop.
//!
//! Each [`App::step`] is one nominal current-loop period of device time: it drains the bytes
//! the UART has received into the controller, runs [`Board::tick`] (the FOC step of the
//! joint and, every `current_loop_hz / servo_hz`-th period, the servo step with its
//! Telemetry / Diagnostics), advances the emulated joint by exactly that period and writes
//! pending outgoing bytes to the UART for as long as it takes them. No timer paces the loop:
//! on QEMU, device time runs as fast as the emulation does, and the host reads it from the
//! servo tick in Telemetry.
//!
//! The run ends when no valid frame has arrived for [`IDLE_EXIT_S`] seconds of device time
//! (the host closed its session or died), with [`ExitReason::HostQuietWhileStopped`] if the
//! host left the board Stopped and [`ExitReason::HostQuietWhile`] otherwise. Before the first
//! valid frame the limit is [`FIRST_FRAME_S`]: QEMU starts the core when the host connects,
//! and device time runs several times faster than wall time, so a host process that is
//! scheduled late on a loaded machine (2 s of device time passed before its first frame in
//! one CI-like run) must not find the board gone.
//!
//! [`App::run`] calls its `fed` argument after every period: `main.rs` feeds the watchdog
//! there ([`crate::watchdog`]), so any period that does not return stops the feed. An
//! injected fault ([`crate::fault_injection`]) is forced at the start of a period, in this
//! control path.

use crate::exit::ExitReason;
use crate::fault_injection::{Fault, Injection, Injector};
use crate::plant::SimJoint;
use embedded_hal_nb::serial::{Read, Write};
use firmware::settings::{MemoryStore, SettingsStore};
use firmware::{Board, BoardIdentity};
use protocol::Mode;

/// The QEMU board: board id 1 when never configured (stored settings replace it), one joint, the FOC loop at a nominal 20 kHz (servo 1 kHz by
/// default), the firmware version of this crate.
pub const IDENTITY: BoardIdentity = BoardIdentity {
    board_id: 1,
    joint_count: 1,
    current_loop_hz: 20_000,
    firmware_version: [
        parse_u8(env!("CARGO_PKG_VERSION_MAJOR")),
        parse_u8(env!("CARGO_PKG_VERSION_MINOR")),
        parse_u8(env!("CARGO_PKG_VERSION_PATCH")),
    ],
};

/// Device time without a valid frame after which the run ends, s. Long enough for a host to
/// close one session and open the next on a loaded machine (device time runs faster than wall
/// time on QEMU).
pub const IDLE_EXIT_S: u32 = 10;

/// Device time from power-up within which the first valid frame must come, s.
pub const FIRST_FRAME_S: u32 = 30;

/// Most received bytes handed to the controller per loop iteration (the rest wait in the
/// UART / QEMU's socket until the next period).
const RX_BURST: usize = 64;
/// Outgoing bytes taken from the controller at a time.
const TX_CHUNK: usize = 256;

/// The firmware: the board (controller, current loop, emulated joint, settings store `T`) and
/// its serial link.
pub struct App<S, T: SettingsStore = MemoryStore> {
    board: Board<SimJoint, 1, T>,
    serial: S,
    period_s: f32,
    tx: [u8; TX_CHUNK],
    tx_len: usize,
    tx_pos: usize,
    frames_seen: u32,
    last_frame_period: u64,
    idle_periods: u64,
    first_frame_periods: u64,
    injector: Injector,
}

impl<S: Read<u8> + Write<u8>> App<S> {
    /// The board of [`IDENTITY`] driving `joint`, linked over `serial`, with an erased
    /// settings store in RAM.
    pub fn new(serial: S, joint: SimJoint) -> Self {
        Self::with_store(serial, joint, MemoryStore::erased())
    }
}

impl<S: Read<u8> + Write<u8>, T: SettingsStore> App<S, T> {
    /// The board of [`IDENTITY`] driving `joint`, linked over `serial`, its settings read
    /// from `store` now (boot).
    pub fn with_store(serial: S, joint: SimJoint, store: T) -> Self {
        let hz = IDENTITY.current_loop_hz;
        Self {
            board: Board::with_store(IDENTITY, [joint], store),
            serial,
            period_s: 1.0 / hz as f32,
            tx: [0; TX_CHUNK],
            tx_len: 0,
            tx_pos: 0,
            frames_seen: 0,
            last_frame_period: 0,
            idle_periods: u64::from(IDLE_EXIT_S) * u64::from(hz),
            first_frame_periods: u64::from(FIRST_FRAME_S) * u64::from(hz),
            injector: Injector::new(None, hz),
        }
    }

    /// Forces `injection`'s fault when it is due (none: never).
    pub fn inject(&mut self, injection: Option<Injection>) {
        self.injector = Injector::new(injection, IDENTITY.current_loop_hz);
    }

    /// Runs until the host has been quiet for [`IDLE_EXIT_S`] of device time, calling `fed`
    /// with the number of periods run after each period that returned.
    pub fn run(&mut self, mut fed: impl FnMut(u64)) -> ExitReason {
        loop {
            if let Some(reason) = self.step() {
                return reason;
            }
            fed(self.board.ticks());
        }
    }

    /// One current-loop period; `Some` when the run is over.
    pub fn step(&mut self) -> Option<ExitReason> {
        let now = self.board.ticks();
        let enabled = self.outputs_enabled();
        if let Some(fault) = self.injector.due(now, enabled) {
            force(fault, now);
        }
        self.receive();
        self.board.tick();
        if let Some(joint) = self.board.hardware_mut(0) {
            joint.step(self.period_s);
        }
        self.transmit();
        self.idle_check()
    }

    /// The board (controller, current loop, emulated joint).
    pub fn board(&self) -> &Board<SimJoint, 1, T> {
        &self.board
    }

    /// Whether the power stage's outputs are enabled (the register, as it reads now).
    pub fn outputs_enabled(&self) -> bool {
        self.board.hardware(0).is_some_and(SimJoint::output_enabled)
    }

    /// The serial link.
    pub fn serial_mut(&mut self) -> &mut S {
        &mut self.serial
    }

    fn receive(&mut self) {
        let mut buf = [0u8; RX_BURST];
        let mut n = 0;
        while n < RX_BURST {
            match self.serial.read() {
                Ok(byte) => {
                    buf[n] = byte;
                    n += 1;
                }
                Err(_) => break,
            }
        }
        if n > 0 {
            self.board.receive(&buf[..n]);
        }
    }

    fn transmit(&mut self) {
        loop {
            if self.tx_pos == self.tx_len {
                self.tx_len = self.board.transmit(&mut self.tx);
                self.tx_pos = 0;
                if self.tx_len == 0 {
                    return;
                }
            }
            match self.serial.write(self.tx[self.tx_pos]) {
                Ok(()) => self.tx_pos += 1,
                Err(_) => return,
            }
        }
    }

    fn idle_check(&mut self) -> Option<ExitReason> {
        let now = self.board.ticks();
        let frames = self.board.controller().link_counters().ok;
        if frames != self.frames_seen {
            self.frames_seen = frames;
            self.last_frame_period = now;
            return None;
        }
        let limit = if self.frames_seen == 0 {
            self.first_frame_periods
        } else {
            self.idle_periods
        };
        if now.wrapping_sub(self.last_frame_period) < limit {
            return None;
        }
        Some(match self.board.controller().mode() {
            Mode::Stopped => ExitReason::HostQuietWhileStopped,
            mode => ExitReason::HostQuietWhile(mode),
        })
    }
}

/// Forces `fault` now (see [`crate::fault_injection::force`]).
#[cfg(target_arch = "arm")]
fn force(fault: Fault, period: u64) -> ! {
    crate::fault_injection::force(fault, period)
}

/// Host builds (unit tests) can force only a panic.
#[cfg(not(target_arch = "arm"))]
fn force(fault: Fault, period: u64) -> ! {
    match fault {
        Fault::Panic => panic!("injected panic in current-loop period {period}"),
        other => panic!("{other:?} can be forced only on the Cortex-M target"),
    }
}

/// A decimal `u8` from a version string component, at compile time (0 if it is none).
const fn parse_u8(s: &str) -> u8 {
    let bytes = s.as_bytes();
    let mut value: u32 = 0;
    let mut i = 0;
    while i < bytes.len() {
        let digit = bytes[i];
        if !digit.is_ascii_digit() {
            return 0;
        }
        value = value * 10 + (digit - b'0') as u32;
        if value > u8::MAX as u32 {
            return 0;
        }
        i += 1;
    }
    value as u8
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::convert::Infallible;
    use embedded_hal_nb::nb;
    use embedded_hal_nb::serial::ErrorType;
    use protocol::{
        ArmMode, BoardConfig, Decoder, Hello, JointConfig, JointLimits, ReferenceMode, ServoGains,
        TimeoutAction, ToBoard, ToHost, PROTOCOL_VERSION, SCHEMA_HASH,
    };
    use sim_board::SimMotorParams;
    use std::collections::VecDeque;
    use std::vec::Vec;

    /// A serial port backed by memory: bytes queued for the firmware and bytes it sent.
    #[derive(Default)]
    struct MemorySerial {
        rx: VecDeque<u8>,
        tx: Vec<u8>,
    }

    impl ErrorType for MemorySerial {
        type Error = Infallible;
    }
    impl Read<u8> for MemorySerial {
        fn read(&mut self) -> nb::Result<u8, Infallible> {
            self.rx.pop_front().ok_or(nb::Error::WouldBlock)
        }
    }
    impl Write<u8> for MemorySerial {
        fn write(&mut self, byte: u8) -> nb::Result<(), Infallible> {
            self.tx.push(byte);
            Ok(())
        }
        fn flush(&mut self) -> nb::Result<(), Infallible> {
            Ok(())
        }
    }

    fn app() -> App<MemorySerial> {
        let enable = crate::power_stage::OutputEnable::in_memory();
        let joint = crate::plant::new_joint(enable).expect("default SimMotor parameters are valid");
        App::new(MemorySerial::default(), joint)
    }

    fn send(app: &mut App<MemorySerial>, seq: u32, msg: &ToBoard) {
        let mut buf = [0u8; protocol::MAX_FRAME];
        let n = protocol::encode(IDENTITY.board_id, seq, msg, &mut buf).expect("frame fits");
        app.serial_mut().rx.extend(&buf[..n]);
    }

    fn received(app: &mut App<MemorySerial>) -> Vec<ToHost> {
        let mut decoder = Decoder::<ToHost>::new();
        let bytes = core::mem::take(&mut app.serial_mut().tx);
        let mut out = Vec::new();
        decoder.feed_slice(&bytes, |r| {
            if let Ok(f) = r {
                out.push(f.msg);
            }
        });
        out
    }

    /// The emulated joint's configuration (CRANE-X7 joint 1 gains on sim-board's motor).
    fn config() -> BoardConfig {
        let params = SimMotorParams::default();
        let joint = JointConfig {
            gains: ServoGains {
                kp: 256.0,
                kd: 40.0,
                kf: 0.7,
                observer_cutoff: 15.0,
                velocity_cutoff: 150.0,
            },
            dynamics: params.joint_dynamics(),
            limits: JointLimits {
                position_min: -2.5,
                position_max: 2.5,
                velocity_max: 6.0,
                torque_max: 10.0,
                current_max: 15.0,
                tracking_error_max: 0.5,
            },
            motor: params.motor_config(6283.0),
        };
        BoardConfig {
            servo_hz: 1000,
            telemetry_decimation: 1,
            diagnostics_decimation: 10,
            watchdog_timeout_ms: 100,
            timeout_action: TimeoutAction {
                damping: 0.5,
                torque_limit: 2.0,
            },
            reference: ReferenceMode::Hold,
            bus_voltage_min: 12.0,
            bus_voltage_max: 36.0,
            joints: [joint].into_iter().collect(),
        }
    }

    #[test]
    fn answers_hello_and_streams_telemetry_every_servo_tick() {
        let mut app = app();
        let hello = Hello {
            protocol_version: PROTOCOL_VERSION,
            schema_hash: SCHEMA_HASH,
        };
        send(&mut app, 1, &ToBoard::Hello(hello));
        for _ in 0..200 {
            assert_eq!(app.step(), None);
        }
        let msgs = received(&mut app);
        let ack = msgs.iter().find_map(|m| match m {
            ToHost::HelloAck(a) => Some(*a),
            _ => None,
        });
        let ack = ack.expect("a HelloAck");
        assert_eq!(ack.board_id, IDENTITY.board_id);
        assert_eq!(ack.schema_hash, SCHEMA_HASH);
        assert_eq!(ack.current_loop_hz, 20_000);
        let ticks: Vec<u32> = msgs
            .iter()
            .filter_map(|m| match m {
                ToHost::Telemetry(t) => Some(t.tick),
                _ => None,
            })
            .collect();
        // 200 periods at 20 kHz = 10 servo ticks at 1 kHz.
        assert_eq!(ticks, (1..=10).collect::<Vec<_>>());
    }

    #[test]
    fn ends_cleanly_after_the_idle_time_when_stopped() {
        let mut app = app();
        let idle = u64::from(IDLE_EXIT_S) * u64::from(IDENTITY.current_loop_hz);
        // A frame at period 1000 restarts the idle time.
        for _ in 0..1000 {
            assert_eq!(app.step(), None);
        }
        send(&mut app, 1, &ToBoard::Ping(7));
        let mut periods = 1000u64;
        let reason = loop {
            periods += 1;
            if let Some(r) = app.step() {
                break r;
            }
            assert!(periods < 1001 + idle, "no exit after {periods} periods");
        };
        println!("exit after {periods} periods (expected {})", 1001 + idle);
        assert_eq!(periods, 1001 + idle);
        assert_eq!(reason, ExitReason::HostQuietWhileStopped);
        assert_eq!(reason.status(), 0);
    }

    #[test]
    fn a_host_gets_the_first_frame_grace_before_its_first_frame() {
        let mut app = app();
        let grace = u64::from(FIRST_FRAME_S) * u64::from(IDENTITY.current_loop_hz);
        let idle = u64::from(IDLE_EXIT_S) * u64::from(IDENTITY.current_loop_hz);
        assert!(grace > idle);
        let mut periods = 0u64;
        let reason = loop {
            periods += 1;
            if let Some(r) = app.step() {
                break r;
            }
            assert!(periods <= grace, "no exit after {periods} periods");
        };
        assert_eq!(periods, grace);
        assert_eq!(reason, ExitReason::HostQuietWhileStopped);
    }

    #[test]
    fn a_host_that_leaves_the_board_armed_ends_with_status_2() {
        let mut app = app();
        let hello = Hello {
            protocol_version: PROTOCOL_VERSION,
            schema_hash: SCHEMA_HASH,
        };
        send(&mut app, 1, &ToBoard::Hello(hello));
        send(&mut app, 2, &ToBoard::Configure(config()));
        send(&mut app, 3, &ToBoard::Arm(ArmMode::PositionHold));
        let mut feeds = 0u64;
        let reason = app.run(|periods| {
            feeds += 1;
            assert_eq!(periods, feeds, "fed once after every period");
        });
        let msgs = received(&mut app);
        let modes: Vec<Mode> = msgs
            .iter()
            .filter_map(|m| match m {
                ToHost::Telemetry(t) => Some(t.mode),
                _ => None,
            })
            .collect();
        assert!(modes.contains(&Mode::PositionHold));
        assert_eq!(reason, ExitReason::HostQuietWhile(Mode::Timeout));
        assert_eq!(reason.status(), 2);
    }

    fn arm(app: &mut App<MemorySerial>) {
        let hello = Hello {
            protocol_version: PROTOCOL_VERSION,
            schema_hash: SCHEMA_HASH,
        };
        send(app, 1, &ToBoard::Hello(hello));
        send(app, 2, &ToBoard::Configure(config()));
        send(app, 3, &ToBoard::Arm(ArmMode::PositionHold));
    }

    #[test]
    fn arming_enables_the_outputs() {
        let mut app = app();
        assert!(!app.outputs_enabled());
        arm(&mut app);
        let armed = (0..2000).find(|_| {
            assert_eq!(app.step(), None);
            app.outputs_enabled()
        });
        println!("outputs enabled in period {armed:?}");
        assert!(armed.is_some());
    }

    fn app_with(injection: Option<Injection>) -> App<MemorySerial> {
        let mut app = app();
        app.inject(injection);
        app
    }

    #[test]
    fn an_injection_waits_for_the_outputs_to_be_enabled() {
        let mut app = app_with(Some(Injection {
            fault: Fault::Panic,
            after_ms: 0,
        }));
        for _ in 0..5000 {
            assert_eq!(app.step(), None);
        }
    }

    #[test]
    #[should_panic(expected = "injected panic in current-loop period")]
    fn an_injected_panic_comes_once_the_outputs_are_enabled() {
        let mut app = app_with(Some(Injection {
            fault: Fault::Panic,
            after_ms: 5,
        }));
        arm(&mut app);
        app.run(|_| {});
    }

    #[test]
    fn version_components_parse() {
        assert_eq!(parse_u8("0"), 0);
        assert_eq!(parse_u8("17"), 17);
        assert_eq!(parse_u8("300"), 0);
        assert_eq!(parse_u8("1-rc"), 0);
    }
}
