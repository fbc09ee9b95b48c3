//! The FPU's instance of [`Arith`]: IEEE single precision (cargo feature `f32`), for a
//! Cortex-M4F (`thumbv7em-none-eabihf`) or any core with a single-precision FPU, and the
//! same code on the host.
//!
//! # What it computes
//!
//! The blob stays fixed point. An f32 controller loads it as [`Fixed`] does (CRC, decode,
//! validation) and converts the policy once ([`Policy::to_f32_into`]); every decision then
//! runs the generic search of [`crate::search`] with this instance. The conversions, each
//! one rounding to nearest (ties to even) at most once:
//!
//! | quantity | from | to f32 | rounding |
//! |---|---|---|---|
//! | reading | `I16F16` | `bits as f32 · 2^-16` | exact below 256 in magnitude (24 significant bits); above, to nearest: relative error ≤ 2^-24 |
//! | projection coefficient | `I12F20` | `bits · 2^-20` | relative ≤ 2^-24 (32 significant bits in, 24 out) |
//! | coordinate, centre, limit | `I8F24` | `bits · 2^-24` | relative ≤ 2^-24; |c| ≤ 64 stays ≤ 64 |
//! | search-point step | `I24F40` | `bits · 2^-40` | relative ≤ 2^-24 |
//! | weight | `i32` raw, \|raw\| ≤ 2^23 | `raw as f32` | **exact** (24 significant bits suffice) |
//!
//! The weights are the blob's raw integers, not `raw · 2^-exp`: values are then in units of
//! `2^-weight_exp` as they are in [`Fixed`], and a power-of-two scale changes no comparison
//! in binary floating point — except by overflow or underflow, which raw weights keep away
//! (every product of a raw weight and a feature is 0 or at least 2^-124 in magnitude, see
//! below). The search compares values only, so the decisions are those of the scaled
//! weights.
//!
//! Then, per decision: `clamp(offset + Σ row_k · s_k, ±limit)` (the order of [`F64`](super::F64)); the
//! search point `origin + h · step`; squared distances `min((a - c)², T)` and their sums
//! `min(a + b, T)` with `T` = 128 - 2^-17, the largest f32 below 128 (so that a kernel's
//! argument, two of them, stays below 256); the kernels below; `acc + w · f`; and for the
//! binary V search the two children compared in one pass, `Σ_i w_i (k_i(left) -
//! k_i(right))` ([`Arith::rbf_diff`]) — the children's kernels differ little at the deep
//! levels, so their difference is nearly exact where the two sums would each round at the
//! scale of the whole value. (The diagnostics' `decide_general_with` evaluates each child
//! on its own, as the trait's definition says; in f32 the two values' difference may round
//! otherwise than the one-pass sum, so that path may decide a near-tie otherwise. The
//! controller decides through the one-pass path only.)
//!
//! # The kernels, from the fixed-point tables
//!
//! - **Thesis kernel** — the function *is* its table (see `kernel.rs`): exp(-√t / 2) at the
//!   nodes of `kernel::generated::THESIS_F32` (the fixed path's table to Q10.22, exact in
//!   f32), linear between them.
//!   With t ≥ 2^-18 (raw t ≥ 64 LSB of Q8.24) the node pair comes straight from the float:
//!   its exponent is the octave, its top 5 mantissa bits the segment, the other 18 bits the
//!   position in it (exact). Below, one node per integer raw t as in `kernel::thesis_f64`: the
//!   integer part of `t · 2^24` (exact) picks the pair, its fraction is the position. Both
//!   pairs are computed and one is chosen by a mask. Then `a + (b - a) · f` in f32.
//!   **Error against [`F64`](super::F64) (`kernel::thesis_f64`) ≤ [`THESIS_KERNEL_ERROR_F32`] = 2.5e-7**
//!   (tested over a dense grid: the nodes' rounding to Q10.22, 1.2e-7, and two f32
//!   roundings).
//! - **Gaussian** exp(-t/2) as 2^-y, y = t · log2(e)/2: n = ⌊y⌋, the fraction's 2^-f
//!   interpolated in `kernel::generated::EXP2` (128 segments, Q10.22 nodes, exact in f32),
//!   then scaled by 2^-n built from its exponent bits (exact). For n > 100 (t > 139) the
//!   value is 0 (exp(-t/2) < 8e-31 there). **Error against `libm::exp` ≤
//!   [`GAUSSIAN_KERNEL_ERROR_F32`] = 4e-6** (tested: the chord of 2^-f over 128 segments,
//!   3.7e-6, as in fixed point; the nodes' rounding; the f32 roundings of y and of the
//!   interpolation).
//!
//! # micromath
//!
//! Used where it is exact: [`F32Ext::abs`] (clears the sign bit) for [`Arith::coord_ok`] and
//! the tiny-product test of polynomial features, and [`F32Ext::floor`] (a conversion to
//! `i32` and back and one conditional subtract, exact for |x| < 2^31; here y ≥ 0, below
//! 185) for the Gaussian's integer part. Not used: its `exp` (a 4-term series of the
//! fraction, about 1e-3 relative error, and early returns) and `sqrt` (a bit trick, about
//! 5 %) are orders of magnitude above the 4e-6 the kernels keep; the test
//! `micromath_exp_and_sqrt_are_too_coarse` measures them.
//!
//! # Bit for bit on host and target, in constant time
//!
//! Only IEEE single-precision `+ - * /`, comparisons, conversions between integers and
//! f32, and bit operations: each is correctly rounded (round to nearest, ties to even) on
//! the x86-64 SSE unit and on the Cortex-M4F's FPU under its reset FPSCR, so host and
//! firmware compute the same bits (the QEMU tests compare every decision). No `mul_add`,
//! no libm call (Rust never contracts a product and a sum into a fused multiply-add on its
//! own). No value on the decision path is subnormal: inputs, coordinates and distances are
//! multiples of 2^-40 at least 2^-40 when not 0 (their squares at least 2^-80), kernel
//! values 0 or at least 2^-101, polynomial features below 2^-64 are flushed to 0 — so the
//! FPSCR's flush-to-zero bit (off at reset on the Cortex-M4F, off in x86-64's MXCSR) cannot
//! change a result either way, and no NaN or infinity arises (all inputs are finite). Every
//! choice (clamps, minima, the search's masks, the kernel's node pair) is a comparison
//! turned into a mask or a conditional move, never a branch: a decision's instruction count
//! is the same for every state (tested under QEMU on the Cortex-M4F).
use fixed::types::{I12F20, I16F16, I24F40, I8F24};
use micromath::F32Ext;

