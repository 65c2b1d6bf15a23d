//! HPM joint controller on the ST B-G431B-ESC1: one joint, RTIC 2.
//!
//! | task | bound to | priority | rate | does |
//! |---|---|---|---|---|
//! | `current_loop` | ADC1_2 (ADC2 end of injected sequence) | 3 (highest) | 20 kHz | `CurrentLoop::step`, calibration |
//! | `servo` | TIM7 (pended by `current_loop`) | 2 | 1 kHz (`servo_hz`) | link in/out, `Controller::servo_tick` |
//! | `idle` | — | 0 | — | sleeps |
//!
//! The servo interrupt is pended by the current loop every `current_loop_hz / servo_hz`
//! periods, so the two rates stay locked to the PWM exactly as `firmware::Board` models them.
//! See the crate docs (`src/lib.rs`) for why RTIC 2, and docs/flashing.md for bring-up.
//!
//! Fault handlers (HardFault, NMI, unexpected interrupts, panic) call
//! `g431::fail_safe::power_stage_off` before anything else, log, and spin with interrupts
//! masked: the current loop stops feeding the independent watchdog, which resets the chip
//! within ≈ 2 ms (`g431::watchdog`). A fault before the watchdog starts (end of `init`) spins
//! with the power stage off until a reset.
#![no_std]
#![no_main]

use cortex_m_rt::{exception, ExceptionFrame};
use defmt_rtt as _;
use g431::fail_safe::power_stage_off;

/// Spins until the watchdog resets the chip (interrupts stay masked).
fn wait_for_reset() -> ! {
    loop {
        cortex_m::asm::nop();
    }
}

/// A panic anywhere: power stage off first, then where it happened and its message when
/// that is a plain string. A formatted message (one with arguments, such as a bounds check's
/// lengths) is not rendered: that would link `core::fmt` (≈ 3 KB of flash) for this one log
/// line; its source line is named instead.
#[panic_handler]
fn panic(info: &core::panic::PanicInfo) -> ! {
    power_stage_off();
    let (file, line, column) = info
        .location()
        .map_or(("?", 0, 0), |l| (l.file(), l.line(), l.column()));
    let message = info
        .message()
        .as_str()
        .unwrap_or("(formatted message, see the source line)");
    defmt::error!(
        "panic at {=str}:{=u32}:{=u32}, power stage off: {=str}",
        file,
        line,
        column,
        message
    );
    wait_for_reset()
}

/// A hard fault (or an escalated memory, bus or usage fault).
#[exception]
unsafe fn HardFault(frame: &ExceptionFrame) -> ! {
    power_stage_off();
    defmt::error!("HardFault at pc {=u32:#010x}, power stage off", frame.pc());
    wait_for_reset()
}

/// NMI: the clock security system saw the crystal fail (TIM1's break has already cleared
/// MOE in hardware), or a flash double-ECC error.
#[exception]
unsafe fn NonMaskableInt() {
    power_stage_off();
    g431::clocks::acknowledge_clock_failure();
    defmt::error!("NMI (crystal failure or flash ECC error), power stage off");
    wait_for_reset()
}

/// An interrupt with no handler.
#[exception]
unsafe fn DefaultHandler(irqn: i16) {
    power_stage_off();
    defmt::error!("unexpected interrupt {}, power stage off", irqn);
    wait_for_reset()
}

/// Parses a decimal `u8` at compile time (for version numbers and the board id).
const fn parse_u8(s: &str) -> u8 {
    let b = s.as_bytes();
    let mut v: u32 = 0;
    let mut i = 0;
    while i < b.len() {
        v = v * 10 + (b[i] - b'0') as u32;
        i += 1;
    }
    if v > 255 {
        panic!("value does not fit a u8");
    }
    v as u8
}

const FIRMWARE_VERSION: [u8; 3] = [
    parse_u8(env!("CARGO_PKG_VERSION_MAJOR")),
    parse_u8(env!("CARGO_PKG_VERSION_MINOR")),
    parse_u8(env!("CARGO_PKG_VERSION_PATCH")),
];

