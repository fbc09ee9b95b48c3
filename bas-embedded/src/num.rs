//! The arithmetic the controller is written over, and its two instances.
//!
//! The feature map, the value of a node and the action search are written once, generic
//! over [`Arith`]. The trainer runs them with [`F64`]; the microcontroller with [`Fixed`].
//! "Fixed point agrees with f64" therefore compares two instances of the same code.
//!
//! # Fixed-point formats ([`Fixed`]) and why
//!
//! | quantity | format | range | resolution | why |
//! |---|---|---|---|---|
//! | state reading | `I16F16` | ±32768 | 1.5e-5 | physical units of every built-in plant fit with room |
//! | projection coefficient | `I12F20` | ±2048 | 9.5e-7 | z-scoring by a small spread (bicycle ω: ~0.01) makes coefficients ~100 |
//! | coordinate (kernel units) | `I8F24` | ±128 | 6.0e-8 | coordinates are O(1); clamped to the blob's limit (≤ 64) |
//! | search-point step | `I24F40` | ±2^23 | 9.1e-13 | 16-bit dimensions step by ~1.5e-5; the product with a 17-bit half-code stays exact to 1 LSB of a coordinate |
//! | squared distance t | `I8F24`, 0 ≤ t < 128 | [0, 128) | 6.0e-8 | saturates at 128, where the thesis kernel is 0.0035 and the Gaussian 1.6e-28 |
//! | feature value | `I2F30` | ±2 | 9.3e-10 | kernels lie in (0, 1]; polynomial terms are kept below 2 by their limit |
//! | weight | `i32` with a blob-wide exponent | ±2^23 raw | 2^-23 of the largest weight | keeps 23 significant bits whatever the weights' scale |
//! | node value | `i64` | | | exact sum of up to 512 products (2^54 each) |
//!
//! Every operation on the decision path is branch-free or has a fixed trip count, so a
//! decision costs the same instructions for every state.
use fixed::types::{I12F20, I16F16, I24F40, I2F30, I8F24};
use serde::{de::DeserializeOwned, Serialize};

use crate::features::Kernel;
use crate::tables;

/// Largest squared distance (kernel units) the feature map distinguishes: just below 128.
pub const T_MAX: f64 = 128.0 - 1.0 / (1u64 << 24) as f64;

/// Largest number of weights a policy may have (keeps the `i64` node value exact).
pub const MAX_WEIGHTS: usize = 512;

/// Largest weight magnitude, raw, after the exporter's scaling (2^23).
pub const WEIGHT_RAW_MAX: i32 = 1 << 23;

/// The numbers a policy is computed in. See the module docs for the formats.
pub trait Arith {
    /// A state reading, in the plant's units.
    type Input: Copy + Default + core::fmt::Debug;
    /// A coefficient of the state projection.
    type Coef: Copy + Default + PartialEq + core::fmt::Debug + Serialize + DeserializeOwned;
    /// A coordinate of the feature space (kernel units).
    type Coord: Copy + Default + PartialEq + core::fmt::Debug + Serialize + DeserializeOwned;
    /// The coordinate change per half-code of a search point.
    type Step: Copy + Default + PartialEq + core::fmt::Debug + Serialize + DeserializeOwned;
    /// A squared distance.
    type Sq: Copy + Default + core::fmt::Debug;
    /// A feature value.
    type Feat: Copy + Default + core::fmt::Debug;
    /// A weight.
    type Weight: Copy + Default + PartialEq + core::fmt::Debug + Serialize + DeserializeOwned;
    /// The value of a node (or of a choice); only compared, never converted.
    type Value: Copy + core::fmt::Debug;

