//! The two loops on the chip: the thin ARM side of [`crate::glue`], which holds the logic.
//!
//! - [`CurrentLoopTask::period`] runs in the ADC interrupt (highest priority) every PWM
//!   period: acknowledges the ADC, runs [`CurrentGlue::period`] (`firmware::JointStage::step`
//!   on the motor stage, the same glue `firmware::Board` runs in the host tests, or one step
//!   of the encoder calibration), feeds the watchdog, counts overruns and cycles. It is
//!   placed in CCM SRAM (zero-wait-state code fetch).
//! - [`ServoTask::tick`] runs at the servo rate at a lower priority: the link in,
//!   `firmware::Controller::servo_tick`, [`ServoGlue::plan`], the link out, loop timing, LED
//!   and button, and the log.
//! - [`Exchange`] is the only state they share, behind RTIC's priority-ceiling lock.
//! - The current loop feeds the independent watchdog every period while the servo's
//!   heartbeat is alive; when the servo has stalled the glue holds the power stage off (its
//!   command is stale) and the feed stops, so the chip resets ([`crate::watchdog`]).

use crate::calibration::Outcome;
use crate::cycle_counter::DwtCycles;
use crate::flash_store::FlashStore;
use crate::glue::{
    led_pattern, BoardMotor, BreakNews, BreakWatch, CalibrationReport, CalibrationStart,
    CurrentGlue, Exchange, LinkEnd, ServoGlue,
};
use crate::gpio::{Button, Led};
use crate::link::Link;
use crate::motor::Esc1Motor;
use crate::over_current::BreakEvent;
use crate::scaling;
use crate::watchdog::Iwdg;
use firmware::{Controller, CurrentCommand};
use protocol::Mode;

impl BoardMotor for Esc1Motor {
    #[inline(always)]
    fn reverse_encoder(&mut self) {
        self.encoder.reverse();
    }
    #[inline(always)]
    fn encoder_indexed(&self) -> bool {
        self.encoder.is_indexed()
    }
    #[inline(always)]
    fn encoder_reversed(&self) -> bool {
        self.encoder.is_reversed()
    }
    #[inline(always)]
    fn ntc_raw(&self) -> u16 {
        self.sense.ntc_raw()
    }
    fn set_trip_current_max(&mut self, current_max: f32) {
        self.trip.set_current_max(current_max);
    }
    #[inline(always)]
    fn breaks(&self) -> (u32, BreakEvent, f32) {
        (self.break_count, self.last_break, self.trip.trip_current())
    }
}

/// State owned by the current-loop interrupt.
pub struct CurrentLoopTask {
    /// The motor stage.
    pub motor: Esc1Motor,
    iwdg: Iwdg,
    glue: CurrentGlue,
}

impl CurrentLoopTask {
    /// An unconfigured current loop (power stays off) on `motor`, feeding `iwdg`.
    pub fn new(motor: Esc1Motor, iwdg: Iwdg) -> Self {
        Self {
            motor,
            iwdg,
            glue: CurrentGlue::new(),
        }
    }

    /// One PWM period (call from the ADC end-of-sequence interrupt). Returns whether a servo
    /// tick is due.
    #[link_section = ".ccmram.text.current_period"]
    #[inline(never)]
    pub fn period(&mut self, x: &mut Exchange) -> bool {
        let start = DwtCycles::now();
        self.motor.sense.acknowledge();
        let outcome = self.glue.period(&mut self.motor, x);
        if outcome.feed_watchdog {
            self.iwdg.feed();
        }
        // The next sequence already finished: this period ran into the next one.
        if self.motor.sense.sequence_done() {
            x.overruns = x.overruns.saturating_add(1);
        }
        x.current_cycles = DwtCycles::now().wrapping_sub(start);
        outcome.servo_due
    }
}

/// State owned by the servo task.
pub struct ServoTask {
    /// The joint controller (servo, modes, faults, link protocol).
    pub controller: Controller,
    store: FlashStore,
    link: Link,
    led: Led,
    button: Button,
    glue: ServoGlue,
    ticks: u32,
    last_mode: Mode,
    last_over_temperature: bool,
    hot_raw: u16,
    breaks: BreakWatch,
}

fn mode_name(m: Mode) -> &'static str {
    match m {
        Mode::Stopped => "Stopped",
        Mode::PositionHold => "PositionHold",
        Mode::Torque => "Torque",
        Mode::BilateralFollower => "BilateralFollower",
        Mode::BilateralLeader => "BilateralLeader",
        Mode::Timeout => "Timeout",
        Mode::Fault => "Fault",
        Mode::Homing => "Homing",
    }
}

