//! The QEMU board binary: the HPM firmware core servoing sim-board's emulated motor on
//! `qemu-system-arm -machine mps2-an386 -cpu cortex-m4`, linked to the host over UART0.
//!
//! ```text
//! qemu-system-arm -cpu cortex-m4 -machine mps2-an386 -display none -monitor none \
//!   -icount shift=0 -semihosting-config enable=on,target=native \
//!   -serial tcp:127.0.0.1:PORT,server=on,wait=on,nodelay=on -kernel qemu-mps2-an386 \
//!   [-append inject=<panic|hardfault|stall>@<ms>]
//! ```
//!
//! QEMU's exit status is the firmware's (see `qemu_board::exit`): 0 after a session that
//! left the board Stopped, 1 on a panic, 2 if the host went quiet with the board not
//! Stopped, 3 on a HardFault, 4 when the watchdog reset the machine.
//!
//! The fail-safe, as on the B-G431B-ESC1 (`b-g431b-esc1/src/main.rs`): the watchdog starts
//! first and the main loop feeds it after every period (`qemu_board::watchdog`); every fault
//! handler calls `qemu_board::fail_safe::power_stage_off` before anything else. The panic and
//! HardFault handlers then print and end the run; the NMI (the watchdog's first expiry: the
//! loop stopped) records the expiry in block RAM (`qemu_board::reset_cause`) and spins until
//! the watchdog's second expiry resets the machine. The next start finds the record, prints
//! it and ends the run with status 4.
#![no_std]
#![no_main]

use cortex_m_rt::{entry, exception, ExceptionFrame};
use cortex_m_semihosting::hprintln;
use qemu_board::exit::exit;
use qemu_board::fail_safe::{outputs_enabled, outputs_state, power_stage_off, report};
use qemu_board::power_stage::{self, OutputEnable};
use qemu_board::reset_cause::{self, Record, ResetCause};
use qemu_board::settings_store::{BlockRamStore, SETTINGS_ADDRESS};
use qemu_board::uart::UART0_BASE;
use qemu_board::watchdog::{self, Watchdog, WATCHDOG_BASE};
use qemu_board::{fault_injection, App, CmsdkUart, ExitReason, IDENTITY};

#[entry]
fn main() -> ! {
    // First, so that whatever hangs from here on is reset.
    // SAFETY: the mps2 watchdog, used by nothing else.
    let mut watchdog = unsafe { Watchdog::start(WATCHDOG_BASE) };
    // SAFETY: mps2-an386's block RAM, used for nothing else.
    if let ResetCause::Watchdog(record) = unsafe { reset_cause::take() } {
        hprintln!(
            "hpm qemu-mps2-an386: started after a watchdog reset: the loop was last fed in \
             current-loop period {}, the power stage outputs were {} when it expired; they read \
             {} now",
            record.last_fed_period,
            outputs_state(record.outputs_were_enabled == 1),
            outputs_state(outputs_enabled())
        );
        exit(ExitReason::WatchdogReset)
    }
    let mut line = [0u8; 512];
    let injection = match fault_injection::command_line(&mut line).map(fault_injection::parse) {
        None | Some(Ok(None)) => None,
        Some(Ok(Some(injection))) => Some(injection),
        Some(Err(_)) => {
            hprintln!(
                "hpm qemu-mps2-an386: inject= takes <panic|hardfault|stall>@<ms> (command line {:?})",
                fault_injection::command_line(&mut line).unwrap_or("")
            );
            exit(ExitReason::BadCommandLine)
        }
    };

    // SAFETY: block RAM above the reset record, used for nothing else.
    let mut store = unsafe { BlockRamStore::new(SETTINGS_ADDRESS) };
    // The UART's rate is a stored setting (nominal: QEMU does not time the line, and the
    // CMSDK divider bottoms out at 25 MHz / 16).
    let baud = firmware::settings::load(&mut store, IDENTITY.board_id, 1)
        .0
        .baud;
    // SAFETY: UART0 of the mps2 machine, used by nothing else.
    let uart = unsafe { CmsdkUart::new(UART0_BASE, baud) };
    // SAFETY: FPGAIO LED0, written by nothing else but the fault handlers' power_stage_off.
    let enable = unsafe { OutputEnable::new(power_stage::register_address()) };
    let joint = match qemu_board::new_joint(enable) {
        Ok(joint) => joint,
        Err(e) => panic!("emulated joint: {e}"),
    };
    hprintln!(
        "hpm qemu-mps2-an386: factory board id {} firmware {:?}, {} joint, current loop {} Hz (nominal), \
         watchdog {} counts of {} Hz per stage, fault injection {:?}",
        IDENTITY.board_id,
        IDENTITY.firmware_version,
        IDENTITY.joint_count,
        IDENTITY.current_loop_hz,
        watchdog::RELOAD,
        watchdog::WDOGCLK_HZ,
        injection
    );
    // In a static (.bss) rather than on the stack, so the board's RAM use shows in the
    // ELF's load segments, where scripts/build-boards.sh measures it.
    let Some(app) =
        cortex_m::singleton!(: App<CmsdkUart, BlockRamStore> = App::with_store(uart, joint, store))
    else {
        panic!("the application was created twice");
    };
    app.inject(injection);
    hprintln!(
        "hpm qemu-mps2-an386: settings {:?}, board id {}, baud {} (nominal; QEMU does not time          the line)",
        app.board().controller().settings_loaded(),
        app.board().controller().board_id(),
        app.board().controller().board_settings().baud
    );
    let reason = app.run(|periods| watchdog.feed(periods as u32));
    let board = app.board();
    hprintln!(
        "hpm qemu-mps2-an386: {:?} after {} current-loop periods ({} servo ticks), link {:?}, \
         longest interval between watchdog feeds {} of {} counts",
        reason,
        board.ticks(),
        board.controller().tick(),
        board.controller().link_counters(),
        watchdog.longest_interval(),
        watchdog::RELOAD
    );
    exit(reason)
}