use super::{Arith, Fixed};
use crate::features::Features;
#[cfg(any(feature = "kernel-thesis", feature = "kernel-gaussian"))]
use crate::kernel::generated as tables;
use crate::kernel::Kernel;
use crate::policy::{ActionAxis, Policy, StateAxis};
use heapless::Vec;

/// IEEE single precision, for a core with an FPU (cargo feature `f32`). See the module docs
/// for the conversions from the blob and the kernels' bounds.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct F32;

/// The largest f32 below 128, the squared distances' ceiling (f32's twin of `T_MAX`).
pub const T_MAX_F32: f32 = 128.0 - 1.0 / 131_072.0;

/// The thesis kernel's largest error in f32 against its f64 definition (`kernel::thesis_f64`), at
/// any f32 argument in [0, 256) (tested).
pub const THESIS_KERNEL_ERROR_F32: f64 = 2.5e-7;

/// The Gaussian's largest error in f32 against `exp(-t/2)` in f64, at any f32 argument in
/// [0, 256) (tested).
pub const GAUSSIAN_KERNEL_ERROR_F32: f64 = 4e-6;

/// 2^-16, 2^-20, 2^-24, 2^-40: the fixed-point formats' LSBs (exact in f32).
const LSB_I16F16: f32 = 1.0 / 65_536.0;
const LSB_I12F20: f32 = 1.0 / 1_048_576.0;
const LSB_I8F24: f32 = 1.0 / 16_777_216.0;
const LSB_I24F40: f32 = LSB_I16F16 * LSB_I8F24;

/// Polynomial features smaller than this in magnitude are 0 (keeps products of small
/// coordinates out of the subnormal range).
const POLY_FLUSH: f32 = LSB_I8F24 * LSB_I8F24 * LSB_I16F16;

/// A reading as f32: exact below 256 in magnitude, else rounded to nearest.
#[inline(always)]
pub fn reading_f32(x: I16F16) -> f32 {
    (x.to_bits() as f32) * LSB_I16F16
}

