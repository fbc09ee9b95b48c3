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
//! | coordinate (kernel units) | `I8F24` | ±128 | 6.0e-8 | coordinates are O(1); within ±64 (validated: state limits, centres, search points), so a difference is exact in 32 bits |
//! | search-point step | `I24F40` | ±2^23 | 9.1e-13 | 16-bit dimensions step by ~1.5e-5; the product with a 17-bit half-code stays exact to 1 LSB of a coordinate |
//! | squared distance | `I8F24`, 0 ≤ t < 128 | [0, 128) | 6.0e-8 | saturates at 128, where the thesis kernel is 0.0035 and the Gaussian 1.6e-28 |
//! | kernel argument (state cell + action cell) | `u32`, Q8.24 | [0, 256) | 6.0e-8 | the sum of two saturated distances is not saturated again: no instruction for it |
//! | kernel value | Q10.22 in `u32` | [0, 1] | 2.4e-7 | table nodes exact to 1.2e-7; 23 bits keep the children's small differences (a Q0.16 kernel lost 0.8 % of the closed-loop agreement with f64) |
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

/// Largest coordinate magnitude (kernel units): state limits, centres and search points.
pub const COORD_MAX: f64 = 64.0;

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
    /// Whether a coordinate lies in [-64, 64] (every coordinate of a valid policy does).
    fn coord_ok(c: Self::Coord) -> bool;
    /// The zero squared distance.
    fn sq_zero() -> Self::Sq;
    /// `min(a + b, T_MAX)`.
    fn add_sq(a: Self::Sq, b: Self::Sq) -> Self::Sq;
    /// The radial basis function at `s + a`, the sum of a state cell's and an action cell's
    /// squared distances: each is below `T_MAX` (128), the sum is *not* saturated (< 256).
    fn kernel_sum(kernel: Kernel, s: Self::Sq, a: Self::Sq) -> Self::Feat;
    /// The radial basis function of one squared distance.
    #[inline(always)]
    fn kernel(kernel: Kernel, t: Self::Sq) -> Self::Feat {
        Self::kernel_sum(kernel, t, Self::sq_zero())
    }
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
    /// `a - b` for values.
    fn diff(a: Self::Value, b: Self::Value) -> Self::Value;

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
                    acc = Self::mac(acc, *wi, Self::kernel_sum(kernel, *s, *a));
                }
            }
        }
        acc
    }

    /// `rbf_sum(w, state, left) - rbf_sum(w, state, right)`: the binary V search's comparison
    /// of two children (same state cells, `left.len() == right.len()`). Comparing it with
    /// zero decides exactly as comparing the two sums (in f64 too: `a - b > 0 ⇔ a > b` for
    /// finite values). Fixed point specialises it to one pass over the weights for both
    /// children, exact, so the same value.
    #[inline(always)]
    fn rbf_diff(
        kernel: Kernel,
        w: &[Self::Weight],
        state: &[Self::Sq],
        left: &[Self::Sq],
        right: &[Self::Sq],
    ) -> Self::Value {
        Self::diff(
            Self::rbf_sum(kernel, w, state, left),
            Self::rbf_sum(kernel, w, state, right),
        )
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
    fn coord_ok(c: f64) -> bool {
        c.abs() <= COORD_MAX
    }
    fn sq_zero() -> f64 {
        0.0
    }
    fn add_sq(a: f64, b: f64) -> f64 {
        (a + b).min(T_MAX)
    }
    fn kernel_sum(kernel: Kernel, s: f64, a: f64) -> f64 {
        let t = s + a;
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
    fn diff(a: f64, b: f64) -> f64 {
        a - b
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
    #[cfg(any(armv6m, armv8m_base))]
    let mask = core::hint::black_box(mask);
    let m = i64::from(mask as i32); // 0 or -1
    (a & m) | (b & !m)
}

/// `|x|` as u32 (so `i32::MIN` gives 2^31) without a branch: by the sign mask, on ARMv6-M
/// by [`abs_v6m`] (there the mask form becomes a branch).
#[inline(always)]
pub(crate) fn abs_masked(x: i32) -> u32 {
    #[cfg(any(armv6m, armv8m_base))]
    {
        abs_v6m(x)
    }
    #[cfg(not(any(armv6m, armv8m_base)))]
    {
        let m = x >> 31;
        (x ^ m).wrapping_sub(m) as u32
    }
}

/// `|x|` as `x · (±1)`, the sign `(x >> 31) | 1`: one multiply, which the compiler does not
/// turn into a branch on ARMv6-M (an opaque mask would cost a store and a load). Tested
/// against `unsigned_abs` on the host.
#[inline(always)]
#[cfg_attr(not(any(armv6m, armv8m_base)), allow(dead_code))]
fn abs_v6m(x: i32) -> u32 {
    x.wrapping_mul((x >> 31) | 1) as u32
}

/// All ones iff `hi ≥ 2^23`, for `hi ≤ 2^30` (the high word of a squared distance), on
/// ARMv6-M: `((hi >> 23) + 127) >> 7` is 1 for `hi >> 23` in 1..=128 and 0 for 0 —
/// arithmetic the compiler does not read as a comparison (which would become a branch
/// there), and no opaque value through memory. Tested against the comparison on the host.
#[inline(always)]
#[cfg_attr(not(any(armv6m, armv8m_base)), allow(dead_code))]
fn over_mask_v6m(hi: u32) -> u32 {
    0u32.wrapping_sub((hi >> 23).wrapping_add(127) >> 7)
}

/// All ones if `x < 0` (i64), else zero.
#[inline(always)]
fn neg_mask_i64(x: i64) -> u32 {
    (x >> 63) as u32
}

/// `a · b` as u64. ARMv6-M (Cortex-M0) and ARMv8-M Baseline have no long multiply and would call a
/// library routine: there, four 16-bit products, a fixed instruction sequence.
#[inline(always)]
fn mul_u32(a: u32, b: u32) -> u64 {
    #[cfg(not(any(armv6m, armv8m_base)))]
    {
        u64::from(a).wrapping_mul(u64::from(b))
    }
    #[cfg(any(armv6m, armv8m_base))]
    {
        mul_u32_halves(a, b)
    }
}

/// [`mul_u32`] by 16-bit halves (what ARMv6-M runs; tested against u64 on the host).
#[inline(always)]
#[cfg_attr(not(any(armv6m, armv8m_base)), allow(dead_code))]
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
    #[cfg(not(any(armv6m, armv8m_base)))]
    {
        i64::from(a).wrapping_mul(i64::from(b))
    }
    #[cfg(any(armv6m, armv8m_base))]
    {
        mul_i32_halves(a, b)
    }
}

/// [`mul_i32`] from the unsigned halves product (ARMv6-M; tested against i64 on the host).
#[inline(always)]
#[cfg_attr(not(any(armv6m, armv8m_base)), allow(dead_code))]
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

#[cfg(not(any(feature = "kernel-thesis", feature = "kernel-gaussian")))]
compile_error!("bas-embedded needs at least one of the features kernel-thesis, kernel-gaussian");

/// A kernel table: `tables::LEN` Q10.22 nodes (see `build.rs` for the indexing).
type Table = [u32; tables::LEN];

/// Whether this build links the table of `kernel` (cargo features `kernel-thesis`,
/// `kernel-gaussian`; both by default). A policy with a kernel left out does not validate.
pub const fn kernel_available(kernel: Kernel) -> bool {
    match kernel {
        Kernel::Thesis => cfg!(feature = "kernel-thesis"),
        Kernel::Gaussian => cfg!(feature = "kernel-gaussian"),
    }
}

/// The leading zeros `c` of `t | 1` (so c ≤ 31) and `t << c` (its top bit at 31; 0 for t = 0).
#[inline(always)]
fn normalise(t: u32) -> (u32, u32) {
    #[cfg(not(any(armv6m, armv8m_base)))]
    {
        let c = (t | 1).leading_zeros();
        (c, t.wrapping_shl(c))
    }
    #[cfg(any(armv6m, armv8m_base))]
    {
        normalise_v6m(t)
    }
}

/// [`normalise`] without CLZ (ARMv6-M; tested against it on the host): shift by 16 if the
/// top half is empty, by 8 if the top byte still is, then by the byte table's count. Masks,
/// not branches; `CLZ8[0]` is 7 so that t = 0 gives c = 31 like `(0 | 1).leading_zeros()`.
#[inline(always)]
#[cfg_attr(not(any(armv6m, armv8m_base)), allow(dead_code))]
fn normalise_v6m(t: u32) -> (u32, u32) {
    let m = ((t >> 16).wrapping_sub(1) >> 31) << 4; // 16 when t < 2^16
    let x = t << m;
    let n = ((x >> 24).wrapping_sub(1) >> 31) << 3; // 8 when the top byte is empty
    let x = x << n;
    // The table's counts are at most 7: the mask only tells the compiler (no shift mask, and
    // c ≤ 31 needs none either).
    let z = u32::from(tables::CLZ8.get((x >> 24) as usize).copied().unwrap_or(0)) & 7;
    (m.wrapping_add(n).wrapping_add(z), x << z)
}

/// Interpolate a kernel table at `t`, the raw sum of two squared distances (Q8.24 each, so
/// t < 2^32, i.e. 256 kernel units). Returns the kernel in Q10.22 (at most 2^22).
///
/// With `(c, u) = normalise(t)` the segment starts at entry `c · 32 + 64 - (u >> 26)` and
/// ends at the entry before (the table runs from large t to small); the 14 bits of `u` below
/// the index are the position in the segment: `a + ⌊(b - a) · f / 2^14⌋`. Every index is in
/// range for every t (the compiler sees it: no bounds check), and the instruction count is
/// the same for every t.
#[inline(always)]
pub(crate) fn kernel_lookup(table: &Table, t: u32) -> u32 {
    let (c, u) = normalise(t);
    // The pair starts at e - 1 = c · 32 + 63 - (u >> 26). Cortex-M3: as written (a shifted-
    // register add and subtract). Cortex-M0: 63 - (u >> 26) = !u >> 26 (six bits), so no
    // negation and no offset, and the pair is two loads from one address (the same
    // entries; tested).
    #[cfg(not(any(armv6m, armv8m_base)))]
    let e1 = (((c & 31) as usize) << 5)
        .wrapping_add(63)
        .wrapping_sub((u >> 26) as usize);
    #[cfg(any(armv6m, armv8m_base))]
    let e1 = (((c & 31) as usize) << 5).wrapping_add((!u >> 26) as usize);
    let (b, a) = match table.get(e1..e1.wrapping_add(2)) {
        Some(&[b, a]) => (b as i32, a as i32),
        _ => (0, 0),
    };
    // The 14 bits below the index (on Cortex-M0 by shifts: no mask constant to load).
    #[cfg(not(any(armv6m, armv8m_base)))]
    let f = ((u >> 12) & 0x3FFF) as i32;
    #[cfg(any(armv6m, armv8m_base))]
    let f = ((u << 6) >> 18) as i32;
    // |b - a| < 2^16 (tested), so the product fits an i32.
    a.wrapping_add(b.wrapping_sub(a).wrapping_mul(f) >> 14) as u32
}

/// The thesis kernel's largest error against f64 at any raw t (tested).
#[cfg_attr(not(feature = "host"), allow(dead_code))]
pub(crate) const THESIS_KERNEL_ERROR: f64 = 2.5e-5;
/// The Gaussian's largest error against f64 at any raw t (tested).
#[cfg_attr(not(feature = "host"), allow(dead_code))]
pub(crate) const GAUSSIAN_KERNEL_ERROR: f64 = 5e-6;

/// log2(e) / 2 in Q0.32: `t · C >> 32` is `t · log2(e) / 2` in the format of t.
const HALF_LOG2E_Q32: u32 = 3_098_164_010;

/// The Gaussian `exp(-t/2)` at the raw sum t (Q8.24, t < 2^32), Q10.22: as `2^-y` with
/// `y = t · log2(e)/2`, an integer part n (a shift) and a fraction f whose `2^-f` is
/// interpolated in `EXP2` (128 segments, 516 bytes). Error ≤ 5e-6 (tested); fixed
/// instruction count.
#[inline(always)]
#[cfg_attr(not(feature = "kernel-gaussian"), allow(dead_code))]
pub(crate) fn gaussian_q22(t: u32) -> u32 {
    let y = (mul_u32(t, HALF_LOG2E_Q32) >> 32) as u32; // Q8.24, below 185 · 2^24
    let n = y >> 24;
    let i = ((y >> 17) & 127) as usize;
    let (a, b) = match tables::EXP2.get(i..i.wrapping_add(2)) {
        Some(&[a, b]) => (a as i32, b as i32),
        _ => (0, 0),
    };
    let f = ((y >> 3) & 0x3FFF) as i32;
    // |b - a| < 2^15, so the product fits an i32.
    let v = a.wrapping_add(b.wrapping_sub(a).wrapping_mul(f) >> 14) as u32;
    // Shifts of 32 or more give 0, by a mask (the difference opaque on ARMv6-M: seen
    // through, "n < 32" becomes a compare and a branch).
    let below = n.wrapping_sub(32);
    #[cfg(any(armv6m, armv8m_base))]
    let below = core::hint::black_box(below);
    let keep = (below as i32 >> 31) as u32;
    (v >> (n & 31)) & keep
}

/// The thesis kernel at the raw sum t, Q10.22.
#[inline(always)]
#[cfg_attr(not(feature = "kernel-thesis"), allow(dead_code))]
pub(crate) fn thesis_q22(t: u32) -> u32 {
    kernel_lookup(&tables::THESIS, t)
}

/// `kernel` at the raw sum t, Q10.22 (0 for a kernel left out of the build: its policies do
/// not validate, so no decision gets here).
#[inline(always)]
pub(crate) fn kernel_q22(kernel: Kernel, t: u32) -> u32 {
    match kernel {
        #[cfg(feature = "kernel-thesis")]
        Kernel::Thesis => thesis_q22(t),
        #[cfg(feature = "kernel-gaussian")]
        Kernel::Gaussian => gaussian_q22(t),
        #[allow(unreachable_patterns)]
        _ => 0,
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
        // Both parts lie in [0, 2^31): their u32 sum does not wrap. Q10.22 << 8 = Q2.30.
        let t = (s.to_bits() as u32).wrapping_add(a.to_bits() as u32);
        I2F30::from_bits((kernel_q22(kernel, t) << 8) as i32)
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
            Kernel::Thesis => rbf_diff_with(thesis_q22, w, state, left, right),
            #[cfg(feature = "kernel-gaussian")]
            Kernel::Gaussian => rbf_diff_with(gaussian_q22, w, state, left, right),
            #[allow(unreachable_patterns)]
            _ => 0,
        }
    }

    #[inline(always)]
    fn rbf_sum(kernel: Kernel, w: &[i32], state: &[I8F24], action: &[I8F24]) -> i64 {
        match kernel {
            #[cfg(feature = "kernel-thesis")]
            Kernel::Thesis => rbf_sum_with(thesis_q22, w, state, action),
            #[cfg(feature = "kernel-gaussian")]
            Kernel::Gaussian => rbf_sum_with(gaussian_q22, w, state, action),
            #[allow(unreachable_patterns)]
            _ => 0,
        }
    }
}