impl ServoTask {
    /// The servo side of the board.
    pub fn new(
        controller: Controller,
        store: FlashStore,
        link: Link,
        led: Led,
        button: Button,
    ) -> Self {
        Self {
            controller,
            store,
            link,
            led,
            button,
            glue: ServoGlue::new(),
            ticks: 0,
            last_mode: Mode::Stopped,
            last_over_temperature: false,
            hot_raw: scaling::ntc_raw_at(crate::board::OVER_TEMPERATURE_C),
            breaks: BreakWatch::new(),
        }
    }

    /// One servo tick; `exchange` is the shared [`Exchange`] behind its RTIC lock.
    pub fn tick(&mut self, exchange: &mut impl rtic::Mutex<T = Exchange>) {
        let start = DwtCycles::now();
        let Self {
            controller, link, ..
        } = self;
        link.receive(|bytes| controller.receive(bytes));
        // The last tick's transfer is over (it takes ~0.2 ms of the 1 ms tick at 2 Mbaud):
        // drop its bytes now, so that this tick's frames find the queue empty and are
        // encoded in place.
        if let Some(sent) = link.take_finished() {
            controller.transmit_consume(sent);
        }
        let (feedback, current_cycles, overruns) = exchange.lock(|x| x.take_feedback());
        for _ in 0..overruns {
            controller.record_overrun();
        }
        let mut out = [CurrentCommand::default()];
        controller.servo_tick(&[feedback], &mut out);
        let mode = controller.mode();
        let joint = controller.board_settings().joints.first().copied();
        let mut plan = self.glue.plan(
            controller.config_generation(),
            controller.motor_config(0).map(|(m, c)| (m, c, joint)),
            controller.servo_hz(),
            mode,
            self.button.pressed(),
            feedback.bus_voltage,
        );
        plan.link_start = controller.take_calibration_start().map(|r| r.current);
        plan.link_abort = controller.calibration_abort_requested();
        let back = exchange.lock(|x| x.hand_over(out[0], &plan));
        self.log_breaks(back.breaks);
        let Self {
            controller, link, ..
        } = self;
        let temperature = scaling::ntc_celsius(back.ntc_raw);
        controller.set_board_temperature(temperature);
        // The link calibration runs in the current loop; its step and end go to the
        // controller, which reports them and stores a result (below).
        if let Some(step) = back.link_step {
            controller.calibration_progress(0, step);
        }
        match back.link_end {
            Some(LinkEnd::Finished(result)) => {
                match &result {
                    Ok(r) => defmt::info!(
                        "link calibration done: R {} Ω, L {} H, encoder offset {} rad, direction {}",
                        r.resistance,
                        r.inductance,
                        r.encoder_offset,
                        r.encoder_direction
                    ),
                    Err(_) => defmt::warn!("link calibration failed (reported to the host)"),
                }
                controller.calibration_finished(0, result);
            }
            Some(LinkEnd::Aborted) => {
                defmt::info!("link calibration aborted, power stage off");
                controller.calibration_aborted();
            }
            None => {}
        }
        // Settings writes: only ever pending while Stopped (the controller refuses
        // SetSettings otherwise). The erase stalls the chip for up to 40 ms (flash_store.rs).
        if let Some(pending) = controller.pending_store() {
            let mut block = [0u8; firmware::settings::SETTINGS_BLOCK_LEN];
            let ok = match firmware::settings::encode(pending, 1, &mut block) {
                Ok(()) => match firmware::settings::SettingsStore::write(&mut self.store, &block) {
                    Ok(()) => true,
                    Err(e) => {
                        defmt::error!("settings not stored: flash {}", e);
                        false
                    }
                },
                Err(_) => false,
            };
            if ok {
                defmt::info!("settings stored in flash page 63; id, baud and encoder apply at the next reset");
            }
            controller.store_finished(ok);
        }
        // Link out, no copy: the transfer starts from the transmit queue itself.
        if let Some(sent) = link.take_finished() {
            controller.transmit_consume(sent);
            // SAFETY: the controller (a 'static RTIC resource in SRAM) keeps the peeked bytes
            // queued and untouched until `transmit_consume`, which runs only once the
            // transfer is over.
            unsafe { link.start(controller.transmit_peek()) };
        }
        let servo_cycles = DwtCycles::now().wrapping_sub(start);
        controller.record_timing(current_cycles, servo_cycles);

        match plan.calibration {
            CalibrationStart::Start(c) => {
                defmt::info!("calibration started (modulation {})", c.modulation)
            }
            CalibrationStart::NeedsConfigure => {
                defmt::warn!("calibration needs an accepted Configure (pole pairs, resistance)")
            }
            CalibrationStart::Idle => {}
        }
        if let Some(r) = back.report {
            log_calibration(r, back.reversed);
        }
        if mode != self.last_mode {
            defmt::info!("mode {} → {}", mode_name(self.last_mode), mode_name(mode));
            if mode == Mode::Fault {
                let f = controller.fault();
                defmt::error!("fault code {} on joint {}", f.code as u8, f.joint);
            }
            self.last_mode = mode;
        }
        let hot = back.ntc_raw >= self.hot_raw;
        if hot != self.last_over_temperature {
            let t = temperature.unwrap_or(f32::NAN);
            defmt::warn!(
                "board temperature {} °C (limit {})",
                t,
                crate::board::OVER_TEMPERATURE_C
            );
            self.last_over_temperature = hot;
        }
        self.ticks = self.ticks.wrapping_add(1);
        self.led.set(led_pattern(
            mode,
            back.calibrating,
            back.indexed,
            self.ticks,
            controller.servo_hz(),
        ));
    }
}