    /// `clamp(Σ row_k · s_k + offset, -limit, limit)`.
    fn project(
        row: &[Self::Coef],
        s: &[Self::Input],
        offset: Self::Coord,
        limit: Self::Coord,
    ) -> Self::Coord;
    /// The coordinate of the search point `origin + h · step` (h in half-codes).
    fn point(origin: Self::Coord, step: Self::Step, h: u32) -> Self::Coord;
    /// `min((a - c)², T_MAX)`.
    fn sq_dist(a: Self::Coord, c: Self::Coord) -> Self::Sq;
    /// The zero squared distance.
    fn sq_zero() -> Self::Sq;
    /// `min(a + b, T_MAX)`.
    fn add_sq(a: Self::Sq, b: Self::Sq) -> Self::Sq;
    /// The radial basis function of a squared distance.
    fn kernel(kernel: Kernel, t: Self::Sq) -> Self::Feat;
    /// The constant feature, 1.
    fn one() -> Self::Feat;
    /// A coordinate used as a polynomial factor.
    fn coord_feat(c: Self::Coord) -> Self::Feat;
    /// The product of two polynomial factors (saturating).
    fn mul_feat(a: Self::Feat, b: Self::Feat) -> Self::Feat;
    /// The zero value.
    fn zero() -> Self::Value;
    /// `acc + w · f`.
    fn mac(acc: Self::Value, w: Self::Weight, f: Self::Feat) -> Self::Value;
    /// All ones when `left > right` strictly (go left), else zero (ties go right).
    fn left_mask(left: Self::Value, right: Self::Value) -> u32;
    /// All ones when `candidate >= best` (a later maximum wins, as ties go right).
    fn ge_mask(candidate: Self::Value, best: Self::Value) -> u32;
    /// `if mask != 0 { a } else { b }` for values.
    fn select_value(mask: u32, a: Self::Value, b: Self::Value) -> Self::Value;

    /// The RBF value of a node: `w_0 + Σ_i Σ_j w_ij · kernel(add_sq(s_i, a_j))` over the state
    /// cells' sums `s_i` (outer) and the action cells' sums `a_j` (inner), the feature order.
    /// The weights are read in order; missing ones end the sum. An instance may specialise
    /// this hot loop but must compute the same value as this definition.
    #[inline(always)]
    fn rbf_sum(
        kernel: Kernel,
        w: &[Self::Weight],
        state: &[Self::Sq],
        action: &[Self::Sq],
    ) -> Self::Value {
        let mut w = w.iter();
        let Some(w0) = w.next() else {
            return Self::zero();
        };
        let mut acc = Self::mac(Self::zero(), *w0, Self::one());
        for s in state {
            for a in action {
                if let Some(wi) = w.next() {
                    acc = Self::mac(acc, *wi, Self::kernel(kernel, Self::add_sq(*s, *a)));
                }
            }
        }
        acc
    }
}

/// Reference arithmetic in `f64`: what the trainer optimises.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct F64;

impl Arith for F64 {
    type Input = f64;
    type Coef = f64;
    type Coord = f64;
    type Step = f64;
    type Sq = f64;
    type Feat = f64;
    type Weight = f64;
    type Value = f64;

    fn project(row: &[f64], s: &[f64], offset: f64, limit: f64) -> f64 {
        let x = row.iter().zip(s).fold(offset, |acc, (c, v)| acc + c * v);
        // NaN readings saturate like the fixed-point path (which reads NaN as 0).
        if x.is_nan() {
            0.0_f64.clamp(-limit, limit)
        } else {
            x.clamp(-limit, limit)
        }
    }
    fn point(origin: f64, step: f64, h: u32) -> f64 {
        origin + f64::from(h) * step
    }
    fn sq_dist(a: f64, c: f64) -> f64 {
        let d = a - c;
        (d * d).min(T_MAX)
    }
    fn sq_zero() -> f64 {
        0.0
    }
    fn add_sq(a: f64, b: f64) -> f64 {
        (a + b).min(T_MAX)
    }
    fn kernel(kernel: Kernel, t: f64) -> f64 {
        match kernel {
            Kernel::Thesis => libm::exp(-libm::sqrt(t) / 2.0),
            Kernel::Gaussian => libm::exp(-t / 2.0),
        }
    }
    fn one() -> f64 {
        1.0
    }
    fn coord_feat(c: f64) -> f64 {
        c
    }
    fn mul_feat(a: f64, b: f64) -> f64 {
        a * b
    }
    fn zero() -> f64 {
        0.0
    }
    fn mac(acc: f64, w: f64, f: f64) -> f64 {
        acc + w * f
    }
    fn left_mask(left: f64, right: f64) -> u32 {
        if left > right {
            u32::MAX
        } else {
            0
        }
    }
    fn ge_mask(candidate: f64, best: f64) -> u32 {
        if candidate >= best {
            u32::MAX
        } else {
            0
        }
    }
    fn select_value(mask: u32, a: f64, b: f64) -> f64 {
        if mask != 0 {
            a
        } else {
            b
        }
    }
}