#[rtic::app(device = stm32g4::stm32g431, peripherals = true)]
mod app {
    use super::FIRMWARE_VERSION;
    use firmware::settings;
    use firmware::{BoardIdentity, Controller};
    use g431::board::{FACTORY_BOARD_ID, PWM_HZ};
    use g431::comparator_trip::ComparatorTrip;
    use g431::control::{CurrentLoopTask, ServoTask};
    use g431::current_sense::AdcCurrentSense;
    use g431::cycle_counter::DwtCycles;
    use g431::encoder::AbzEncoder;
    use g431::flash_store::{FlashStore, SETTINGS_ADDRESS};
    use g431::gate_driver::PowerStageMonitor;
    use g431::glue::Exchange;
    use g431::gpio::{self, Button, Led};
    use g431::link::{Link, RX_LEN};
    use g431::motor::Esc1Motor;
    use g431::pwm::Tim1Pwm;
    use g431::watchdog::{self, Iwdg};
    use g431::{ccm, clocks, fail_safe, reset_cause};
    use protocol::SettingsLoad;
    use stm32g4::stm32g431::Interrupt;

    #[shared]
    struct Shared {
        exchange: Exchange,
    }

    #[local]
    struct Local {
        current: CurrentLoopTask,
        servo: ServoTask,
    }