/// [`Fixed`]'s `rbf_diff` with the kernel evaluator `kernel` (Q10.22 of a raw sum).
#[inline(always)]
fn rbf_diff_with(
    kernel: impl Fn(u32) -> u32,
    w: &[i32],
    state: &[I8F24],
    left: &[I8F24],
    right: &[I8F24],
) -> i64 {
    // Σ w · (k_left - k_right) << 8, the difference of the two rbf_sum values (w_0
    // cancels), exact; the kernels differ by at most 2^22.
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
        acc << 8
    }
    #[cfg(any(armv6m, armv8m_base))]
    {
        // ARMv6-M: the row's kernel differences into a small buffer, then Σ w·d by halves
        // (mac_halves).
        let mut hi = 0i64;
        let mut lo = 0u64;
        // Eight cells at a time through a small buffer, cleared once (every chunk writes the
        // entries it reads).
        let mut ds = [0i32; 8];
        if let (true, Some(lc), Some(rc)) = (na <= 8, left.get(..na), right.get(..na)) {
            // Up to eight action cells (the thesis grids): one chunk a row, no chunk loop.
            // (The body is the chunk loop's below, written out twice on purpose: as a shared
            // closure it costs 10 % more instructions on the Cortex-M0.)
            for s in state {
                let Some(row) = w.get(start..start.wrapping_add(na)) else {
                    break;
                };
                start = start.wrapping_add(na);
                let s = s.to_bits() as u32;
                for ((d, l), r) in ds.iter_mut().zip(lc).zip(rc) {
                    let kl = kernel(s.wrapping_add(l.to_bits() as u32));
                    let kr = kernel(s.wrapping_add(r.to_bits() as u32));
                    *d = kl.wrapping_sub(kr) as i32;
                }
                for (d, wi) in ds.iter().zip(row) {
                    mac_halves(&mut hi, &mut lo, *wi, *d);
                }
            }
            return (hi << 16).wrapping_add(lo as i64) << 8;
        }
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
                    mac_halves(&mut hi, &mut lo, *wi, *d);
                }
            }
        }
        (hi << 16).wrapping_add(lo as i64) << 8
    }
}

