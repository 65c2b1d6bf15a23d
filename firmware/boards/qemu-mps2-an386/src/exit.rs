//! How the firmware ends a QEMU run, and the status QEMU then exits with.
//!
//! | status | meaning |
//! |---|---|
//! | 0 | the host went quiet for [`crate::IDLE_EXIT_S`] of device time while the board was Stopped: a clean end of session |
//! | 1 | a panic: the handler turned the power stage off, printed the message and exited |
//! | 2 | the host went quiet while the board was not Stopped (energised, Timeout or Fault) |
//! | 3 | a HardFault or another unexpected exception (power stage off first, as for a panic) |
//! | 4 | the firmware started again after the watchdog reset the machine (the control loop had stopped; its NMI turned the power stage off): this run reports that and ends |
//! | 5 | the semihosting command line has an `inject=` argument that is not `<panic\|hardfault\|stall>@<ms>` |
//!
//! A panic or HardFault ends the run at once, after the power stage is off: on QEMU nothing
//! would follow but the watchdog's reset, which the stall shows.
//!
//! The status travels through the Arm semihosting call `SYS_EXIT_EXTENDED` (0x20) with the
//! reason `ADS_Stopped_ApplicationExit` and the status as subcode, which QEMU returns as its
//! own exit status (`-semihosting-config enable=on`).

use protocol::Mode;

/// Why the firmware ends the run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ExitReason {
    /// No valid frame for the idle time, with the board Stopped.
    HostQuietWhileStopped,
    /// No valid frame for the idle time, with the board in this other mode.
    HostQuietWhile(Mode),
    /// A panic.
    Panic,
    /// A HardFault or an unexpected exception.
    Exception,
    /// The watchdog reset the machine (reported by the firmware's next start).
    WatchdogReset,
    /// An `inject=` argument that could not be parsed.
    BadCommandLine,
}

impl ExitReason {
    /// The status QEMU exits with.
    pub fn status(self) -> u32 {
        match self {
            ExitReason::HostQuietWhileStopped => 0,
            ExitReason::Panic => 1,
            ExitReason::HostQuietWhile(_) => 2,
            ExitReason::Exception => 3,
            ExitReason::WatchdogReset => 4,
            ExitReason::BadCommandLine => 5,
        }
    }
}

/// `ADS_Stopped_ApplicationExit`, the reason code of a program that ended by itself.
pub const ADS_STOPPED_APPLICATION_EXIT: u32 = 0x2_0026;
/// The semihosting operation that exits with a status (`SYS_EXIT_EXTENDED`).
pub const SYS_EXIT_EXTENDED: u32 = 0x20;

/// Ends the QEMU run with `reason`'s status. Loops if no debugger or QEMU is listening.
#[cfg(target_arch = "arm")]
pub fn exit(reason: ExitReason) -> ! {
    let block = [ADS_STOPPED_APPLICATION_EXIT, reason.status()];
    // SAFETY: SYS_EXIT_EXTENDED reads the two-word block its argument points to; `block`
    // lives until the call returns (it returns only without a semihosting host).
    unsafe {
        cortex_m::asm::semihosting_syscall(SYS_EXIT_EXTENDED, block.as_ptr() as u32);
    }
    loop {
        cortex_m::asm::wfi();
    }
}