impl ServoTask {
    /// Logs a TIM1 break episode (distinct from the software over-current trip, which the
    /// core reports as the same OverCurrent fault) when it starts and when the flags stay
    /// clear again, and each new hardware trip level.
    fn log_breaks(&mut self, (count, event, trip_a): (u32, BreakEvent, f32)) {
        let (news, level) = self.breaks.update(count, trip_a);
        match news {
            Some(BreakNews::Started) if event.over_current() => defmt::error!(
                "hardware over-current trip: TIM1 break 2 cut the bridge (comparators U/V/W high: {=u8:03b}); latched as OverCurrent, Stop clears it",
                event.phases
            ),
            Some(BreakNews::Started) => defmt::error!(
                "TIM1 break 1 cut the bridge (system break: {}, TIM1_SR {=u32:#x}); latched as OverCurrent, Stop clears it",
                event.system(),
                event.flags
            ),
            Some(BreakNews::Cleared { periods }) => defmt::warn!(
                "TIM1 break flags clear again after {} current-loop periods",
                periods
            ),
            None => {}
        }
        if let Some(a) = level {
            defmt::info!("hardware over-current trip at {} A", a);
        }
    }
}

fn log_calibration(r: CalibrationReport, reversed: bool) {
    match r {
        CalibrationReport::Finished(Outcome::Done(c)) => {
            defmt::info!(
                "calibration done: encoder_offset = {} rad, measured pole pairs {}, hysteresis {} rad, encoder reversed: {}",
                c.encoder_offset,
                c.measured_pole_pairs,
                c.hysteresis,
                reversed
            );
            if reversed {
                defmt::warn!("the encoder counts against the field: store encoder_direction -1 (hpm config set --encoder-direction -1, then reset) or swap two motor leads, and re-run");
            }
        }
        CalibrationReport::Finished(Outcome::Reversed) => {
            defmt::error!(
                "calibration: encoder still reversed after flipping it (check the A/B wiring)"
            )
        }
        CalibrationReport::Finished(Outcome::NoMotion) => {
            defmt::error!(
                "calibration: rotor did not move (motor leads, bus voltage, calibration current)"
            )
        }
        CalibrationReport::Finished(Outcome::PolePairMismatch(p)) => {
            defmt::error!(
                "calibration: sweep implies {} pole pairs, configured differently",
                p
            )
        }
        CalibrationReport::Finished(Outcome::NoIndex) => {
            defmt::error!("calibration: no encoder index within 1.5 turns (Z wiring, encoder mode)")
        }
        CalibrationReport::Finished(Outcome::EncoderFailed) => {
            defmt::error!("calibration: encoder lost counts during the sweep")
        }
        CalibrationReport::AbortedOverCurrent => defmt::error!("calibration aborted: over-current"),
        CalibrationReport::AbortedGateFault => {
            defmt::error!("calibration aborted: power-stage fault (failed start-up check)")
        }
        CalibrationReport::AbortedOverTemperature => {
            defmt::error!("calibration aborted: board over-temperature")
        }
        CalibrationReport::AbortedByCommand => {
            defmt::warn!("calibration aborted: host asked for power")
        }
        CalibrationReport::AbortedServoStalled => {
            defmt::error!("calibration aborted: servo task stalled")
        }
    }
}
