//! Instruction-count bench of the firmware's servo step and current-loop step on QEMU's
//! mps2-an386 (Cortex-M4F), run by `scripts/bench-servo-cycles.sh`.
//!
//! For 1 and for 7 joints, a [`Controller`] is configured through real frames (Hello,
//! Configure, Arm BilateralFollower, as the host sends them), fed one Command frame per
//! servo tick (a leader moving on a sinusoid) and feedback of a follower tracking it one
//! tick late, and every servo tick is bracketed by [`mark_servo_begin`] / [`mark_end`]:
//! the bracket holds [`Controller::servo_tick`] (estimation, modes, faults, the bilateral
//! law, Telemetry every tick and Diagnostics every 10th, each encoded and COBS-framed with
//! its CRC into the transmit queue) and the link out as the B-G431B-ESC1 does it (the last
//! transfer's bytes dropped, the next transfer handed the queue's bytes where they lie,
//! [`Controller::transmit_peek`]; the DMA's copy costs the CPU nothing). The
//! Command's [`Controller::receive`] is bracketed separately ([`mark_receive_begin`]), as is
//! one [`CurrentLoop::step`] per current-loop period ([`mark_current_begin`]) on a
//! memory-backed motor stage driven by the servo's current command.
//!
//! Nothing here reads a clock: QEMU runs the binary with one instruction per translation
//! block and logs every block it executes (`-singlestep -d exec,nochain`), and the script
//! counts the instructions between each begin marker and the next [`mark_end`], minus the
//! markers' own, measured by the empty brackets of [`calibrate`]. The counts are exact and
//! the same on every run (no randomness, no timers, no interrupts).
//!
//! The semihosting output names the runs in the order their brackets appear; the script
//! pairs them up.
#![no_std]
#![no_main]

use core::f32::consts::TAU;
use core::hint::black_box;
use core::ptr::{read_volatile, write_volatile};

use cortex_m_rt::{entry, exception, ExceptionFrame};
use cortex_m_semihosting::{debug, hprintln};
use firmware::hardware::{BusVoltage, CurrentSense, Encoder, EncoderError, GateDriver, PhasePwm};
use firmware::{
    BoardIdentity, Controller, CurrentCommand, CurrentFeedback, CurrentLoop, JointUnits,
    MotorPosition,
};
use panic_semihosting as _;
use protocol::{
    ArmMode, BoardConfig, Command, Hello, JointCommand, JointConfig, JointLimits, Mode,
    ReferenceMode, ServoGains, TimeoutAction, ToBoard, MAX_FRAME, PROTOCOL_VERSION, SCHEMA_HASH,
};
use sim_board::SimMotorParams;

/// Servo ticks run before measuring (the observers and filters settle, the reference fills).
const WARMUP_TICKS: u32 = 100;
/// Servo ticks measured per joint count.
const MEASURED_TICKS: u32 = 200;
/// Current-loop periods measured (one joint).
const MEASURED_PERIODS: u32 = 400;
/// Empty brackets measured to calibrate the markers' own instructions.
const CALIBRATION_BRACKETS: u32 = 8;
/// The board id in every frame.
const BOARD_ID: u8 = 1;
/// Servo rate, Hz.
const SERVO_HZ: u32 = 1000;
/// Current-loop rate, Hz.
const CURRENT_LOOP_HZ: u32 = 20_000;
/// Leader trajectory amplitude, rad, and frequency, Hz.
const LEADER_AMPLITUDE: f32 = 0.4;
/// See [`LEADER_AMPLITUDE`].
const LEADER_HZ: f32 = 0.5;
/// DC bus voltage in the feedback, V.
const BUS_VOLTS: f32 = 24.0;

/// Marker `ID`'s body: one instruction that differs between markers (so the linker cannot
/// fold them into one function) and that the optimiser cannot remove.
#[inline(always)]
fn mark<const ID: u32>() {
    // SAFETY: writes r0 only, which the asm declares clobbered.
    unsafe {
        core::arch::asm!("mov r0, #{id}", id = const ID, out("r0") _,
            options(nomem, nostack, preserves_flags));
    }
}

/// Start of a measured servo step (`servo_tick` + link out).
#[no_mangle]
#[inline(never)]
pub extern "C" fn mark_servo_begin() {
    mark::<1>();
}

/// Start of a measured Command receive.
#[no_mangle]
#[inline(never)]
pub extern "C" fn mark_receive_begin() {
    mark::<2>();
}

