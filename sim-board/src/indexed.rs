//! An incremental (ABZ) encoder's view of a motor stage: no absolute angle until the rotor
//! has passed the index once since power-on, then angles measured from the index.
//!
//! What a board such as the B-G431B-ESC1 (TIM4 in encoder mode, index captured on Z) reads
//! before and after its index; the calibration's index search is tested against it.

use core::f32::consts::{PI, TAU};
use firmware::hardware::{BusVoltage, CurrentSense, Encoder, EncoderError, GateDriver, PhasePwm};

/// A stage `H` whose encoder is read through an index at a fixed angle (see the module docs).
pub struct IndexedEncoder<H> {
    inner: H,
    /// The index's angle of `inner`'s encoder, rad; `None`: it never comes (Z not wired).
    index: Option<f32>,
    seen: bool,
    last: Option<f32>,
}

/// `x` (rad) wrapped into `0.0..TAU`.
fn wrap(x: f32) -> f32 {
    let r = x - TAU * libm::floorf(x / TAU);
    if r >= TAU {
        0.0
    } else {
        r
    }
}

impl<H> IndexedEncoder<H> {
    /// `inner` with its index at angle `index` (rad) of `inner`'s encoder.
    pub fn new(inner: H, index: f32) -> Self {
        Self {
            inner,
            index: Some(wrap(index)),
            seen: false,
            last: None,
        }
    }

    /// `inner` with an encoder whose index never comes (Z not wired): it never answers.
    pub fn without_index(inner: H) -> Self {
        Self {
            inner,
            index: None,
            seen: false,
            last: None,
        }
    }

    /// Whether the rotor has passed the index (the angle is absolute).
    pub fn indexed(&self) -> bool {
        self.seen
    }

    /// The wrapped stage.
    pub fn inner(&self) -> &H {
        &self.inner
    }

    /// The wrapped stage, mutable (to step the motor).
    pub fn inner_mut(&mut self) -> &mut H {
        &mut self.inner
    }

    /// Whether moving from `from` to `to` (rad, by the shorter way) passes the index.
    fn passes_index(&self, from: f32, to: f32) -> bool {
        let Some(index) = self.index else {
            return false;
        };
        let mut step = to - from;
        if step > PI {
            step -= TAU;
        } else if step < -PI {
            step += TAU;
        }
        let ahead = wrap(index - from);
        if step >= 0.0 {
            ahead <= step
        } else {
            ahead == 0.0 || TAU - ahead <= -step
        }
    }
}

impl<H: Encoder> Encoder for IndexedEncoder<H> {
    /// `NoResponse` until the index has been passed, then the angle from the index, rad.
    fn angle(&mut self) -> Result<f32, EncoderError> {
        let a = self.inner.angle()?;
        if !self.seen {
            self.seen = self.last.is_some_and(|from| self.passes_index(from, a));
            self.last = Some(a);
            if !self.seen {
                return Err(EncoderError::NoResponse);
            }
        }
        Ok(wrap(a - self.index.unwrap_or(0.0)))
    }
}

impl<H: PhasePwm> PhasePwm for IndexedEncoder<H> {
    const DUTY_MAX: f32 = H::DUTY_MAX;
    fn set_duties(&mut self, duties: [f32; 3]) {
        self.inner.set_duties(duties)
    }
    fn enable(&mut self) {
        self.inner.enable()
    }
    fn disable(&mut self) {
        self.inner.disable()
    }
    fn brake(&mut self) {
        self.inner.brake()
    }
    fn is_enabled(&self) -> bool {
        self.inner.is_enabled()
    }
    fn take_hardware_trip(&mut self) -> bool {
        self.inner.take_hardware_trip()
    }
}

impl<H: CurrentSense> CurrentSense for IndexedEncoder<H> {
    fn phase_currents(&mut self) -> [f32; 3] {
        self.inner.phase_currents()
    }
}

impl<H: BusVoltage> BusVoltage for IndexedEncoder<H> {
    fn bus_voltage(&mut self) -> f32 {
        self.inner.bus_voltage()
    }
}

impl<H: GateDriver> GateDriver for IndexedEncoder<H> {
    fn fault(&mut self) -> bool {
        self.inner.fault()
    }
    fn over_temperature(&mut self) -> bool {
        self.inner.over_temperature()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Turning(f32);
    impl Encoder for Turning {
        fn angle(&mut self) -> Result<f32, EncoderError> {
            Ok(self.0)
        }
    }

    #[test]
    fn answers_only_after_the_index_and_from_it() {
        let mut e = IndexedEncoder::new(Turning(5.0), 6.0);
        assert_eq!(e.angle(), Err(EncoderError::NoResponse));
        e.inner_mut().0 = 5.9;
        assert_eq!(e.angle(), Err(EncoderError::NoResponse));
        // Forward through the index at 6.0 rad.
        e.inner_mut().0 = 6.1;
        let a = e.angle().expect("indexed");
        assert!(e.indexed() && (a - 0.1).abs() < 1e-5, "{a}");
        // Backwards through it and on: absolute from now on.
        e.inner_mut().0 = 1.0;
        let a = e.angle().expect("stays indexed");
        assert!((a - (1.0 + TAU - 6.0)).abs() < 1e-5, "{a}");
    }

    #[test]
    fn the_index_is_found_in_either_direction_and_across_zero() {
        let mut back = IndexedEncoder::new(Turning(0.2), 0.1);
        assert!(back.angle().is_err());
        back.inner_mut().0 = 0.05;
        assert!(back.angle().is_ok(), "backwards through the index");
        let mut across = IndexedEncoder::new(Turning(6.2), 0.05);
        assert!(across.angle().is_err());
        across.inner_mut().0 = 0.1;
        assert!(
            across.angle().is_ok(),
            "forwards through zero and the index"
        );
        let mut short = IndexedEncoder::new(Turning(6.2), 0.5);
        assert!(short.angle().is_err());
        short.inner_mut().0 = 0.1;
        assert!(
            short.angle().is_err(),
            "through zero, not as far as the index"
        );
        let mut none = IndexedEncoder::without_index(Turning(0.0));
        for k in 0..100 {
            none.inner_mut().0 = (k as f32 * 0.5) % TAU;
            assert_eq!(none.angle(), Err(EncoderError::NoResponse));
        }
    }
}