/// A coordinate (I8F24) as f32, rounded to nearest.
#[inline(always)]
pub fn coord_f32(x: I8F24) -> f32 {
    (x.to_bits() as f32) * LSB_I8F24
}

/// A projection coefficient (I12F20) as f32, rounded to nearest.
#[inline(always)]
pub fn coef_f32(x: I12F20) -> f32 {
    (x.to_bits() as f32) * LSB_I12F20
}

/// A search-point step (I24F40) as f32, rounded to nearest (one rounding: the `i64`
/// conversion; the scale is a power of two).
#[inline(always)]
pub fn step_f32(x: I24F40) -> f32 {
    (x.to_bits() as f32) * LSB_I24F40
}

/// `a` if `mask` is all ones, `b` if it is zero: a bitwise select, no branch.
#[inline(always)]
fn select_f32(mask: u32, a: f32, b: f32) -> f32 {
    f32::from_bits((a.to_bits() & mask) | (b.to_bits() & !mask))
}

/// All ones if `c`, else zero (a comparison's flag as a mask: no branch).
#[inline(always)]
fn mask(c: bool) -> u32 {
    0u32.wrapping_sub(u32::from(c))
}

/// The smaller of two finite values (a comparison and a select).
#[inline(always)]
fn min_f32(a: f32, b: f32) -> f32 {
    select_f32(mask(a < b), a, b)
}

/// The larger of two finite values.
#[inline(always)]
fn max_f32(a: f32, b: f32) -> f32 {
    select_f32(mask(a > b), a, b)
}

/// The raw Q10.22 entry `i` of a kernel table as f32 (exact: at most 2^22); `i` is clamped to
/// the table (the indices computed here are always in it; the clamp is one conditional move
/// and spares the bounds check).
#[cfg(any(feature = "kernel-thesis", feature = "kernel-gaussian"))]
#[inline(always)]
fn entry<const N: usize>(table: &[u32; N], i: u32) -> f32 {
    let i = (i as usize).min(N.saturating_sub(1));
    table.get(i).copied().unwrap_or(0) as f32
}

/// Kernel values in raw units (Q10.22 LSB, 2^-22) → f32 kernel values: a power of two, so
/// the scaling is exact and a comparison of raw sums decides as one of scaled sums.
const PER_RAW: f32 = 1.0 / 4_194_304.0;

/// The index of the thesis table's node at the integer raw t `n` (< 2^32): the fixed
/// path's `c · 32 + 64 - ((n << c) >> 26)` with c the leading zeros of `n | 1`.
#[cfg(feature = "kernel-thesis")]
const fn thesis_node_index(n: u32) -> u32 {
    let c = (n | 1).leading_zeros();
    (c << 5)
        .wrapping_add(64)
        .wrapping_sub(n.wrapping_shl(c) >> 26)
}

/// First entry of the nodes of integer raw t below 64: raw t = 64 (`thesis_node_index(64)`).
#[cfg(feature = "kernel-thesis")]
const SMALL_BASE: u32 = thesis_node_index(64);

/// `thesis_node_index(n) - SMALL_BASE` for n = 0..=64 (the nodes of integer raw t below 64,
/// and 64): 65 bytes of indices into the same table, computed at compile time.
#[cfg(feature = "kernel-thesis")]
#[allow(clippy::indexing_slicing)] // const evaluation: an index out of range fails the build
static SMALL_NODES: [u8; 65] = {
    let mut out = [0u8; 65];
    let mut n = 0;
    while n < 65 {
        out[n] = (thesis_node_index(n as u32) - SMALL_BASE) as u8;
        n += 1;
    }
    out
};

/// `4320 = 134 · 32 + 32`: with be the biased exponent of t (≤ 134 for t < 256) and m5 the top
/// five mantissa bits, the thesis pair starts at entry `(134 - be) · 32 + 32 - m5`, i.e.
/// `4320 - (bits >> 18)` (t ≥ 0: no sign bit).
#[cfg(feature = "kernel-thesis")]
const THESIS_START: u32 = 134 * 32 + 32;

/// The bits of 2^-18 in f32: raw t (Q8.24) = 64 LSB.
#[cfg(feature = "kernel-thesis")]
const BITS_2_M18: u32 = (127 - 18) << 23;