/// The microcontroller's arithmetic: integers only, branch-free. Formats in the module docs.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Fixed;

/// Raw squared-distance ceiling (Q8.24, just below 128).
const T_MAX_RAW: i32 = i32::MAX;

/// `a` where `mask` is all ones, `b` where it is zero (for i64).
#[inline(always)]
fn select_i64(mask: u32, a: i64, b: i64) -> i64 {
    // On ARMv6-M (no conditional execution) a compiler that sees through the mask makes a
    // branch of it, and the instruction count would depend on the data: hide the mask.
    #[cfg(not(has_clz))]
    let mask = core::hint::black_box(mask);
    let m = i64::from(mask as i32); // 0 or -1
    (a & m) | (b & !m)
}

/// All ones if `x < 0` (i64), else zero.
#[inline(always)]
fn neg_mask_i64(x: i64) -> u32 {
    (x >> 63) as u32
}

/// `a · b` as u64. ARMv6-M (Cortex-M0, no `has_clz`) has no long multiply and would call a
/// library routine: there, four 16-bit products, a fixed instruction sequence.
#[inline(always)]
fn mul_u32(a: u32, b: u32) -> u64 {
    #[cfg(has_clz)]
    {
        u64::from(a).wrapping_mul(u64::from(b))
    }
    #[cfg(not(has_clz))]
    {
        mul_u32_halves(a, b)
    }
}

/// [`mul_u32`] by 16-bit halves (what ARMv6-M runs; tested against u64 on the host).
#[inline(always)]
#[cfg_attr(has_clz, allow(dead_code))]
fn mul_u32_halves(a: u32, b: u32) -> u64 {
    let (al, ah) = (a & 0xFFFF, a >> 16);
    let (bl, bh) = (b & 0xFFFF, b >> 16);
    let mid = u64::from(al.wrapping_mul(bh)).wrapping_add(u64::from(ah.wrapping_mul(bl)));
    (u64::from(ah.wrapping_mul(bh)) << 32)
        .wrapping_add(mid << 16)
        .wrapping_add(u64::from(al.wrapping_mul(bl)))
}

/// `a · b` as i64 (exact), through [`mul_u32`] on ARMv6-M:
/// `a·b ≡ ua·ub - 2^32 (ua·[b<0] + ub·[a<0])  (mod 2^64)`.
#[inline(always)]
fn mul_i32(a: i32, b: i32) -> i64 {
    #[cfg(has_clz)]
    {
        i64::from(a).wrapping_mul(i64::from(b))
    }
    #[cfg(not(has_clz))]
    {
        mul_i32_halves(a, b)
    }
}

/// [`mul_i32`] from the unsigned halves product (ARMv6-M; tested against i64 on the host).
#[inline(always)]
#[cfg_attr(has_clz, allow(dead_code))]
fn mul_i32_halves(a: i32, b: i32) -> i64 {
    let p = mul_u32_halves(a as u32, b as u32);
    // The sign masks go through black_box: seen through, `mask & x` becomes a branch on
    // ARMv6-M, and the instruction count would follow the signs of the data.
    let (ma, mb) = core::hint::black_box(((a >> 31) as u32, (b >> 31) as u32));
    let corr = (ma & (b as u32)).wrapping_add(mb & (a as u32));
    p.wrapping_sub(u64::from(corr) << 32) as i64
}

/// Branch-free clamp of `x` to `[-lim, lim]` (lim ≥ 0, |x| < 2^62).
#[inline(always)]
fn clamp_i64(x: i64, lim: i64) -> i64 {
    let hi = select_i64(neg_mask_i64(lim.wrapping_sub(x)), lim, x);
    let lo = lim.wrapping_neg();
    select_i64(neg_mask_i64(hi.wrapping_sub(lo)), lo, hi)
}

/// Branch-free `min(x, ceiling)` for non-negative i64 below 2^62.
#[inline(always)]
fn min_i64(x: i64, ceiling: i64) -> i64 {
    select_i64(neg_mask_i64(ceiling.wrapping_sub(x)), ceiling, x)
}