/// Start of a measured current-loop step.
#[no_mangle]
#[inline(never)]
pub extern "C" fn mark_current_begin() {
    mark::<3>();
}

/// Start of an empty bracket (marker overhead).
#[no_mangle]
#[inline(never)]
pub extern "C" fn mark_calibrate_begin() {
    mark::<4>();
}

/// End of any measured bracket.
#[no_mangle]
#[inline(never)]
pub extern "C" fn mark_end() {
    mark::<5>();
}

/// The empty brackets: what the script subtracts from every count.
fn calibrate() {
    for _ in 0..CALIBRATION_BRACKETS {
        mark_calibrate_begin();
        mark_end();
    }
}

/// The configuration of one joint: sim-board's default motor with CRANE-X7 joint-1 gains
/// (as the QEMU board's end-to-end test configures it).
fn joint_config() -> JointConfig {
    let params = SimMotorParams::default();
    JointConfig {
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
    }
}

/// A board configuration of `joints` identical joints, Telemetry every servo tick.
fn board_config(joints: usize) -> BoardConfig {
    BoardConfig {
        servo_hz: SERVO_HZ,
        telemetry_decimation: 1,
        diagnostics_decimation: 10,
        watchdog_timeout_ms: 100,
        timeout_action: TimeoutAction {
            damping: 0.5,
            torque_limit: 2.0,
        },
        reference: ReferenceMode::Interpolate,
        bus_voltage_min: 12.0,
        bus_voltage_max: 36.0,
        joints: core::iter::repeat_n(joint_config(), joints).collect(),
    }
}

/// Frames a message as the host does and hands it to the controller; returns the frame length.
fn deliver(controller: &mut Controller, seq: u32, msg: &ToBoard, buf: &mut [u8]) -> usize {
    let n = match protocol::encode(BOARD_ID, seq, msg, buf) {
        Ok(n) => n,
        Err(e) => panic!("frame {seq} does not encode: {e:?}"),
    };
    controller.receive(&buf[..n]);
    n
}

/// The leader's joint state at servo tick `tick` for joint `j`: (position, velocity), rad and
/// rad/s. Each joint has its own phase so the joints' values differ.
fn leader(tick: u32, j: usize) -> (f32, f32) {
    let w = TAU * LEADER_HZ;
    let t = tick as f32 / SERVO_HZ as f32;
    let phase = 0.7 * j as f32;
    let (s, c) = libm_sincos(w * t + phase);
    (LEADER_AMPLITUDE * s, LEADER_AMPLITUDE * w * c)
}

/// sin and cos, f32 (the firmware's fast approximation).
fn libm_sincos(x: f32) -> (f32, f32) {
    firmware::math::sin_cos(x)
}

/// Feedback of a follower at joint angle `theta` (rad), drawing `iq` (A).
fn feedback(units: &JointUnits, theta: f32, iq: f32) -> CurrentFeedback {
    let (turns, angle) = units.rotor_position(theta);
    CurrentFeedback {
        rotor: Ok(MotorPosition { turns, angle }),
        id: 0.0,
        iq,
        bus_voltage: BUS_VOLTS,
        ..CurrentFeedback::default()
    }
}

/// One measured servo step, link out as the B-G431B-ESC1 does it: the DMA transfer of the
/// last step's bytes has finished, so the queue drops them first (an empty queue encodes
/// every frame in place), and the next transfer starts from the queue itself (no copy).
/// `in_flight` is the bytes of the transfer running.
#[inline(never)]
fn servo_step(
    controller: &mut Controller,
    fb: &[CurrentFeedback],
    out: &mut [CurrentCommand],
    in_flight: &mut usize,
) -> usize {
    mark_servo_begin();
    controller.transmit_consume(*in_flight);
    controller.servo_tick(fb, out);
    *in_flight = controller.transmit_peek().len();
    mark_end();
    *in_flight
}

