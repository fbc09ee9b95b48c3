//! The microcontroller's instance of [`Arith`]: integers only, branch-free.
use fixed::types::{I12F20, I16F16, I24F40, I2F30, I8F24};

use super::branchless::*;
use super::{weight_raw_max, Arith};
#[cfg(feature = "kernel-gaussian")]
use crate::kernel::gaussian_q30;
#[cfg(feature = "kernel-thesis")]
use crate::kernel::thesis_q30;
use crate::kernel::{kernel_q30, Kernel};

/// The microcontroller's arithmetic: integers only, branch-free. Formats in the module docs.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Fixed;

/// Raw squared-distance ceiling (Q8.24, just below 128).
const T_MAX_RAW: i32 = i32::MAX;

impl Arith for Fixed {
    type Input = I16F16;
    type Coef = I12F20;
    type Coord = I8F24;
    type Step = I24F40;
    type Sq = I8F24;
    type Feat = I2F30;
    type Weight = i32;
    type Value = i64;

    #[inline(always)]
    fn project(row: &[I12F20], s: &[I16F16], offset: I8F24, limit: I8F24) -> I8F24 {
        // Q12.20 × Q16.16 = Q28.36; >> 12 gives Q8.24 (each term < 2^51, a sum of ≤ 8 fits).
        let sum = row.iter().zip(s).fold(0i64, |acc, (c, v)| {
            acc.wrapping_add(mul_i32(c.to_bits(), v.to_bits()) >> 12)
        });
        let x = sum.wrapping_add(i64::from(offset.to_bits()));
        I8F24::from_bits(clamp_i64(x, i64::from(limit.to_bits())) as i32)
    }
    #[inline(always)]
    fn point(origin: I8F24, step: I24F40, h: u32) -> I8F24 {
        // Q24.40 × h >> 16 = Q8.24; |h·step| stays below 2^58 for h < 2^17, |step| < 2^1.
        // h · step = (h · hi) 2^32 + h · lo with step = hi 2^32 + lo (|hi| < 2^10, h < 2^17).
        let bits = step.to_bits();
        let (hi, lo) = ((bits >> 32) as i32, bits as u32);
        let hs = (i64::from((h as i32).wrapping_mul(hi)) << 32).wrapping_add(mul_u32(h, lo) as i64);
        let y = hs >> 16;
        I8F24::from_bits(i64::from(origin.to_bits()).wrapping_add(y) as i32)
    }
    #[inline(always)]
    fn sq_dist(a: I8F24, c: I8F24) -> I8F24 {
        // Coordinates and centres lie in [-64, 64] (validate), raw [-2^30, 2^30]: the
        // wrapped i32 difference is the true one except d = 2^31, which wraps to -2^31, of
        // the same square.
        let ad = abs_masked(a.to_bits().wrapping_sub(c.to_bits()));
        let sq = mul_u32(ad, ad); // ≤ 2^62
                                  // t = sq >> 24, saturated to 2^31 - 1 in 32-bit masks: it saturates exactly when the
                                  // high word reaches 2^23 (a 64-bit min becomes a branch on Cortex-M0).
        let (hi, lo) = ((sq >> 32) as u32, sq as u32);
        // All ones iff hi ≥ 2^23 (hi ≤ 2^30).
        #[cfg(not(any(armv6m, armv8m_base)))]
        let over = (0u32.wrapping_sub(hi >> 23) as i32 >> 31) as u32;
        #[cfg(any(armv6m, armv8m_base))]
        let over = over_mask_v6m(hi);
        let t = ((hi << 8) | (lo >> 24) | over) & (T_MAX_RAW as u32);
        I8F24::from_bits(t as i32)
    }
    fn coord_ok(c: I8F24) -> bool {
        // 64 in Q8.24 (a constant; COORD_MAX is its f64 twin).
        c.unsigned_abs() <= fixed::types::U8F24::from_bits(64 << 24)
    }
    fn weight_ok(w: i32, constant: bool) -> bool {
        // The Cortex-M0's products by halves are exact within these bounds.
        w.unsigned_abs() <= weight_raw_max(constant).unsigned_abs()
    }
    #[inline(always)]
    fn sq_zero() -> I8F24 {
        I8F24::ZERO
    }
    #[inline(always)]
    fn add_sq(a: I8F24, b: I8F24) -> I8F24 {
        // Squared distances are never negative: a, b ∈ [0, 2^31 - 1], so the u32 sum does not
        // wrap, and a sum ≥ 2^31 saturates to 2^31 - 1 (its sign bit spread, then cleared).
        I8F24::from_bits(sat_sum(a.to_bits() as u32, b.to_bits() as u32))
    }
    #[inline(always)]
    fn kernel_sum(kernel: Kernel, s: I8F24, a: I8F24) -> I2F30 {
        // Both parts lie in [0, 2^31): their u32 sum does not wrap. The kernel is ≤ 2^30.
        let t = (s.to_bits() as u32).wrapping_add(a.to_bits() as u32);
        I2F30::from_bits(kernel_q30(kernel, t) as i32)
    }
    #[inline(always)]
    fn one() -> I2F30 {
        I2F30::from_bits(1 << 30)
    }
    #[inline(always)]
    fn coord_feat(c: I8F24) -> I2F30 {
        // The exporter keeps polynomial coordinates below 2 in magnitude.
        let v = i64::from(c.to_bits()) << 6;
        I2F30::from_bits(clamp_i64(v, i64::from(i32::MAX)) as i32)
    }
    #[inline(always)]
    fn mul_feat(a: I2F30, b: I2F30) -> I2F30 {
        let p = mul_i32(a.to_bits(), b.to_bits()) >> 30;
        I2F30::from_bits(clamp_i64(p, i64::from(i32::MAX)) as i32)
    }
    #[inline(always)]
    fn zero() -> i64 {
        0
    }
    #[inline(always)]
    fn mac(acc: i64, w: i32, f: I2F30) -> i64 {
        acc.wrapping_add(mul_i32(w, f.to_bits()))
    }
    #[inline(always)]
    fn left_mask(left: i64, right: i64) -> u32 {
        // left > right  ⇔  right - left < 0 (no overflow: |values| < 2^63 / 2).
        neg_mask_i64(right.wrapping_sub(left))
    }
    #[inline(always)]
    fn ge_mask(candidate: i64, best: i64) -> u32 {
        !neg_mask_i64(candidate.wrapping_sub(best))
    }
    #[inline(always)]
    fn select_value(mask: u32, a: i64, b: i64) -> i64 {
        select_i64(mask, a, b)
    }
    #[inline(always)]
    fn diff(a: i64, b: i64) -> i64 {
        a.wrapping_sub(b)
    }