/// Index of the highest set bit of `x` (x ≥ 1), branch-free.
#[cfg_attr(has_clz, allow(dead_code))]
#[inline(always)]
fn top_bit(x: u32) -> u32 {
    #[cfg(has_clz)]
    {
        31u32.wrapping_sub(x.leading_zeros())
    }
    #[cfg(not(has_clz))]
    {
        // Binary bit scan with masks instead of branches (ARMv6-M has no CLZ); x < 2^31.
        let mut x = x;
        let mut r = 0u32;
        let b = (0xFFFFu32.wrapping_sub(x) >> 31) << 4;
        x >>= b;
        r |= b;
        let b = (0xFFu32.wrapping_sub(x) >> 31) << 3;
        x >>= b;
        r |= b;
        let b = (0xFu32.wrapping_sub(x) >> 31) << 2;
        x >>= b;
        r |= b;
        let b = (0x3u32.wrapping_sub(x) >> 31) << 1;
        x >>= b;
        r |= b;
        // x ∈ [0, 3]: its top bit is x >> 1 (a shift, which no compiler turns into a branch).
        r | (x >> 1)
    }
}

#[cfg(has_clz)]
/// Leading zeros of `x` for x < 2^31, branch-free (0 counts as 31 or 32: both give the same
/// table position below).
#[inline(always)]
fn leading_zeros(x: u32) -> u32 {
    #[cfg(has_clz)]
    {
        x.leading_zeros()
    }
    #[cfg(not(has_clz))]
    {
        31u32.wrapping_sub(top_bit(x | 1))
    }
}

/// Segment bits per octave of the kernel tables.
const SEG: u32 = tables::SEG_BITS;
/// Fraction bits of the normalised mantissa: `t` shifted so its top bit sits at bit 30.
const MANT: u32 = 30 - SEG;
/// Leading zeros of a table position's top bit at the first segmented octave, plus one.
#[cfg(has_clz)]
const EXP_BIAS: i32 = 31 - SEG as i32;
/// Kernel tables padded so that every index the lookup can form is in range: the lookup's
/// exponent is at most 31 - SEG (leading zeros ≥ 0) and its mantissa index below 2^(SEG+1),
/// so the compiler sees the bound and needs no check. The padding repeats the last node (it
/// is never read for t < 2^31).
const PADDED: usize = ((31 - SEG as usize) << SEG) + (2 << SEG) + 1;

// Evaluated at compile time only: an out-of-range index would be a build error, not a panic.
#[allow(clippy::indexing_slicing, clippy::arithmetic_side_effects)]
const fn pad<const N: usize>(t: &[i32; N]) -> [i32; PADDED] {
    let mut out = [0i32; PADDED];
    let mut i = 0;
    while i < PADDED {
        out[i] = if i < N { t[i] } else { t[N - 1] };
        i += 1;
    }
    out
}

#[cfg(not(any(feature = "kernel-thesis", feature = "kernel-gaussian")))]
compile_error!("bas-embedded needs at least one of the features kernel-thesis, kernel-gaussian");

/// The thesis kernel's table, padded (see [`PADDED`]).
#[cfg(feature = "kernel-thesis")]
static THESIS: [i32; PADDED] = pad(&tables::THESIS);
/// The Gaussian's table, padded.
#[cfg(feature = "kernel-gaussian")]
static GAUSSIAN: [i32; PADDED] = pad(&tables::GAUSSIAN);

/// Whether this build links the table of `kernel` (cargo features `kernel-thesis`,
/// `kernel-gaussian`; both by default). A policy with a kernel left out does not validate.
pub const fn kernel_available(kernel: Kernel) -> bool {
    match kernel {
        Kernel::Thesis => cfg!(feature = "kernel-thesis"),
        Kernel::Gaussian => cfg!(feature = "kernel-gaussian"),
    }
}