/// Configures and arms a `joints`-joint controller, then measures [`MEASURED_TICKS`] servo
/// steps (and the Command receive before each). Returns the last current command of joint 0.
fn servo_run<const J: usize>() -> CurrentCommand {
    let identity = BoardIdentity {
        board_id: BOARD_ID,
        joint_count: J as u8,
        current_loop_hz: CURRENT_LOOP_HZ,
        firmware_version: [0, 1, 0],
    };
    let mut controller = Controller::new(identity);
    let units = JointUnits::new(&joint_config().motor);
    let mut frame = [0u8; MAX_FRAME];
    let mut tx = [0u8; 256];
    let mut seq = 0u32;
    let mut next = || {
        seq += 1;
        seq
    };
    let hello = Hello {
        protocol_version: PROTOCOL_VERSION,
        schema_hash: SCHEMA_HASH,
    };
    deliver(&mut controller, next(), &ToBoard::Hello(hello), &mut frame);
    let config_len = deliver(
        &mut controller,
        next(),
        &ToBoard::Configure(board_config(J)),
        &mut frame,
    );
    if !controller.is_configured() {
        panic!(
            "Configure of {J} joints refused: {:?}",
            controller.refusals()
        );
    }
    let mut fb = [CurrentFeedback::default(); J];
    let mut out = [CurrentCommand::default(); J];
    for (j, f) in fb.iter_mut().enumerate() {
        *f = feedback(&units, leader(0, j).0, 0.0);
    }
    let mut telemetry_bytes = 0;
    let mut in_flight = 0;
    for tick in 0..WARMUP_TICKS + MEASURED_TICKS {
        let measured = tick >= WARMUP_TICKS;
        if tick == 2 {
            let arm = ToBoard::Arm(ArmMode::BilateralFollower);
            deliver(&mut controller, next(), &arm, &mut frame);
        }
        let command = Command {
            joints: (0..J)
                .map(|j| {
                    let (position, velocity) = leader(tick + 1, j);
                    JointCommand {
                        position,
                        velocity,
                        torque: 0.1,
                        compensation_torque: 0.05,
                    }
                })
                .collect(),
        };
        let n = match protocol::encode(BOARD_ID, next(), &ToBoard::Command(command), &mut frame) {
            Ok(n) => n,
            Err(e) => panic!("Command does not encode: {e:?}"),
        };
        if measured {
            mark_receive_begin();
        }
        controller.receive(&frame[..n]);
        if measured {
            mark_end();
        }
        if measured {
            telemetry_bytes = servo_step(&mut controller, &fb, &mut out, &mut in_flight);
        } else {
            controller.transmit_consume(in_flight);
            controller.servo_tick(&fb, &mut out);
            while controller.transmit(&mut tx) > 0 {}
            in_flight = 0;
        }
        // The follower tracks the leader one tick late, drawing the commanded current.
        for (j, f) in fb.iter_mut().enumerate() {
            *f = feedback(&units, leader(tick, j).0, out[j].iq_ref);
        }
    }
    let mode = controller.mode();
    if mode != Mode::BilateralFollower {
        panic!(
            "{J} joints ended in {mode:?} (fault {:?}, arm refusal {:?})",
            controller.fault(),
            controller.last_arm_refusal()
        );
    }
    hprintln!(
        "run servo joints={} ticks={} mode={:?} configure_frame={}B last_tx={}B",
        J,
        MEASURED_TICKS,
        mode,
        config_len,
        telemetry_bytes
    );
    hprintln!("run receive joints={} ticks={}", J, MEASURED_TICKS);
    out[0]
}

/// A motor stage backed by memory: volatile reads and writes of its own fields stand in for
/// the ADC, SPI and timer registers (QEMU's mps2 has no such peripherals).
struct MemoryHardware {
    /// ADC counts of the three phase currents.
    adc: [u32; 3],
    /// ADC counts of the bus voltage.
    bus: u32,
    /// 14-bit encoder frame.
    encoder: u32,
    /// Timer compare values of the three phases.
    ccr: [u32; 3],
    /// Main output enable.
    enabled: u32,
}

/// Amperes per ADC count (12-bit, ±25 A), offset 2048.
const AMPS_PER_COUNT: f32 = 50.0 / 4096.0;
/// Volts per ADC count of the bus divider.
const VOLTS_PER_COUNT: f32 = 0.0147;
/// PWM timer ticks per period.
const PWM_PERIOD_TICKS: f32 = 4250.0;

impl PhasePwm for MemoryHardware {
    fn set_duties(&mut self, duties: [f32; 3]) {
        for (ccr, duty) in self.ccr.iter_mut().zip(duties) {
            // SAFETY: a field of self.
            unsafe { write_volatile(ccr, (duty * PWM_PERIOD_TICKS) as u32) };
        }
    }
    fn enable(&mut self) {
        // SAFETY: a field of self.
        unsafe { write_volatile(&mut self.enabled, 1) };
    }
    fn disable(&mut self) {
        // SAFETY: a field of self.
        unsafe { write_volatile(&mut self.enabled, 0) };
    }
    fn brake(&mut self) {
        self.set_duties([0.0; 3]);
        self.enable();
    }
    fn is_enabled(&self) -> bool {
        // SAFETY: a field of self.
        unsafe { read_volatile(&self.enabled) != 0 }
    }
}