/// `w·d` added to the split sum `hi · 2^16 + lo` without a long multiply (ARMv6-M): with
/// w = wh 2^16 + wl and d = dh 2^16 + dl (wh, dh signed), w·d = (wh·d + wl·dh) 2^16 + wl·dl.
/// For weights (|w| ≤ 2^23) and kernel values or their differences (|d| ≤ 2^22) the first
/// part is below 2^30 in magnitude (an i64 sum), the second below 2^32 (a u64 sum).
#[cfg(any(armv6m, armv8m_base))]
#[inline(always)]
fn mac_halves(hi: &mut i64, lo: &mut u64, w: i32, d: i32) {
    let (dh, dl) = (d >> 16, (d as u32) & 0xFFFF);
    let (wh, wl) = (w >> 16, (w as u32) & 0xFFFF);
    let x = wh
        .wrapping_mul(d)
        .wrapping_add((wl as i32).wrapping_mul(dh));
    *hi = hi.wrapping_add(i64::from(x));
    *lo = lo.wrapping_add(u64::from(wl.wrapping_mul(dl)));
}

/// [`Fixed`]'s `rbf_sum` with the kernel evaluator `kernel` (Q10.22 of a raw sum).
#[inline(always)]
fn rbf_sum_with(kernel: impl Fn(u32) -> u32, w: &[i32], state: &[I8F24], action: &[I8F24]) -> i64 {
    // The generic definition's value, Σ w · (k << 8) + w_0 · 2^30, computed as
    // (Σ w · k + w_0 · 2^22) << 8 with the Q10.22 kernel k: exact (|Σ| < 2^54).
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
        let mut acc = i64::from(*w0) << 22;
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
        acc << 8
    }
    #[cfg(any(armv6m, armv8m_base))]
    {
        // ARMv6-M (no long multiply): per state cell, first the row's kernels into a
        // buffer (few live registers), then Σ w·k by halves (mac_halves).
        let mut hi = 0i64;
        let mut lo = 0u64;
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
                    // k ≤ 2^22: as an i32 its halves are the unsigned ones.
                    mac_halves(&mut hi, &mut lo, *wi, *k as i32);
                }
            }
        }
        ((i64::from(*w0) << 22).wrapping_add(hi << 16)).wrapping_add(lo as i64) << 8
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

    /// The kernels agree with f64 over a dense grid of t ∈ [0, 256) with the stated bounds:
    /// thesis kernel |err| ≤ 2.5e-5 (the chord of 32 segments per octave; the Q10.22 nodes and
    /// floor add ≤ 3.6e-7), Gaussian ≤ 5e-6 (the chord of 2^-f over 128 segments, 3.7e-6,
    /// and the Q10.22 floor).
    #[test]
    fn kernel_tables_match_f64() {
        for (k, bound) in [
            (Kernel::Thesis, THESIS_KERNEL_ERROR),
            (Kernel::Gaussian, GAUSSIAN_KERNEL_ERROR),
        ] {
            let mut worst = 0.0f64;
            let mut raw = 0u32;
            loop {
                let t = f64::from(raw) / f64::from(1u32 << 24);
                let fx = f64::from(kernel_q22(k, raw)) / f64::from(1u32 << 22);
                worst = worst.max((fx - kernel_f64(k, t)).abs());
                if raw == u32::MAX {
                    break;
                }
                // Every small value, then ~20k points per octave, and the last one.
                raw = raw.saturating_add(1 + raw / 20_000);
            }
            println!("{k:?}: worst error {worst:e}");
            assert!(worst <= bound, "{k:?}: worst error {worst:e} > {bound:e}");
        }
    }

    /// The Gaussian's shift and mask: exactly 0 once 2^-y underflows, and continuous across
    /// every integer y (the segment ends meet).
    #[test]
    fn gaussian_power_of_two_is_continuous() {
        assert_eq!(gaussian_q22(0), 1 << 22);
        assert_eq!(gaussian_q22(u32::MAX), 0);
        for n in 1..40u64 {
            // t where y = t·log2(e)/2 crosses n (Q8.24): just below and at the crossing.
            let t = ((n << 24) << 32).div_ceil(u64::from(HALF_LOG2E_Q32));
            if t > u64::from(u32::MAX) {
                break;
            }
            let (below, at) = (gaussian_q22(t as u32 - 1), gaussian_q22(t as u32));
            assert!(below >= at && below - at <= 2, "n {n}: {below} then {at}");
        }
    }

    /// The Cortex-M0 arithmetic (16-bit halves, the bit scan without CLZ) equals the wide
    /// arithmetic, on edge values and a pseudo-random sweep; the kernel tables only ever
    /// decrease with t (increase along the table), by less than 2^16 per segment (so the interpolation's product fits an i32).
    #[test]
    fn cortex_m0_arithmetic_is_exact() {
        let edges = [
            0u32,
            1,
            2,
            0xFF,
            0x100,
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
            assert_eq!(abs_v6m(ia), ia.unsigned_abs());
            for t in [a, a >> (b & 31)] {
                let c = (t | 1).leading_zeros();
                assert_eq!(normalise_v6m(t), (c, t << c), "t = {t}");
                // The two forms of the table index (Cortex-M3 and M0) agree.
                let u = t << c;
                assert_eq!(c * 32 + 63 - (u >> 26), c * 32 + (!u >> 26), "t = {t}");
            }
        }
        for &a in &edges {
            assert_eq!(abs_v6m(a as i32), (a as i32).unsigned_abs(), "a = {a}");
        }
        for hi in (0..=1u32 << 30)
            .step_by(997)
            .chain([0, (1 << 23) - 1, 1 << 23, 1 << 30])
        {
            let want = if hi >= 1 << 23 { u32::MAX } else { 0 };
            assert_eq!(over_mask_v6m(hi), want, "hi = {hi}");
        }
        let t = &tables::THESIS[..];
        assert!(t.windows(2).all(|w| w[0] <= w[1] && w[1] - w[0] < 1 << 16));
        assert_eq!(t[t.len() - 1], 1 << 22);
        let e = &tables::EXP2[..];
        assert!(e.windows(2).all(|w| w[1] <= w[0] && w[0] - w[1] < 1 << 15));
        assert_eq!((e[0], e[128]), (1 << 22, 1 << 21));
    }

    /// Between nodes the lookup is the chord: spot checks of the indexing at octave edges.
    #[test]
    fn kernel_lookup_hits_its_nodes() {
        let table = &tables::THESIS;
        // Entry c·32 + 64 - i: octave e = 31 - c, top 6 bits i.
        let at = |c: usize, i: usize| table[c * 32 + 64 - i];
        assert_eq!(kernel_lookup(table, 0), table[1056]);
        assert_eq!(kernel_lookup(table, 1), at(31, 32));
        assert_eq!(kernel_lookup(table, 63), at(26, 63));
        assert_eq!(kernel_lookup(table, 64), at(25, 32));
        assert_eq!(kernel_lookup(table, 1 << 31), at(0, 32));
        // Halfway along the last segment of octave 6 (nodes 2 LSB apart).
        let (a, b) = (at(25, 63) as i32, at(24, 32) as i32);
        assert_eq!(
            kernel_lookup(table, 127) as i32,
            a + (((b - a) * (1 << 13)) >> 14)
        );
    }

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