/// A panic anywhere: power stage off first, then the message, then the end of the run.
#[panic_handler]
fn panic(info: &core::panic::PanicInfo) -> ! {
    power_stage_off();
    let (file, line) = info.location().map_or(("?", 0), |l| (l.file(), l.line()));
    report(format_args!(
        "hpm qemu-mps2-an386: panic at {}:{}, power stage outputs {}: {}",
        file,
        line,
        outputs_state(outputs_enabled()),
        info.message()
    ));
    exit(ExitReason::Panic)
}

/// A hard fault (or an escalated memory, bus or usage fault).
#[exception]
unsafe fn HardFault(frame: &ExceptionFrame) -> ! {
    power_stage_off();
    report(format_args!(
        "hpm qemu-mps2-an386: HardFault at pc {:#010x}, power stage outputs {}",
        frame.pc(),
        outputs_state(outputs_enabled())
    ));
    exit(ExitReason::Exception)
}

/// NMI: the watchdog expired once without a feed (the control loop stopped). Power stage off,
/// the record for the next start, then wait for the watchdog's reset.
#[exception]
unsafe fn NonMaskableInt() {
    let were_enabled = power_stage_off();
    // SAFETY: the mps2 watchdog (a read of its raw interrupt status).
    let expired = unsafe { watchdog::expired(WATCHDOG_BASE) };
    let last_fed = watchdog::last_fed_period();
    if !expired {
        report(format_args!(
            "hpm qemu-mps2-an386: NMI without a watchdog expiry, power stage outputs {}",
            outputs_state(outputs_enabled())
        ));
        exit(ExitReason::Exception)
    }
    // SAFETY: mps2-an386's block RAM, used for nothing else.
    unsafe { reset_cause::record(Record::new(last_fed, were_enabled)) };
    report(format_args!(
        "hpm qemu-mps2-an386: watchdog expired (last fed in current-loop period {}), power \
         stage outputs were {}, now {}; waiting for the watchdog reset",
        last_fed,
        outputs_state(were_enabled),
        outputs_state(outputs_enabled())
    ));
    qemu_board::fail_safe::wait_for_reset()
}

/// Any other exception or interrupt (none is enabled).
#[exception]
unsafe fn DefaultHandler(irqn: i16) {
    power_stage_off();
    report(format_args!(
        "hpm qemu-mps2-an386: unexpected exception {}, power stage outputs {}",
        irqn,
        outputs_state(outputs_enabled())
    ));
    exit(ExitReason::Exception)
}