    #[inline(always)]
    #[cfg_attr(
        not(any(feature = "kernel-thesis", feature = "kernel-gaussian")),
        allow(unused_variables)
    )]
    fn rbf_diff(
        kernel: Kernel,
        w: &[i32],
        state: &[I8F24],
        left: &[I8F24],
        right: &[I8F24],
    ) -> i64 {
        // One copy of the loop per kernel linked, the kernel chosen once per call.
        match kernel {
            #[cfg(feature = "kernel-thesis")]
            Kernel::Thesis => rbf_diff_with(thesis_q30, w, state, left, right),
            #[cfg(feature = "kernel-gaussian")]
            Kernel::Gaussian => rbf_diff_with(gaussian_q30, w, state, left, right),
            #[allow(unreachable_patterns)]
            _ => 0,
        }
    }

    #[inline(always)]
    #[cfg_attr(
        not(any(feature = "kernel-thesis", feature = "kernel-gaussian")),
        allow(unused_variables)
    )]
    fn rbf_sum(kernel: Kernel, w: &[i32], state: &[I8F24], action: &[I8F24]) -> i64 {
        match kernel {
            #[cfg(feature = "kernel-thesis")]
            Kernel::Thesis => rbf_sum_with(thesis_q30, w, state, action),
            #[cfg(feature = "kernel-gaussian")]
            Kernel::Gaussian => rbf_sum_with(gaussian_q30, w, state, action),
            #[allow(unreachable_patterns)]
            _ => 0,
        }
    }
}