/// The thesis kernel at t ∈ [0, 256) in raw units (2^-22): its table's nodes, linear
/// between them (see the module docs). Fixed instruction count.
#[cfg(feature = "kernel-thesis")]
#[inline(always)]
fn thesis_raw(t: f32) -> f32 {
    let bits = t.to_bits();
    // t ≥ 2^-18: the octave (the raw t's leading zeros c = 134 - be) from the exponent, the
    // segment from the top 5 mantissa bits: the pair starts at entry c · 32 + 32 - m5 and
    // ends at the entry before, as in the fixed-point lookup; the other 18 mantissa bits are
    // the position (exact).
    let start_a = THESIS_START.wrapping_sub(bits >> 18);
    let f_a = ((bits & 0x3_FFFF) as f32) * (1.0 / 262_144.0);
    // t < 2^-18: raw t below 64, one node per integer raw t (as the f64 definition): its
    // integer part picks the pair, its fraction (exact) is the position.
    let x = t * 16_777_216.0;
    let n = (x as u32) & 63;
    let f_b = x - n as f32;
    let small_at = |k: u32| {
        let i = (k as usize).min(64);
        SMALL_BASE.wrapping_add(u32::from(SMALL_NODES.get(i).copied().unwrap_or(0)))
    };
    let start_b = small_at(n);
    let end_b = small_at(n.wrapping_add(1));
    let small = mask(bits < BITS_2_M18);
    let start = (start_b & small) | (start_a & !small);
    let end = (end_b & small) | (start_a.wrapping_sub(1) & !small);
    let f = select_f32(small, f_b, f_a);
    let a = entry(&tables::THESIS_F32, start);
    let b = entry(&tables::THESIS_F32, end);
    a + (b - a) * f
}

/// The thesis kernel in f32 at t ∈ [0, 256): its table's nodes, linear between them (see
/// the module docs). Fixed instruction count.
#[cfg(feature = "kernel-thesis")]
#[inline(always)]
pub fn thesis_f32(t: f32) -> f32 {
    thesis_raw(t) * PER_RAW
}

/// log2(e) / 2 in f32 (rounded to nearest).
#[cfg(feature = "kernel-gaussian")]
const HALF_LOG2E: f32 = core::f32::consts::LOG2_E * 0.5;

/// The Gaussian exp(-t/2) at t ∈ [0, 256) in raw units (2^-22), as 2^-y from the `EXP2`
/// table (see the module docs). Fixed instruction count.
#[cfg(feature = "kernel-gaussian")]
#[inline(always)]
fn gaussian_raw(t: f32) -> f32 {
    let y = t * HALF_LOG2E; // below 185
    let whole = F32Ext::floor(y);
    let n = whole as u32;
    // The position within [0, 1) (exact: y and its integer part are close) in 128 segments.
    let s = (y - whole) * 128.0;
    let i = (s as u32) & 127;
    let g = s - i as f32;
    let a = entry(&tables::EXP2, i);
    let b = entry(&tables::EXP2, i.wrapping_add(1));
    let v = a + (b - a) * g; // in [2^21, 2^22]
                             // 2^-n from its exponent bits for n ≤ 100 (a normal number), 0 beyond.
    let keep = mask(n <= 100);
    let scale = f32::from_bits((127u32.wrapping_sub(n & 127) << 23) & keep);
    v * scale
}

/// The Gaussian exp(-t/2) in f32 at t ∈ [0, 256), as 2^-y from the `EXP2` table (see the
/// module docs). Fixed instruction count.
#[cfg(feature = "kernel-gaussian")]
#[inline(always)]
pub fn gaussian_f32(t: f32) -> f32 {
    gaussian_raw(t) * PER_RAW
}

/// `kernel` at t in raw units (2^-22); 0 for a kernel left out of the build (its policies
/// do not validate).
#[inline(always)]
#[cfg_attr(
    not(any(feature = "kernel-thesis", feature = "kernel-gaussian")),
    allow(unused_variables)
)]
fn kernel_raw(kernel: Kernel, t: f32) -> f32 {
    match kernel {
        #[cfg(feature = "kernel-thesis")]
        Kernel::Thesis => thesis_raw(t),
        #[cfg(feature = "kernel-gaussian")]
        Kernel::Gaussian => gaussian_raw(t),
        #[allow(unreachable_patterns)]
        _ => 0.0,
    }
}

impl Arith for F32 {
    type Input = I16F16;
    type Coef = f32;
    type Coord = f32;
    type Step = f32;
    type Sq = f32;
    type Feat = f32;
    type Weight = f32;
    type Value = f32;

