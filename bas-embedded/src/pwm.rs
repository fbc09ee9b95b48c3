//! Codes to PWM duty cycles through embedded-hal 1.0's [`SetDutyCycle`].
//!
//! A code k of a dimension with n levels becomes the duty `⌊k · max / (n - 1)⌋` of a timer
//! whose full scale is `max = max_duty_cycle()`: code 0 is 0 % and the largest code is
//! exactly 100 %. A dimension with `max + 1` levels (a 20 kHz PWM at 72 MHz: ARR = 3,599,
//! 3,600 levels) maps every code to itself, the compare value, with no rounding. The ratio
//! is turned into one 48-bit multiplier when the channel is set up, so the hot path is a
//! multiply and a shift, no division (`SetDutyCycle::set_duty_cycle_fraction` divides, and
//! a division by a runtime value is a panic path).
//!
//! The scale maps a code's *place*: it is the actuator's value on an evenly spaced
//! dimension only. For a cubic, logarithmic or listed dimension drive the actuator with the
//! code's value ([`Controller::action_value`](crate::Controller::action_value)) or a table of
//! your own.
//!
//! ```
//! use bas_embedded::{action::Dimension, pwm::DutyScale};
//! let force = Dimension::even(-50.0, 50.0, 256);
//! let scale = DutyScale::new(1000, &force);
//! assert_eq!((scale.duty(0), scale.duty(128), scale.duty(255)), (0, 501, 1000));
//! let timer = Dimension::even(-50.0, 50.0, 3600);
//! let scale = DutyScale::new(3599, &timer);
//! assert_eq!((scale.duty(0), scale.duty(1234), scale.duty(3599)), (0, 1234, 3599));
//! ```
use embedded_hal::pwm::SetDutyCycle;

use crate::action::Dimension;

/// `code ↦ ⌊code · max / (n - 1)⌋` as `(code · m) >> 32` with `m = ⌈max · 2^32 / (n - 1)⌉`.
///
/// Exact for every code: the multiplier's excess over the true ratio adds less than
/// `code / 2^32 < 1 / (n - 1)` to the quotient, and the quotient's fractional part is a
/// multiple of `1 / (n - 1)`, so the floor never moves.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct DutyScale {
    m: u64,
    max_code: u16,
    max_duty: u16,
}

impl DutyScale {
    /// The scale from codes of `dim` to duty cycles of full scale `max_duty` (set-up time:
    /// one long division, by shift and subtract).
    pub fn new(max_duty: u16, dim: &Dimension) -> Self {
        let max_code = dim.max_code().max(1);
        let m = div_ceil(u64::from(max_duty) << 32, u64::from(max_code));
        DutyScale {
            m,
            max_code,
            max_duty,
        }
    }

    /// The duty cycle of `code` (codes above the largest saturate to full scale).
    #[inline]
    pub fn duty(&self, code: u16) -> u16 {
        let k = code.min(self.max_code);
        // k < 2^16, m < 2^48: the product fits u64.
        ((u64::from(k).wrapping_mul(self.m) >> 32) as u16).min(self.max_duty)
    }

    /// The full-scale duty cycle this scale was made for.
    pub fn max_duty(&self) -> u16 {
        self.max_duty
    }
}

/// `⌈num / d⌉` for d ≥ 1 by shift and subtract: no division routine in the firmware (on
/// Cortex-M a 64-bit division links about 1 KiB of library code for a set-up-time step).
fn div_ceil(num: u64, d: u64) -> u64 {
    let (mut q, mut r) = (0u64, 0u64);
    // One bit of `num` a step, most significant first, by a mask shifted one place (a shift
    // of a u64 by a variable amount links a library routine on Cortex-M0).
    let mut bit = 1u64 << 63;
    while bit != 0 {
        // r < d before the shift, so r < 2d ≤ 2^17 after it: no overflow.
        r = (r << 1) | u64::from(num & bit != 0);
        q <<= 1;
        if r >= d {
            r = r.wrapping_sub(d);
            q |= 1;
        }
        bit >>= 1;
    }
    q.wrapping_add(u64::from(r != 0))
}

/// A PWM channel driven by the codes of one action dimension.
#[derive(Debug)]
pub struct PwmChannel<P> {
    pwm: P,
    scale: DutyScale,
}