/// [`Fixed`]'s `rbf_diff` with the kernel evaluator `kernel` (Q2.30 of a raw sum).
#[inline(always)]
#[cfg_attr(
    not(any(feature = "kernel-thesis", feature = "kernel-gaussian")),
    allow(dead_code)
)]
fn rbf_diff_with(
    kernel: impl Fn(u32) -> u32,
    w: &[i32],
    state: &[I8F24],
    left: &[I8F24],
    right: &[I8F24],
) -> i64 {
    // Σ w · (k_left - k_right), the difference of the two rbf_sum values (w_0 cancels),
    // exact; the kernels differ by at most 2^30.
    let w = w.get(1..).unwrap_or(&[]);
    let na = left.len().min(right.len());
    let mut start = 0usize;
    #[cfg(not(any(armv6m, armv8m_base)))]
    {
        let mut acc = 0i64;
        for s in state {
            let Some(row) = w.get(start..start.wrapping_add(na)) else {
                break;
            };
            start = start.wrapping_add(na);
            let s = s.to_bits() as u32;
            for ((l, r), wi) in left.iter().zip(right).zip(row) {
                let kl = kernel(s.wrapping_add(l.to_bits() as u32));
                let kr = kernel(s.wrapping_add(r.to_bits() as u32));
                acc = acc.wrapping_add(mul_i32(*wi, kl.wrapping_sub(kr) as i32));
            }
        }
        acc
    }
    #[cfg(any(armv6m, armv8m_base))]
    {
        // ARMv6-M: the row's kernel differences into a small buffer, then Σ w·d by halves
        // (Halves).
        let mut acc = Halves::default();
        // Eight cells at a time through a small buffer, cleared once (every chunk writes the
        // entries it reads).
        let mut ds = [0i32; 8];
        for s in state {
            let Some(row) = w.get(start..start.wrapping_add(na)) else {
                break;
            };
            start = start.wrapping_add(na);
            let s = s.to_bits() as u32;
            // Chunks by index (slice chunk iterators cost more per row than the row's work).
            let mut j = 0usize;
            while j < na {
                let end = j.wrapping_add(8).min(na);
                let (Some(lc), Some(rc), Some(wc)) =
                    (left.get(j..end), right.get(j..end), row.get(j..end))
                else {
                    break;
                };
                j = end;
                for ((d, l), r) in ds.iter_mut().zip(lc).zip(rc) {
                    let kl = kernel(s.wrapping_add(l.to_bits() as u32));
                    let kr = kernel(s.wrapping_add(r.to_bits() as u32));
                    *d = kl.wrapping_sub(kr) as i32;
                }
                for (d, wi) in ds.iter().zip(wc) {
                    acc.mac(*wi, *d);
                }
            }
        }
        acc.sum()
    }
}

/// A sum of products `w·d` without a long multiply (ARMv6-M), split as
/// `top · 2^32 + mid · 2^16 + lo`: with w = wh 2^16 + wl and d = dh 2^16 + dl (wh, dh
/// signed), w·d = wh·dh 2^32 + (wh·dl + wl·dh) 2^16 + wl·dl. For weights (|w| ≤ 2^23, so
/// |wh| ≤ 2^7) and kernel values or their differences (|d| ≤ 2^30, |dh| ≤ 2^14) the first
/// part is below 2^21 in magnitude (512 of them fit an i32), the second below 2^31 (an i64
/// sum), the third below 2^32 (a u64 sum).
#[cfg(any(armv6m, armv8m_base))]
#[derive(Default)]
struct Halves {
    top: i32,
    mid: i64,
    lo: u64,
}

#[cfg(any(armv6m, armv8m_base))]
#[cfg_attr(
    not(any(feature = "kernel-thesis", feature = "kernel-gaussian")),
    allow(dead_code)
)]
impl Halves {
    #[inline(always)]
    fn mac(&mut self, w: i32, d: i32) {
        let (dh, dl) = (d >> 16, (d as u32) & 0xFFFF);
        let (wh, wl) = (w >> 16, (w as u32) & 0xFFFF);
        self.top = self.top.wrapping_add(wh.wrapping_mul(dh));
        let x = wh
            .wrapping_mul(dl as i32)
            .wrapping_add((wl as i32).wrapping_mul(dh));
        self.mid = self.mid.wrapping_add(i64::from(x));
        self.lo = self.lo.wrapping_add(u64::from(wl.wrapping_mul(dl)));
    }
    #[inline(always)]
    fn sum(&self) -> i64 {
        (i64::from(self.top) << 32)
            .wrapping_add(self.mid << 16)
            .wrapping_add(self.lo as i64)
    }
}