/// `max(top bit of t - SEG, 0)` (0 for t = 0), branch-free.
#[inline(always)]
fn segment_shift(t: u32) -> u32 {
    #[cfg(has_clz)]
    {
        let d = EXP_BIAS.wrapping_sub(leading_zeros(t) as i32);
        (d & !(d >> 31)) as u32
    }
    #[cfg(not(has_clz))]
    {
        // A table, not a max: on ARMv6-M a compiler turns the max into a branch.
        // Evaluated at compile time only (a bad index would be a build error).
        #[allow(clippy::indexing_slicing, clippy::arithmetic_side_effects)]
        const fn shifts() -> [u8; 32] {
            let mut out = [0u8; 32];
            let mut top = 0;
            while top < 32 {
                out[top] = if top > SEG as usize {
                    (top - SEG as usize) as u8
                } else {
                    0
                };
                top += 1;
            }
            out
        }
        static SHIFT_OF_TOP: [u8; 32] = shifts();
        let top = top_bit(t | 1) & 31;
        u32::from(SHIFT_OF_TOP.get(top as usize).copied().unwrap_or(0))
    }
}

/// Interpolate a kernel table at the raw squared distance `t` (Q8.24, 0 ≤ t < 2^31).
///
/// Below 2^(SEG_BITS+1) LSB each raw value has its node; above, octave e is cut into
/// 2^SEG_BITS segments of 2^s LSB (s = e - SEG_BITS). The value is
/// `a + ⌊(b - a) · frac / 2^s⌋` between the segment's nodes a and b; it is computed as
/// `⌊(b - a) · (frac · 2^(MANT - s)) / 2^MANT⌋`, the same rational number, so that the shift is
/// a constant (the mantissa `t · 2^(MANT - s)` gives index and fraction at once). Fixed
/// instruction count for every `t`.
#[inline(always)]
pub(crate) fn kernel_lookup(table: &[i32; PADDED], t: i32) -> i32 {
    let t = (t & i32::MAX) as u32;
    let s = segment_shift(t); // max(top bit - SEG, 0)
    let u = t.wrapping_shl(MANT.wrapping_sub(s)); // top bit at 30 (or t < 2^(SEG+1))
    let idx = ((s << SEG) as usize).wrapping_add(((u >> MANT) & ((2 << SEG) - 1)) as usize);
    let frac = u & ((1u32 << MANT) - 1);
    let (a, b) = match table.get(idx..idx.wrapping_add(2)) {
        Some(&[a, b]) => (a, b),
        _ => (0, 0),
    };
    let slope = b.wrapping_sub(a);
    a.wrapping_add(interpolate(slope, frac))
}

/// `⌊slope · frac / 2^MANT⌋` for |slope| ≤ 2^30 (nodes lie in [0, 2^30]), frac < 2^MANT.
#[inline(always)]
fn interpolate(slope: i32, frac: u32) -> i32 {
    #[cfg(has_clz)]
    {
        (mul_i32(slope, frac as i32) >> MANT) as i32
    }
    #[cfg(not(has_clz))]
    {
        interpolate_halves(slope, frac)
    }
}

/// [`interpolate`] in 32-bit arithmetic (ARMv6-M; tested against i64 on the host).
#[inline(always)]
#[cfg_attr(has_clz, allow(dead_code))]
fn interpolate_halves(slope: i32, frac: u32) -> i32 {
    {
        // 16-bit halves, all in i32: slope = sh 2^16 + sl, frac = fh 2^16 + fl (fh < 2^9),
        // P = sh·fh 2^32 + mid 2^16 + sl·fl with mid = sh·fl + sl·fh, |mid| < 2^31, and
        // ⌊P / 2^25⌋ = sh·fh 2^7 + ⌊(mid + ⌊sl·fl / 2^16⌋) / 2^9⌋ (MANT = 25).
        const _: () = assert!(MANT == 25);
        let (sh, sl) = (slope >> 16, slope & 0xFFFF);
        let (fh, fl) = ((frac >> 16) as i32, (frac & 0xFFFF) as i32);
        let mid = sh.wrapping_mul(fl).wrapping_add(sl.wrapping_mul(fh));
        let low = ((sl as u32).wrapping_mul(fl as u32) >> 16) as i32;
        (sh.wrapping_mul(fh) << 7).wrapping_add(mid.wrapping_add(low) >> 9)
    }
}