    #[inline(always)]
    fn project(row: &[f32], s: &[I16F16], offset: f32, limit: f32) -> f32 {
        let x = row
            .iter()
            .zip(s)
            .fold(offset, |acc, (c, v)| acc + c * reading_f32(*v));
        min_f32(max_f32(x, -limit), limit)
    }
    #[inline(always)]
    fn point(origin: f32, step: f32, h: u32) -> f32 {
        origin + (h as f32) * step
    }
    #[inline(always)]
    fn sq_dist(a: f32, c: f32) -> f32 {
        let d = a - c;
        min_f32(d * d, T_MAX_F32)
    }
    fn coord_ok(c: f32) -> bool {
        F32Ext::abs(c) <= 64.0
    }
    fn weight_ok(w: f32, _constant: bool) -> bool {
        w.is_finite()
    }
    #[inline(always)]
    fn sq_zero() -> f32 {
        0.0
    }
    #[inline(always)]
    fn add_sq(a: f32, b: f32) -> f32 {
        min_f32(a + b, T_MAX_F32)
    }
    #[inline(always)]
    fn kernel_sum(kernel: Kernel, s: f32, a: f32) -> f32 {
        // Each part is at most T_MAX_F32: the sum is below 256.
        kernel_raw(kernel, s + a) * PER_RAW
    }
    #[inline(always)]
    fn one() -> f32 {
        1.0
    }
    #[inline(always)]
    fn coord_feat(c: f32) -> f32 {
        c
    }
    #[inline(always)]
    fn mul_feat(a: f32, b: f32) -> f32 {
        let p = a * b;
        select_f32(mask(F32Ext::abs(p) >= POLY_FLUSH), p, 0.0)
    }
    #[inline(always)]
    fn zero() -> f32 {
        0.0
    }
    #[inline(always)]
    fn mac(acc: f32, w: f32, f: f32) -> f32 {
        acc + w * f
    }
    #[inline(always)]
    fn left_mask(left: f32, right: f32) -> u32 {
        mask(left > right)
    }
    #[inline(always)]
    fn ge_mask(candidate: f32, best: f32) -> u32 {
        mask(candidate >= best)
    }
    #[inline(always)]
    fn select_value(mask: u32, a: f32, b: f32) -> f32 {
        select_f32(mask, a, b)
    }
    #[inline(always)]
    fn diff(a: f32, b: f32) -> f32 {
        a - b
    }

    #[inline(always)]
    fn rbf_diff(kernel: Kernel, w: &[f32], state: &[f32], left: &[f32], right: &[f32]) -> f32 {
        // Σ w_i (k_i(left) - k_i(right)) in one pass (w_0 cancels), row by row as the
        // definition orders the weights, with the kernels in raw units (2^-22): the sum is
        // 2^22 times the one of scaled kernels, bit for bit (a power of two; the raw terms
        // stay below 2^45, their sum below 2^54), so its sign is the same.
        let w = w.get(1..).unwrap_or(&[]);
        let na = left.len().min(right.len());
        let mut start = 0usize;
        let mut acc = 0.0f32;
        for s in state {
            let Some(row) = w.get(start..start.wrapping_add(na)) else {
                break;
            };
            start = start.wrapping_add(na);
            for ((l, r), wi) in left.iter().zip(right).zip(row) {
                let d = kernel_raw(kernel, *s + *l) - kernel_raw(kernel, *s + *r);
                acc += wi * d;
            }
        }
        acc
    }
}

impl<const S: usize, const D: usize, const F: usize> Policy<Fixed, S, D, F> {
    /// The policy in f32 (the conversions of the [module docs](self)): by value, for a
    /// host.
    pub fn to_f32(&self) -> Policy<F32, S, D, F> {
        let mut out = Policy::<F32, S, D, F>::EMPTY;
        self.to_f32_into(&mut out);
        out
    }

