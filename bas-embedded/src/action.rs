//! The action space: dimensions with a range and resolution bits, codes, search points.
//!
//! A search point of an N-bit dimension is kept in *half-codes* h, an integer: the middle of
//! the range is h = 2^N - 1, a level-l step (l = 1..N) is 2^(N-l) half-codes, and the leaf of
//! code k is h = 2k. So the search never rounds: after N levels it lands exactly on
//! `min + k (max - min) / (2^N - 1)`, and the left/right choices are the bits of k, most
//! significant first (thesis figure 5.3).
use heapless::Vec;
use serde::{Deserialize, Serialize};

/// Largest supported resolution of one dimension.
pub const MAX_BITS: u8 = 16;

/// One control variable: physical range and resolution.
///
/// ```
/// use bas_embedded::action::Dimension;
/// let force = Dimension { min: -50.0, max: 50.0, bits: 8 };
/// assert_eq!(force.codes(), 256);
/// assert_eq!(force.value(0), -50.0);
/// assert_eq!(force.value(255), 50.0);
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Dimension {
    /// Value of code 0.
    pub min: f32,
    /// Value of the largest code.
    pub max: f32,
    /// Resolution bits, 1 to 16.
    pub bits: u8,
}

impl Dimension {
    /// Number of codes, 2^bits.
    pub fn codes(&self) -> u32 {
        1u32 << (self.bits & 31)
    }
    /// Largest code, 2^bits - 1.
    pub fn max_code(&self) -> u16 {
        (self.codes().wrapping_sub(1) & 0xFFFF) as u16
    }
    /// Half-code of the middle of the range, where the search starts.
    pub fn middle(&self) -> u32 {
        self.codes().wrapping_sub(1)
    }
    /// Physical value of a code (a convenience; the controller hands out codes).
    pub fn value(&self, code: u16) -> f64 {
        self.value_at(u32::from(code).wrapping_mul(2))
    }
    /// Physical value of a search point in half-codes.
    pub fn value_at(&self, h: u32) -> f64 {
        point_value(f64::from(self.min), f64::from(self.max), self.max_code(), h)
    }
    /// The nearest code to a physical value (clamped to the range; NaN gives code 0).
    pub fn nearest_code(&self, value: f64) -> u16 {
        let span = f64::from(self.max) - f64::from(self.min);
        let k = (value - f64::from(self.min)) / span * f64::from(self.max_code());
        if k.is_nan() {
            0
        } else {
            let r = libm::round(k).clamp(0.0, f64::from(self.max_code()));
            r as u16
        }
    }
}

/// The physical value of the search point `h` (half-codes) of a dimension on `[min, max]`
/// whose largest code is `max_code`: `min + (max - min) · h / (2 · max_code)`, so code k
/// (h = 2k) is `min + (max - min) · k / max_code` to the bit. The one definition of code →
/// value, for the policy's dimensions and for the trainer's action variables alike.
///
/// ```
/// use bas_embedded::action::point_value;
/// assert_eq!(point_value(-50.0, 50.0, 255, 0), -50.0);
/// assert_eq!(point_value(-50.0, 50.0, 255, 255), 0.0);
/// assert_eq!(point_value(-50.0, 50.0, 255, 510), 50.0);
/// ```
pub fn point_value(min: f64, max: f64, max_code: u16, h: u32) -> f64 {
    min + (max - min) * f64::from(h) / (2.0 * f64::from(max_code.max(1)))
}

/// The joint action space: dimensions searched one after the other, dimension 0 first.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ActionSpace<const D: usize> {
    /// The dimensions in search order.
    pub dims: Vec<Dimension, D>,
}

impl<const D: usize> ActionSpace<D> {
    /// Total comparisons per decision, the sum of the resolution bits.
    pub fn levels(&self) -> u32 {
        self.dims.iter().map(|d| u32::from(d.bits)).sum()
    }
}

/// A decided action: one code per dimension (what a PWM compare register takes).
#[derive(Clone, Debug, PartialEq, Eq, Default)]
pub struct Action<const D: usize> {
    /// Codes in the action space's dimension order.
    pub codes: Vec<u16, D>,
}

/// The path to a code: the search points (half-codes) after each choice and the choices.
///
/// Walking from the middle, choice k is bit (N - k) of the code (most significant first):
/// 1 = right (increase), 0 = left (decrease).
///
/// ```
/// use bas_embedded::action::{path_to_code, Dimension};
/// // Appendix A: 3 bits on [1, 8], choices -, -, + give 2.0 (code 1).
/// let d = Dimension { min: 1.0, max: 8.0, bits: 3 };
/// let path: Vec<(u32, bool)> = path_to_code(&d, 1).collect();
/// let values: Vec<f64> = path.iter().map(|&(h, _)| d.value_at(h)).collect();
/// assert_eq!(values, [2.5, 1.5, 2.0]);
/// assert_eq!(path.iter().map(|p| p.1).collect::<Vec<_>>(), [false, false, true]);
/// ```
pub fn path_to_code(dim: &Dimension, code: u16) -> impl Iterator<Item = (u32, bool)> + '_ {
    let n = u32::from(dim.bits);
    let mut h = dim.middle();
    (1..=n).map(move |level| {
        let shift = n.wrapping_sub(level) & 31;
        let step = 1u32 << shift;
        let right = (u32::from(code) >> shift) & 1 == 1;
        h = if right {
            h.wrapping_add(step)
        } else {
            h.wrapping_sub(step)
        };
        (h, right)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_code_is_reached_and_exact() {
        for bits in 1..=MAX_BITS {
            let d = Dimension {
                min: -50.0,
                max: 50.0,
                bits,
            };
            let max = f64::from(d.max_code());
            for code in 0..=d.max_code() {
                let (h, _) = path_to_code(&d, code).last().unwrap();
                assert_eq!(h, 2 * u32::from(code), "bits {bits} code {code}");
                let want = -50.0 + f64::from(code) * 100.0 / max;
                assert!((d.value_at(h) - want).abs() < 1e-9);
                assert_eq!(d.nearest_code(want), code);
            }
        }
    }

    #[test]
    fn two_bits_on_zero_to_three() {
        // algorithm note: N = 2 on [0, 3]: first level probes 1.5 ± 1, leaves 0, 1, 2, 3.
        let d = Dimension {
            min: 0.0,
            max: 3.0,
            bits: 2,
        };
        assert_eq!(d.value_at(d.middle()), 1.5);
        let firsts: std::vec::Vec<f64> = (0..4)
            .map(|c| d.value_at(path_to_code(&d, c).next().unwrap().0))
            .collect();
        assert_eq!(firsts, [0.5, 0.5, 2.5, 2.5]);
        let leaves: std::vec::Vec<f64> = (0..4)
            .map(|c| d.value_at(path_to_code(&d, c).last().unwrap().0))
            .collect();
        assert_eq!(leaves, [0.0, 1.0, 2.0, 3.0]);
    }
}