/// The padded table of a kernel.
#[inline(always)]
fn table_of(kernel: Kernel) -> &'static [i32; PADDED] {
    // A kernel left out of the build never gets here: its policies do not validate.
    #[cfg(all(feature = "kernel-thesis", feature = "kernel-gaussian"))]
    match kernel {
        Kernel::Thesis => &THESIS,
        Kernel::Gaussian => &GAUSSIAN,
    }
    #[cfg(all(feature = "kernel-thesis", not(feature = "kernel-gaussian")))]
    {
        let _ = kernel;
        &THESIS
    }
    #[cfg(all(feature = "kernel-gaussian", not(feature = "kernel-thesis")))]
    {
        let _ = kernel;
        &GAUSSIAN
    }
}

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
        // |a - c| < 2^32: its square is exact in u64.
        // d = a - c has 33 bits: d = dh 2^32 + dl with dh ∈ {-1, 0}, and
        // d² ≡ dl² - [dh = -1] dl 2^33 (mod 2^64), exact as d² < 2^64. No abs: compilers turn
        // an abs into a branch on Cortex-M0.
        let d = i64::from(a.to_bits()).wrapping_sub(i64::from(c.to_bits()));
        let (dh, dl) = ((d >> 32) as u32, d as u32);
        let sq = mul_u32(dl, dl).wrapping_sub(u64::from(dl & dh) << 33);
        let t = sq >> 24;
        I8F24::from_bits(min_i64(t as i64, i64::from(T_MAX_RAW)) as i32)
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
    fn kernel(kernel: Kernel, t: I8F24) -> I2F30 {
        I2F30::from_bits(kernel_lookup(table_of(kernel), t.to_bits()))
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
    fn rbf_sum(kernel: Kernel, w: &[i32], state: &[I8F24], action: &[I8F24]) -> i64 {
        let table = table_of(kernel);
        let mut w = w.iter();
        let Some(w0) = w.next() else {
            return 0;
        };
        #[cfg(has_clz)]
        {
            let mut rest = w.as_slice();
            let na = action.len();
            let mut acc = mul_i32(*w0, 1 << 30);
            for s in state {
                let s = s.to_bits() as u32;
                let Some((row, tail)) = rest.split_at_checked(na) else {
                    break;
                };
                rest = tail;
                for (a, wi) in action.iter().zip(row) {
                    let f = kernel_lookup(table, sat_sum(s, a.to_bits() as u32));
                    acc = acc.wrapping_add(mul_i32(*wi, f));
                }
            }
            acc
        }
        #[cfg(not(has_clz))]
        {
            // ARMv6-M: Σ w·f by 16-bit halves, w = wh 2^16 + wl, f = fh 2^16 + fl:
            // w·f = wh·fh 2^32 + (wh·fl + wl·fh) 2^16 + wl·fl, each part summed on its own
            // (hh mod 2^32, mid mod 2^48, ll mod 2^64 are all the final sum needs).
            let mut hh = 0i32;
            let mut mid = 0i64;
            let mut ll = 0u64;
            let mut rest = w.as_slice();
            let na = action.len();
            for s in state {
                let s = s.to_bits() as u32;
                let Some((row, tail)) = rest.split_at_checked(na) else {
                    break;
                };
                rest = tail;
                for (a, wi) in action.iter().zip(row) {
                    {
                        let f = kernel_lookup(table, sat_sum(s, a.to_bits() as u32));
                        let (wh, wl) = (*wi >> 16, *wi & 0xFFFF);
                        let (fh, fl) = (f >> 16, f & 0xFFFF);
                        hh = hh.wrapping_add(wh.wrapping_mul(fh));
                        mid = mid
                            .wrapping_add(i64::from(wh.wrapping_mul(fl)))
                            .wrapping_add(i64::from(wl.wrapping_mul(fh)));
                        ll = ll.wrapping_add(u64::from((wl as u32).wrapping_mul(fl as u32)));
                    }
                }
            }
            mul_i32(*w0, 1 << 30)
                .wrapping_add(i64::from(hh) << 32)
                .wrapping_add(mid << 16)
                .wrapping_add(ll as i64)
        }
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

    fn kernel_f64(k: Kernel, t: f64) -> f64 {
        F64::kernel(k, t)
    }

    /// The tables agree with f64 over a dense grid of t, with the stated bounds:
    /// thesis kernel |err| ≤ 2.5e-5, Gaussian ≤ 6.5e-5 (linear interpolation, 32 segments per
    /// octave; the Q2.30 rounding adds ≤ 1e-9).
    #[test]
    fn kernel_tables_match_f64() {
        for (k, bound) in [(Kernel::Thesis, 2.5e-5), (Kernel::Gaussian, 6.5e-5)] {
            let mut worst = 0.0f64;
            let mut raw = 0u32;
            while raw < (1u32 << 31) - 1 {
                let t = f64::from(raw) / f64::from(1u32 << 24);
                let fx = f64::from(kernel_lookup(table_of(k), raw as i32)) / f64::from(1u32 << 30);
                worst = worst.max((fx - kernel_f64(k, t)).abs());
                // Geometric-ish walk: every small value, then ~20k points per octave.
                raw = raw.saturating_add(1 + raw / 20_000);
            }
            assert!(worst <= bound, "{k:?}: worst error {worst:e} > {bound:e}");
        }
    }

    /// The Cortex-M0 arithmetic (16-bit halves) equals the wide arithmetic, on edge values
    /// and a pseudo-random sweep; and the kernel tables only ever decrease (so the
    /// interpolation's |slope| ≤ 2^30 bound holds).
    #[test]
    fn cortex_m0_arithmetic_is_exact() {
        let edges = [
            0u32,
            1,
            2,
            0xFFFF,
            0x1_0000,
            0x7FFF_FFFF,
            0x8000_0000,
            0xFFFF_FFFF,
        ];
        let mut x = 0x1234_5678u64;
        let mut next = || {
            x = x
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (x >> 32) as u32
        };
        let mut pairs: std::vec::Vec<(u32, u32)> = vec![];
        for &a in &edges {
            for &b in &edges {
                pairs.push((a, b));
            }
        }
        for _ in 0..200_000 {
            pairs.push((next(), next()));
        }
        for &(a, b) in &pairs {
            assert_eq!(mul_u32_halves(a, b), u64::from(a) * u64::from(b));
            let (ia, ib) = (a as i32, b as i32);
            assert_eq!(mul_i32_halves(ia, ib), i64::from(ia) * i64::from(ib));
            let slope = (ia >> 1) % (1 << 30);
            let frac = b & ((1 << MANT) - 1);
            assert_eq!(
                interpolate_halves(slope, frac),
                ((i64::from(slope) * i64::from(frac)) >> MANT) as i32,
                "slope {slope} frac {frac}"
            );
        }
        for t in [&tables::THESIS[..], &tables::GAUSSIAN[..]] {
            assert!(t
                .windows(2)
                .all(|w| w[1] <= w[0] && w[0] <= 1 << 30 && w[1] >= 0));
        }
    }

    /// The lookup with the constant-shift interpolation equals the original form
    /// `a + ⌊(b - a) · frac / 2^s⌋` for every t on a dense sweep.
    #[test]
    fn kernel_lookup_equals_the_direct_form() {
        fn direct(table: &[i32], t: i32) -> i32 {
            let t = (t & i32::MAX) as u32;
            let top = 31 - (t | 1).leading_zeros();
            let d = top as i32 - tables::SEG_BITS as i32;
            let s = d.max(0) as u32;
            let idx = ((s << tables::SEG_BITS) + (t >> s)) as usize;
            let frac = t & ((1u32 << s) - 1);
            let (a, b) = (table[idx], table[idx + 1]);
            a + ((i64::from(b - a) * i64::from(frac)) >> s) as i32
        }
        for k in [Kernel::Thesis, Kernel::Gaussian] {
            let raw_table: &[i32] = match k {
                Kernel::Thesis => &tables::THESIS,
                Kernel::Gaussian => &tables::GAUSSIAN,
            };
            let mut raw = 0u32;
            while raw < (1u32 << 31) - 1 {
                assert_eq!(
                    kernel_lookup(table_of(k), raw as i32),
                    direct(raw_table, raw as i32),
                    "{k:?} t = {raw}"
                );
                raw = raw.saturating_add(1 + raw / 5_000);
            }
            let last = i32::MAX;
            assert_eq!(kernel_lookup(table_of(k), last), direct(raw_table, last));
        }
    }

    #[test]
    fn top_bit_matches_leading_zeros() {
        let mut x = 1u32;
        while x < (1 << 31) {
            for y in [x, x + x / 3, (x << 1) - 1] {
                assert_eq!(top_bit(y), 31 - y.leading_zeros(), "x = {y}");
            }
            x <<= 1;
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