    #[init(local = [rx: [u8; RX_LEN] = [0; RX_LEN]])]
    fn init(cx: init::Context) -> (Shared, Local) {
        ccm::load();
        let mut core = cx.core;
        let dp = cx.device;
        let reset = reset_cause::take(&dp.RCC);
        fail_safe::freeze_on_debug_halt(&dp.DBGMCU);
        let clock = clocks::init(&dp.RCC, &dp.PWR, &dp.FLASH);
        fail_safe::lock_faults_to_break(&dp.SYSCFG);
        gpio::enable_clocks(&dp.RCC);
        let _cycles = DwtCycles::new(&mut core.DCB, &mut core.DWT);
        let mut monitor = PowerStageMonitor::new();
        // The board's own settings (id, baud, encoder), read before anything uses them.
        let mut store = FlashStore::new(dp.FLASH);
        let (stored, loaded) = settings::load(&mut store, FACTORY_BOARD_ID, 1);
        match loaded {
            SettingsLoad::Stored => defmt::info!("settings from flash at {=u32:#x}", SETTINGS_ADDRESS),
            SettingsLoad::NeverConfigured => defmt::warn!(
                "never configured: defaults (board id {}, {} baud, {} encoder counts, direction +1); set them with `hpm config set`",
                stored.board_id,
                stored.baud,
                settings::DEFAULT_ENCODER_COUNTS
            ),
            SettingsLoad::Refused(f) => defmt::error!(
                "stored settings refused ({}); running on defaults, arming refused until `hpm config set`",
                g431::flash_store::fault_name(&f)
            ),
        }
        let joint = stored.joints.first().copied();
        let encoder_counts = joint.map_or(settings::DEFAULT_ENCODER_COUNTS, |j| j.encoder_counts);
        let encoder_reversed = joint.is_some_and(|j| j.encoder_direction < 0);
        let baud = stored.baud;
        defmt::info!(
            "B-G431B-ESC1 board {} firmware {}.{}.{}, reset by {}, {} bytes of code in CCM",
            stored.board_id,
            FIRMWARE_VERSION[0],
            FIRMWARE_VERSION[1],
            FIRMWARE_VERSION[2],
            reset,
            ccm::size()
        );
        match clock {
            Ok(source) => defmt::info!("clock from {}", source),
            Err(e) => {
                defmt::error!("clock start-up failed: {}; power stage stays off", e);
                monitor.set_start_up_failed();
            }
        }

        let led = Led::configure();
        let button = Button::configure();
        let mut pwm = Tim1Pwm::new(dp.TIM1, &dp.RCC);
        let mut sense =
            AdcCurrentSense::new(dp.ADC1, dp.ADC2, &dp.ADC12_COMMON, &dp.OPAMP, &dp.RCC);
        match sense.calibrate_offsets() {
            Ok(o) => defmt::info!("current-sense offsets {} {} {} counts", o[0], o[1], o[2]),
            Err(e) => {
                let o = sense.offsets();
                defmt::error!(
                    "current sense unusable: {} (offsets {} {} {}); power stage stays off",
                    e,
                    o[0],
                    o[1],
                    o[2]
                );
                monitor.set_start_up_failed();
            }
        }
        // The hardware over-current trip: comparator thresholds over the measured
        // zero-current inputs, then routed to TIM1's break input 2.
        let bias = match sense.comparator_bias() {
            Ok(b) => {
                defmt::info!(
                    "over-current comparator inputs at zero current {} {} {} counts",
                    b[0],
                    b[1],
                    b[2]
                );
                Some(b)
            }
            Err(e) => {
                defmt::error!("over-current comparator inputs not measured: {}", e);
                None
            }
        };
        let (trip, armed) = ComparatorTrip::new(dp.DAC1, dp.DAC3, dp.COMP, &dp.RCC, bias);
        match armed {
            Ok(()) => {
                pwm.route_comparators_to_break();
                defmt::info!(
                    "hardware over-current trip armed at {} A (DAC codes {} {} {}) until Configure",
                    trip.trip_current(),
                    trip.codes()[0],
                    trip.codes()[1],
                    trip.codes()[2]
                );
            }
            Err(e) => {
                defmt::error!(
                    "hardware over-current trip not armed: {}; power stage stays off",
                    e
                );
                monitor.set_start_up_failed();
            }
        }
        let encoder = AbzEncoder::new(dp.TIM4, &dp.RCC, encoder_reversed, encoder_counts);
        let link = Link::new(baud, dp.USART2, dp.DMA1, &dp.DMAMUX, &dp.RCC, cx.local.rx);

        let identity = BoardIdentity {
            board_id: FACTORY_BOARD_ID,
            joint_count: 1,
            current_loop_hz: PWM_HZ,
            firmware_version: FIRMWARE_VERSION,
        };
        let controller = Controller::with_settings(identity, stored, loaded);
        // Last: from here on the current loop must feed it every period.
        let (iwdg, started) = Iwdg::start(dp.IWDG);
        match started {
            Ok(()) => defmt::info!(
                "watchdog {}..{} µs",
                watchdog::TIMEOUT_US_MIN,
                watchdog::TIMEOUT_US_MAX
            ),
            Err(_) => {
                defmt::error!("watchdog set-up timed out; power stage stays off");
                monitor.set_start_up_failed();
            }
        }
        sense.listen();
        let motor = Esc1Motor {
            pwm,
            sense,
            encoder,
            monitor,
            trip,
            break_count: 0,
            last_break: Default::default(),
        };
        (
            Shared {
                exchange: Exchange::new(),
            },
            Local {
                current: CurrentLoopTask::new(motor, iwdg),
                servo: ServoTask::new(controller, store, link, led, button),
            },
        )
    }

    #[idle]
    fn idle(_: idle::Context) -> ! {
        loop {
            cortex_m::asm::wfi();
        }
    }

    /// The current loop: every PWM period, at the highest priority.
    #[task(binds = ADC1_2, priority = 3, shared = [exchange], local = [current])]
    fn current_loop(mut cx: current_loop::Context) {
        let current = cx.local.current;
        let due = cx.shared.exchange.lock(|x| current.period(x));
        if due {
            rtic::pend(Interrupt::TIM7);
        }
    }

    /// The joint servo: every `current_loop_hz / servo_hz` periods, below the current loop.
    #[task(binds = TIM7, priority = 2, shared = [exchange], local = [servo])]
    fn servo(cx: servo::Context) {
        let mut exchange = cx.shared.exchange;
        cx.local.servo.tick(&mut exchange);
    }
}