/// [`Fixed`]'s `rbf_sum` with the kernel evaluator `kernel` (Q2.30 of a raw sum).
#[inline(always)]
#[cfg_attr(
    not(any(feature = "kernel-thesis", feature = "kernel-gaussian")),
    allow(dead_code)
)]
fn rbf_sum_with(kernel: impl Fn(u32) -> u32, w: &[i32], state: &[I8F24], action: &[I8F24]) -> i64 {
    // The generic definition's value, Σ w · k + w_0 · 2^30 with the Q2.30 kernel k: exact
    // (|w · k| ≤ 2^53, |w_0| 2^30 ≤ 2^58).
    let mut w = w.iter();
    let Some(w0) = w.next() else {
        return 0;
    };
    let w = w.as_slice();
    let na = action.len();
    // One row of weights per state cell (missing ones end the sum, as in the definition;
    // a valid policy has them all).
    let mut start = 0usize;
    #[cfg(not(any(armv6m, armv8m_base)))]
    {
        let mut acc = i64::from(*w0) << 30;
        for s in state {
            let Some(row) = w.get(start..start.wrapping_add(na)) else {
                break;
            };
            start = start.wrapping_add(na);
            let s = s.to_bits() as u32;
            for (a, wi) in action.iter().zip(row) {
                let k = kernel(s.wrapping_add(a.to_bits() as u32));
                acc = acc.wrapping_add(mul_i32(*wi, k as i32));
            }
        }
        acc
    }
    #[cfg(any(armv6m, armv8m_base))]
    {
        // ARMv6-M (no long multiply): per state cell, first the row's kernels into a
        // buffer (few live registers), then Σ w·k by halves.
        let mut acc = Halves::default();
        // Eight cells at a time through a small buffer, cleared once (every chunk writes the
        // entries it reads).
        let mut ks = [0u32; 8];
        for s in state {
            let Some(row) = w.get(start..start.wrapping_add(na)) else {
                break;
            };
            start = start.wrapping_add(na);
            let s = s.to_bits() as u32;
            // Chunks by index (slice chunk iterators cost more per row than the row's work).
            let mut j = 0usize;
            while j < na {
                let end = j.wrapping_add(8).min(na);
                let (Some(ac), Some(wc)) = (action.get(j..end), row.get(j..end)) else {
                    break;
                };
                j = end;
                for (k, a) in ks.iter_mut().zip(ac) {
                    *k = kernel(s.wrapping_add(a.to_bits() as u32));
                }
                for (k, wi) in ks.iter().zip(wc) {
                    // k ≤ 2^30: as an i32 its halves are the unsigned ones.
                    acc.mac(*wi, *k as i32);
                }
            }
        }
        (i64::from(*w0) << 30).wrapping_add(acc.sum())
    }
}

/// `min(a + b, 2^31 - 1)` for squared distances a, b ∈ [0, 2^31 - 1] (raw), branch-free.
#[inline(always)]
fn sat_sum(a: u32, b: u32) -> i32 {
    let t = a.wrapping_add(b);
    let m = ((t as i32) >> 31) as u32;
    ((t | m) & (T_MAX_RAW as u32)) as i32
}

/// Convert a reading to the fixed-point input format, saturating.
///
/// NaN reads as 0; ±∞ and values beyond ±32768 saturate to the format's extremes. The
/// projection then clamps the coordinate to the blob's limit, so any reading gives a
/// defined action.
pub fn input_from_f32(x: f32) -> I16F16 {
    if x.is_nan() {
        I16F16::ZERO
    } else {
        I16F16::saturating_from_num(x)
    }
}

/// [`input_from_f32`] for `f64` readings.
pub fn input_from_f64(x: f64) -> I16F16 {
    if x.is_nan() {
        I16F16::ZERO
    } else {
        I16F16::saturating_from_num(x)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::num::F64;

    /// The squared distance equals `min((a - c)² >> 24, 2^31 - 1)` for coordinates in
    /// [-64, 64], at the extremes and on a pseudo-random sweep.
    #[test]
    fn squared_distance_is_exact_and_saturates() {
        let lim = 1i64 << 30;
        let mut x = 0x9E37_79B9u64;
        let mut vals: std::vec::Vec<i64> = vec![-lim, -lim + 1, -1, 0, 1, lim - 1, lim];
        for _ in 0..2000 {
            x = x.wrapping_mul(6364136223846793005).wrapping_add(1);
            vals.push(((x >> 33) as i64 % (2 * lim + 1)) - lim);
        }
        for &a in &vals {
            for &c in vals.iter().step_by(7) {
                let want = (((a - c) * (a - c)) >> 24).min(i64::from(i32::MAX));
                let got = Fixed::sq_dist(I8F24::from_bits(a as i32), I8F24::from_bits(c as i32));
                assert_eq!(i64::from(got.to_bits()), want, "a {a} c {c}");
            }
        }
    }

    #[test]
    fn clamp_and_select_are_exact() {
        for (x, lim, want) in [(5, 3, 3), (-5, 3, -3), (2, 3, 2), (-3, 3, -3), (0, 0, 0)] {
            assert_eq!(clamp_i64(x, lim), want);
        }
        assert_eq!(Fixed::left_mask(2, 1), u32::MAX);
        assert_eq!(Fixed::left_mask(1, 1), 0, "ties go right");
        assert_eq!(Fixed::left_mask(1, 2), 0);
        assert_eq!(F64::left_mask(1.0, 1.0), 0, "ties go right");
    }

    #[test]
    fn nan_and_infinite_readings_saturate() {
        assert_eq!(input_from_f32(f32::NAN), I16F16::ZERO);
        assert_eq!(input_from_f32(f32::INFINITY), I16F16::MAX);
        assert_eq!(input_from_f32(f32::NEG_INFINITY), I16F16::MIN);
        assert_eq!(input_from_f64(1e300), I16F16::MAX);
    }
}