    /// The policy in f32 into `out`, in place (no copy of a policy on the stack: a
    /// controller's `static`). Every field is converted as the [module docs](self) say; the
    /// capacities are the same, so nothing can fail. `no_std`.
    pub fn to_f32_into(&self, out: &mut Policy<F32, S, D, F>) {
        out.action.dims.clone_from(&self.action.dims);
        out.search = self.search;
        out.state_len = self.state_len;
        out.state_axes.clear();
        for a in &self.state_axes {
            let mut row = Vec::new();
            for c in &a.row {
                let _ = row.push(coef_f32(*c));
            }
            let _ = out.state_axes.push(StateAxis {
                row,
                offset: coord_f32(a.offset),
                limit: coord_f32(a.limit),
            });
        }
        out.action_axes.clear();
        for a in &self.action_axes {
            let _ = out.action_axes.push(ActionAxis {
                origin: coord_f32(a.origin),
                step: step_f32(a.step),
            });
        }
        match &self.features {
            Features::Rbf { kernel, centres } => {
                if !matches!(out.features, Features::Rbf { .. }) {
                    out.features = Features::Rbf {
                        kernel: *kernel,
                        centres: Vec::new(),
                    };
                }
                if let Features::Rbf {
                    kernel: k,
                    centres: cs,
                } = &mut out.features
                {
                    *k = *kernel;
                    cs.clear();
                    for axis in centres {
                        let mut v = Vec::new();
                        for c in axis {
                            let _ = v.push(coord_f32(*c));
                        }
                        let _ = cs.push(v);
                    }
                }
            }
            Features::Poly { terms } => {
                out.features = Features::Poly {
                    terms: terms.clone(),
                };
            }
        }
        out.weights.clear();
        for w in &self.weights {
            // |raw| ≤ 2^23: exact.
            let _ = out.weights.push(*w as f32);
        }
        out.weight_exp = self.weight_exp;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernel::thesis_f64;

    /// Every f32 in [0, 256) with a step of at most 2^-11 relative (all exponents, 2^12
    /// mantissas each), the small ones down to 0, and the ends.
    fn dense_f32_grid(mut f: impl FnMut(f32)) {
        f(0.0);
        for be in 1u32..135 {
            for m in (0..1u32 << 23).step_by(1 << 11) {
                f(f32::from_bits((be << 23) | m));
            }
            // Around every node of the thesis table: the top 5 mantissa bits' boundaries.
            for seg in 0..32u32 {
                let m = seg << 18;
                for d in [0u32, 1, 2] {
                    f(f32::from_bits((be << 23) | m.wrapping_add(d) & 0x7F_FFFF));
                    f(f32::from_bits((be << 23) | m.wrapping_sub(d) & 0x7F_FFFF));
                }
            }
        }
        f(255.999_98);
        f(T_MAX_F32 + T_MAX_F32);
    }

    #[test]
    fn kernels_match_f64_within_their_bounds() {
        let (mut worst_t, mut worst_g, mut at_t, mut at_g) = (0.0f64, 0.0f64, 0.0f32, 0.0f32);
        let mut count = 0usize;
        dense_f32_grid(|t| {
            count += 1;
            let x = f64::from(t);
            let et = (f64::from(thesis_f32(t)) - thesis_f64(x)).abs();
            let eg = (f64::from(gaussian_f32(t)) - libm::exp(-x / 2.0)).abs();
            if et > worst_t {
                (worst_t, at_t) = (et, t);
            }
            if eg > worst_g {
                (worst_g, at_g) = (eg, t);
            }
        });
        println!(
            "{count} f32 arguments: thesis kernel {worst_t:e} (t = {at_t:e}), Gaussian {worst_g:e} (t = {at_g:e})"
        );
        assert!(
            worst_t <= THESIS_KERNEL_ERROR_F32,
            "thesis {worst_t:e} at {at_t:e}"
        );
        assert!(
            worst_g <= GAUSSIAN_KERNEL_ERROR_F32,
            "Gaussian {worst_g:e} at {at_g:e}"
        );
        assert_eq!(thesis_f32(0.0), 1.0);
        assert_eq!(gaussian_f32(0.0), 1.0);
        assert_eq!(gaussian_f32(T_MAX_F32 + T_MAX_F32), 0.0);
    }

    /// At every integer raw t (Q8.24) the f32 thesis kernel is the fixed-point lookup to
    /// within the f32 path's own rounding (its nodes in Q10.22): the same function.
    #[test]
    fn thesis_kernel_is_the_fixed_point_table() {
        let mut raw = 0u32;
        let mut worst = 0.0f64;
        loop {
            let t = (raw as f32) * LSB_I8F24;
            // The f32 argument is the raw t rounded to 24 bits: compare at that raw t.
            let r = (f64::from(t) * 16_777_216.0) as u32;
            let fx = f64::from(crate::kernel::thesis_q30(r)) / f64::from(1u32 << 30);
            worst = worst.max((f64::from(thesis_f32(t)) - fx).abs());
            if raw == u32::MAX {
                break;
            }
            raw = raw.saturating_add(1 + raw / 5_000);
        }
        println!("thesis kernel, f32 against Q2.30: {worst:e}");
        assert!(worst <= THESIS_KERNEL_ERROR_F32, "{worst:e}");
    }

    #[test]
    fn kernels_never_return_subnormals() {
        dense_f32_grid(|t| {
            for k in [thesis_f32(t), gaussian_f32(t)] {
                assert!(k == 0.0 || k.is_normal(), "t = {t:e}: {k:e}");
                assert!((0.0..=1.0).contains(&k), "t = {t:e}: {k:e}");
            }
        });
    }

    #[test]
    fn conversions_round_as_stated() {
        for bits in [
            0,
            1,
            -1,
            255 << 16,
            256 << 16,
            i32::MAX,
            i32::MIN,
            0x1234_5678,
        ] {
            let x = I16F16::from_bits(bits);
            let want = x.to_num::<f64>();
            let got = f64::from(reading_f32(x));
            if want.abs() < 256.0 {
                assert_eq!(got, want, "{x}");
            }
            assert!((got - want).abs() <= want.abs() * f64::from(f32::EPSILON) / 2.0);
        }
        for bits in [1i64, -1, (1 << 41) - 1, -(1 << 40) + 3, 0x1_2345_6789] {
            let s = I24F40::from_bits(bits);
            let want = s.to_num::<f64>();
            let got = f64::from(step_f32(s));
            assert!((got - want).abs() <= want.abs() * f64::from(f32::EPSILON) / 2.0);
        }
        assert_eq!(coord_f32(I8F24::from_num(64)), 64.0);
        assert_eq!(coord_f32(I8F24::from_bits(i32::MAX)), 128.0);
        assert_eq!(T_MAX_F32, f32::from_bits(128.0f32.to_bits() - 1));
    }

    #[test]
    fn masks_and_selects() {
        assert_eq!(F32::left_mask(2.0, 1.0), u32::MAX);
        assert_eq!(F32::left_mask(1.0, 1.0), 0, "ties go right");
        assert_eq!(F32::ge_mask(1.0, 1.0), u32::MAX);
        assert_eq!(
            F32::select_value(u32::MAX, -0.0, 3.0).to_bits(),
            (-0.0f32).to_bits()
        );
        assert_eq!(F32::select_value(0, -0.0, 3.0), 3.0);
        assert_eq!(F32::project(&[1.0], &[I16F16::MAX], 0.0, 8.0), 8.0);
        assert_eq!(F32::project(&[1.0], &[I16F16::MIN], 0.0, 8.0), -8.0);
        assert_eq!(F32::sq_dist(64.0, -64.0), T_MAX_F32);
        assert_eq!(F32::add_sq(T_MAX_F32, T_MAX_F32), T_MAX_F32);
        assert_eq!(F32::mul_feat(1e-20, 1e-20), 0.0);
        assert_eq!(F32::mul_feat(0.5, 0.25), 0.125);
    }

    /// Why micromath's `exp` and `sqrt` are not used: measured against f64 over the
    /// Gaussian's range (exp(-t/2), t ∈ [0, 256)) and the thesis kernel's (√t), they are far
    /// from the bounds above.
    #[test]
    fn micromath_exp_and_sqrt_are_too_coarse() {
        let (mut e_exp, mut e_sqrt) = (0.0f64, 0.0f64);
        for i in 1..25_600 {
            let t = i as f32 / 100.0;
            let x = f64::from(t);
            let e = f64::from(F32Ext::exp(-t / 2.0));
            e_exp = e_exp.max((e - libm::exp(-x / 2.0)).abs());
            let r = f64::from(F32Ext::sqrt(t));
            e_sqrt = e_sqrt.max((r - libm::sqrt(x)).abs() / libm::sqrt(x).max(1e-30));
        }
        println!("micromath exp: absolute error {e_exp:e}; sqrt: relative error {e_sqrt:e}");
        assert!(e_exp > 10.0 * GAUSSIAN_KERNEL_ERROR_F32);
        assert!(e_sqrt > 1e-3);
    }
}