impl CurrentSense for MemoryHardware {
    fn phase_currents(&mut self) -> [f32; 3] {
        // SAFETY: fields of self.
        self.adc
            .each_ref()
            .map(|a| (unsafe { read_volatile(a) } as f32 - 2048.0) * AMPS_PER_COUNT)
    }
}

impl BusVoltage for MemoryHardware {
    fn bus_voltage(&mut self) -> f32 {
        // SAFETY: a field of self.
        unsafe { read_volatile(&self.bus) as f32 * VOLTS_PER_COUNT }
    }
}

impl Encoder for MemoryHardware {
    fn angle(&mut self) -> Result<f32, EncoderError> {
        // SAFETY: a field of self.
        let frame = unsafe { read_volatile(&self.encoder) };
        if frame & 0x4000 != 0 {
            return Err(EncoderError::BadData);
        }
        Ok((frame & 0x3FFF) as f32 * (TAU / 16384.0))
    }
}

impl GateDriver for MemoryHardware {
    fn fault(&mut self) -> bool {
        false
    }
}

/// One measured current-loop step.
#[inline(never)]
fn current_step(
    current_loop: &mut CurrentLoop,
    hw: &mut MemoryHardware,
    cmd: &CurrentCommand,
) -> CurrentFeedback {
    mark_current_begin();
    let fb = current_loop.step(hw, cmd);
    mark_end();
    fb
}

/// [`MEASURED_PERIODS`] current-loop steps, driving `iq_ref` with the rotor turning at a
/// steady speed and phase currents of that q current.
fn current_run(cmd: CurrentCommand) {
    let motor = joint_config().motor;
    let mut current_loop = CurrentLoop::new();
    current_loop.configure(&motor, 15.0, CURRENT_LOOP_HZ as f32);
    let mut hw = MemoryHardware {
        adc: [2048; 3],
        bus: (BUS_VOLTS / VOLTS_PER_COUNT) as u32,
        encoder: 0,
        ccr: [0; 3],
        enabled: 0,
    };
    let cmd = CurrentCommand {
        iq_ref: if cmd.iq_ref.abs() > 0.05 {
            cmd.iq_ref
        } else {
            1.0
        },
        power: firmware::PowerStage::Drive,
    };
    let mut rotor = 0.1f32;
    let mut voltage_limited = 0;
    for period in 0..MEASURED_PERIODS + 20 {
        // 300 rpm at the rotor: 31.4 rad/s mechanical.
        rotor = (rotor + 31.4 / CURRENT_LOOP_HZ as f32) % TAU;
        let electrical = rotor * motor.pole_pairs as f32;
        let phases = [0.0, -TAU / 3.0, TAU / 3.0];
        hw.encoder = ((rotor / TAU) * 16384.0) as u32 & 0x3FFF;
        for (adc, p) in hw.adc.iter_mut().zip(phases) {
            let (s, _) = firmware::math::sin_cos(electrical + p);
            *adc = (2048.0 - cmd.iq_ref * s / AMPS_PER_COUNT) as u32;
        }
        let fb = if period >= 20 {
            current_step(&mut current_loop, &mut hw, &cmd)
        } else {
            current_loop.step(&mut hw, &cmd)
        };
        voltage_limited += u32::from(fb.voltage_limited);
        black_box(fb);
    }
    hprintln!(
        "run current joints=1 ticks={} iq_ref={} voltage_limited={}",
        MEASURED_PERIODS,
        cmd.iq_ref,
        voltage_limited
    );
}

#[entry]
fn main() -> ! {
    calibrate();
    hprintln!("run calibrate joints=0 ticks={}", CALIBRATION_BRACKETS);
    let cmd = servo_run::<1>();
    servo_run::<7>();
    current_run(cmd);
    debug::exit(debug::EXIT_SUCCESS);
    loop {
        cortex_m::asm::wfi();
    }
}

#[exception]
unsafe fn HardFault(frame: &ExceptionFrame) -> ! {
    hprintln!("servo-bench: HardFault at pc {:#010x}", frame.pc());
    debug::exit(debug::EXIT_FAILURE);
    loop {
        cortex_m::asm::wfi();
    }
}