impl<P: SetDutyCycle> PwmChannel<P> {
    /// Wrap `pwm` for codes of `dim`; reads `max_duty_cycle()` once.
    pub fn new(pwm: P, dim: &Dimension) -> Self {
        let scale = DutyScale::new(pwm.max_duty_cycle(), dim);
        PwmChannel { pwm, scale }
    }

    /// Set the duty cycle for `code`; returns the duty written.
    #[inline]
    pub fn set(&mut self, code: u16) -> Result<u16, P::Error> {
        let duty = self.scale.duty(code);
        self.pwm.set_duty_cycle(duty)?;
        Ok(duty)
    }

    /// The scale in use.
    pub fn scale(&self) -> DutyScale {
        self.scale
    }

    /// The wrapped channel back.
    pub fn release(self) -> P {
        self.pwm
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::convert::Infallible;
    use embedded_hal::pwm::ErrorType;

    /// A host mock of a timer channel: records every duty written.
    struct MockPwm {
        max: u16,
        written: std::vec::Vec<u16>,
    }

    impl ErrorType for MockPwm {
        type Error = Infallible;
    }

    impl SetDutyCycle for MockPwm {
        fn max_duty_cycle(&self) -> u16 {
            self.max
        }
        fn set_duty_cycle(&mut self, duty: u16) -> Result<(), Infallible> {
            assert!(
                duty <= self.max,
                "duty {duty} above full scale {}",
                self.max
            );
            self.written.push(duty);
            Ok(())
        }
    }

    fn dim(bits: u8) -> Dimension {
        levels(1 << bits)
    }

    fn levels(levels: u32) -> Dimension {
        Dimension::even(-50.0, 50.0, levels)
    }

    /// Levels that are not powers of two; with `max + 1` levels the duty is the code.
    #[test]
    fn any_levels_floor_exactly_and_arr_plus_one_is_the_identity() {
        for n in [3u32, 5, 37, 1000, 3600, 8001, 53_334, 65_536] {
            let d = levels(n);
            for max in [1u16, 999, 3599, 8000, 53_333, 65_535] {
                let s = DutyScale::new(max, &d);
                for k in (0..=d.max_code()).step_by(7).chain([d.max_code()]) {
                    let want = (u64::from(k) * u64::from(max) / u64::from(d.max_code())) as u16;
                    assert_eq!(s.duty(k), want, "{n} levels, max {max}, code {k}");
                    if u32::from(max) + 1 == n {
                        assert_eq!(s.duty(k), k);
                    }
                }
            }
        }
    }

    #[test]
    fn long_division_rounds_up_exactly() {
        for num in [
            0u64,
            1,
            2,
            65535,
            1 << 32,
            65535 << 32,
            (1 << 48) - 1,
            u64::MAX,
        ] {
            for d in [1u64, 2, 3, 255, 4095, 65535, 65536, 1 << 40] {
                assert_eq!(div_ceil(num, d), num.div_ceil(d), "{num} / {d}");
            }
        }
    }

    #[test]
    fn duty_is_the_exact_floor_for_every_code() {
        // Every code of 1 to 12 bits against many timer full scales, and 16 bits sampled.
        let maxes = [
            1u16, 2, 3, 7, 99, 255, 256, 999, 1000, 4000, 4095, 32768, 65534, 65535,
        ];
        for bits in 1..=12u8 {
            let d = dim(bits);
            for &max in &maxes {
                let s = DutyScale::new(max, &d);
                for k in 0..=d.max_code() {
                    let want = (u64::from(k) * u64::from(max) / u64::from(d.max_code())) as u16;
                    assert_eq!(s.duty(k), want, "bits {bits} max {max} code {k}");
                }
            }
        }
        for max in (1u16..=65535).step_by(97).chain([65535]) {
            let d = dim(16);
            let s = DutyScale::new(max, &d);
            for k in (0..=65535u16).step_by(13).chain([65534, 65535]) {
                let want = (u64::from(k) * u64::from(max) / 65535) as u16;
                assert_eq!(s.duty(k), want, "16 bits max {max} code {k}");
            }
        }
    }

    #[test]
    fn channel_writes_scaled_codes_to_the_timer() {
        let mock = MockPwm {
            max: 4000,
            written: vec![],
        };
        let mut ch = PwmChannel::new(mock, &dim(8));
        for code in [0u16, 1, 127, 128, 254, 255, 300] {
            ch.set(code).unwrap();
        }
        let mock = ch.release();
        assert_eq!(mock.written, [0, 15, 1992, 2007, 3984, 4000, 4000]);
    }
}
