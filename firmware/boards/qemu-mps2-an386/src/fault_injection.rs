//! Faults forced on purpose, to test the fail-safe in QEMU: `inject=<fault>@<ms>` on the
//! semihosting command line (QEMU `-append`, read with `SYS_GET_CMDLINE`), nothing on the link.
//!
//! | fault | what the control loop does | the fail-safe that must act |
//! |---|---|---|
//! | `panic` | `panic!` | the panic handler |
//! | `hardfault` | executes a permanently undefined instruction (`UDF`): a UsageFault (UNDEFINSTR), escalated to HardFault because the UsageFault handler is not enabled (SHCSR.USGFAULTENA is 0 from reset; ARMv7-M Architecture Reference Manual, fault escalation) | the HardFault handler |
//! | `stall` | spins forever where the current-loop period would run | the watchdog: its NMI, then its reset |
//!
//! `<ms>` is device time, counted in current-loop periods, from the first period in which the
//! power stage's outputs are enabled (the host armed the board): the fault always hits a bridge
//! that is switching, which is what makes its outcome worth testing. A board that is never
//! armed is never faulted. The production protocol has no message for any of this.

/// A fault to force.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fault {
    /// `panic!` in the control loop.
    Panic,
    /// A HardFault in the control loop.
    HardFault,
    /// The control loop stops (spins without returning).
    Stall,
}

/// A fault and when to force it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Injection {
    /// The fault.
    pub fault: Fault,
    /// Device time from the outputs' first enable to the fault, ms.
    pub after_ms: u32,
}

/// A command line whose `inject=` argument is not `<panic|hardfault|stall>@<ms>`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BadInjection;

/// The injection the command line asks for: the last `inject=` argument among its
/// whitespace-separated words (the first word is the program's name), if any.
pub fn parse(command_line: &str) -> Result<Option<Injection>, BadInjection> {
    let Some(arg) = command_line
        .split_ascii_whitespace()
        .rev()
        .find_map(|w| w.strip_prefix("inject="))
    else {
        return Ok(None);
    };
    let (fault, ms) = arg.split_once('@').ok_or(BadInjection)?;
    let fault = match fault {
        "panic" => Fault::Panic,
        "hardfault" => Fault::HardFault,
        "stall" => Fault::Stall,
        _ => return Err(BadInjection),
    };
    let after_ms = ms.parse().map_err(|_| BadInjection)?;
    Ok(Some(Injection { fault, after_ms }))
}

/// Decides, period by period, when the injection is due.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Injector {
    injection: Option<Injection>,
    after_periods: u64,
    enabled_at: Option<u64>,
}

impl Injector {
    /// Forces `injection` (none: never) on a loop running at `loop_hz` periods per second.
    pub fn new(injection: Option<Injection>, loop_hz: u32) -> Self {
        let after_periods =
            injection.map_or(0, |i| u64::from(i.after_ms) * u64::from(loop_hz) / 1000);
        Self {
            injection,
            after_periods,
            enabled_at: None,
        }
    }

    /// The fault to force in current-loop period `now`, given whether the outputs are enabled.
    pub fn due(&mut self, now: u64, outputs_enabled: bool) -> Option<Fault> {
        let injection = self.injection?;
        if self.enabled_at.is_none() && outputs_enabled {
            self.enabled_at = Some(now);
        }
        let since = now.checked_sub(self.enabled_at?)?;
        (since >= self.after_periods).then_some(injection.fault)
    }
}

/// Forces `fault` here and now.
#[cfg(target_arch = "arm")]
pub fn force(fault: Fault, period: u64) -> ! {
    cortex_m_semihosting::hprintln!(
        "hpm qemu-mps2-an386: injecting {:?} in current-loop period {}",
        fault,
        period
    );
    match fault {
        Fault::Panic => panic!("injected panic in current-loop period {period}"),
        Fault::HardFault => cortex_m::asm::udf(),
        Fault::Stall => loop {
            cortex_m::asm::nop();
        },
    }
}

/// Reads the semihosting command line (`SYS_GET_CMDLINE`, 0x15) into `buf`; `None` without a
/// semihosting host or when it does not fit. QEMU builds it from `-kernel` and `-append`.
#[cfg(target_arch = "arm")]
pub fn command_line(buf: &mut [u8]) -> Option<&str> {
    /// The semihosting operation that reads the command line.
    const SYS_GET_CMDLINE: u32 = 0x15;
    let mut block = [buf.as_mut_ptr() as u32, buf.len() as u32];
    // SAFETY: SYS_GET_CMDLINE writes at most block[1] bytes to block[0] (our buffer) and the
    // length into block[1]; both live until the call returns.
    let status =
        unsafe { cortex_m::asm::semihosting_syscall(SYS_GET_CMDLINE, block.as_mut_ptr() as u32) };
    if status != 0 {
        return None;
    }
    let len = (block[1] as usize).min(buf.len());
    core::str::from_utf8(&buf[..len]).ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_the_three_faults_and_refuses_the_rest() {
        let p = |s| parse(s);
        assert_eq!(p("qemu-mps2-an386"), Ok(None));
        assert_eq!(
            p("/x/qemu-mps2-an386 inject=panic@200"),
            Ok(Some(Injection {
                fault: Fault::Panic,
                after_ms: 200
            }))
        );
        assert_eq!(
            p("k inject=hardfault@0").map(|i| i.map(|i| i.fault)),
            Ok(Some(Fault::HardFault))
        );
        assert_eq!(
            p("k  inject=stall@5  ").map(|i| i.map(|i| i.fault)),
            Ok(Some(Fault::Stall))
        );
        for bad in [
            "k inject=",
            "k inject=panic",
            "k inject=oops@5",
            "k inject=stall@-1",
        ] {
            assert_eq!(p(bad), Err(BadInjection), "{bad}");
        }
    }

    #[test]
    fn due_after_the_delay_counted_from_the_first_enable() {
        let inj = Injection {
            fault: Fault::Stall,
            after_ms: 10,
        };
        let mut i = Injector::new(Some(inj), 20_000);
        // Not armed for 1000 periods: never due.
        assert!((0..1000).all(|t| i.due(t, false).is_none()));
        // Enabled at 1000: due 200 periods later, and from then on.
        assert_eq!(i.due(1000, true), None);
        assert!((1001..1200).all(|t| i.due(t, t % 2 == 0).is_none()));
        assert_eq!(i.due(1200, false), Some(Fault::Stall));
        let mut never = Injector::new(None, 20_000);
        assert!((0..100).all(|t| never.due(t, true).is_none()));
    }
}
