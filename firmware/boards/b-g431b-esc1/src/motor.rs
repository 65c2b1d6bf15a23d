//! The board's one motor stage as the control core sees it: every hardware trait of
//! `firmware::hardware`, delegated to the peripheral that provides it.

use crate::comparator_trip::ComparatorTrip;
use crate::current_sense::AdcCurrentSense;
use crate::encoder::AbzEncoder;
use crate::gate_driver::PowerStageMonitor;
use crate::over_current::BreakEvent;
use crate::pwm::Tim1Pwm;
use firmware::hardware::{BusVoltage, CurrentSense, Encoder, EncoderError, GateDriver, PhasePwm};

/// PWM + current sense + encoder + protection of the B-G431B-ESC1.
pub struct Esc1Motor {
    /// TIM1 inverter.
    pub pwm: Tim1Pwm,
    /// Op-amps and ADCs.
    pub sense: AdcCurrentSense,
    /// TIM4 ABZ encoder.
    pub encoder: AbzEncoder,
    /// Over-temperature and front-end faults.
    pub monitor: PowerStageMonitor,
    /// The comparator over-current trip into TIM1's break input 2.
    pub trip: ComparatorTrip,
    /// TIM1 break events seen since boot (each period with a break flag set counts once).
    pub break_count: u32,
    /// The latest TIM1 break event.
    pub last_break: BreakEvent,
}

impl PhasePwm for Esc1Motor {
    const DUTY_MAX: f32 = <Tim1Pwm as PhasePwm>::DUTY_MAX;

    #[inline(always)]
    fn set_duties(&mut self, duties: [f32; 3]) {
        self.pwm.set_duties(duties)
    }
    #[inline(always)]
    fn enable(&mut self) {
        self.pwm.enable()
    }
    #[inline(always)]
    fn disable(&mut self) {
        self.pwm.disable()
    }
    #[inline(always)]
    fn brake(&mut self) {
        self.pwm.brake()
    }
    #[inline(always)]
    fn is_enabled(&self) -> bool {
        self.pwm.is_enabled()
    }
    /// A TIM1 break (the comparator over-current trip on BRK2, or a system break on BRK):
    /// recorded with the comparators' outputs for the servo's log, and reported to the core.
    #[inline(always)]
    fn take_hardware_trip(&mut self) -> bool {
        match self.pwm.take_break() {
            Some(flags) => {
                self.break_count = self.break_count.wrapping_add(1);
                self.last_break = BreakEvent {
                    flags,
                    phases: self.trip.outputs(),
                };
                true
            }
            None => false,
        }
    }
}

impl CurrentSense for Esc1Motor {
    #[inline(always)]
    fn phase_currents(&mut self) -> [f32; 3] {
        self.sense.phase_currents()
    }
}

impl BusVoltage for Esc1Motor {
    #[inline(always)]
    fn bus_voltage(&mut self) -> f32 {
        self.sense.bus_voltage()
    }
}

impl Encoder for Esc1Motor {
    #[inline(always)]
    fn angle(&mut self) -> Result<f32, EncoderError> {
        self.encoder.angle()
    }
}

impl GateDriver for Esc1Motor {
    /// A failed start-up self-check (this board's drivers have no fault pin).
    #[inline(always)]
    fn fault(&mut self) -> bool {
        self.monitor.start_up_failed()
    }

    /// Feeds this period's NTC reading to the monitor and returns its verdict.
    #[inline(always)]
    fn over_temperature(&mut self) -> bool {
        let ntc = self.sense.ntc_raw();
        self.monitor.update(ntc)
    }
}
