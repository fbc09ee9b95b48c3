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
//! | kernel value | Q2.30 in `u32` | [0, 1] | 9.3e-10 | the thesis kernel's nodes keep 25 fraction bits, within 1.6e-8 of its definition: a V search's deepest children differ by 1e-8 (Q10.22 nodes put 0.5 % of a bicycle's closed-loop decisions more than a code from f64's; a Q0.16 kernel lost 0.8 % of a pendulum's); the Gaussian's 22 bits shifted up |
//! | feature value | `I2F30` | ±2 | 9.3e-10 | kernels lie in (0, 1]; polynomial terms are kept below 2 by their limit |
//! | weight | `i32` with a blob-wide exponent | ±2^23 raw (the constant feature's ±2^28) | 2^-23 of the largest weight | keeps 23 significant bits whatever the weights' scale, and whatever the constant's |
//! | node value | `i64` | | | exact sum of up to 512 products (2^54 each, the constant's 2^58) |
//!
//! Every operation on the decision path is branch-free or has a fixed trip count, so a
//! decision costs the same instructions for every state.
use serde::{de::DeserializeOwned, Serialize};

use crate::kernel::Kernel;

pub(crate) mod branchless;
#[cfg(feature = "f32")]
pub mod f32;
mod fixed_point;
mod float;

#[cfg(all(feature = "f32", feature = "kernel-gaussian"))]
pub use self::f32::gaussian_f32;
#[cfg(all(feature = "f32", feature = "kernel-thesis"))]
pub use self::f32::thesis_f32;
#[cfg(feature = "f32")]
pub use self::f32::{
    coef_f32, coord_f32, reading_f32, step_f32, F32, GAUSSIAN_KERNEL_ERROR_F32,
    THESIS_KERNEL_ERROR_F32, T_MAX_F32,
};
pub(crate) use branchless::abs_masked;
pub use fixed_point::{input_from_f32, input_from_f64, Fixed};
pub use float::F64;

/// Largest squared distance (kernel units) the feature map distinguishes: just below 128.
pub const T_MAX: f64 = 128.0 - 1.0 / (1u64 << 24) as f64;

/// Largest coordinate magnitude (kernel units): state limits, centres and search points.
pub const COORD_MAX: f64 = 64.0;

/// Largest number of weights a policy may have (keeps the `i64` node value exact).
pub const MAX_WEIGHTS: usize = 512;

/// Largest weight magnitude, raw, after the exporter's scaling (2^23).
pub const WEIGHT_RAW_MAX: i32 = 1 << 23;

/// Largest raw magnitude of a weight of the constant feature (2^28). It multiplies 1, not a
/// feature, so no product of it needs bounding: the five more bits let the other weights keep
/// theirs when the constant is the largest weight (a value's offset, which no comparison of
/// the V search even sees).
pub const CONSTANT_WEIGHT_RAW_MAX: i32 = 1 << 28;

/// The raw bound of a weight: [`CONSTANT_WEIGHT_RAW_MAX`] for the constant feature's,
/// [`WEIGHT_RAW_MAX`] for the others'.
pub(crate) const fn weight_raw_max(constant: bool) -> i32 {
    if constant {
        CONSTANT_WEIGHT_RAW_MAX
    } else {
        WEIGHT_RAW_MAX
    }
}

/// The sealed supertrait of [`Arith`]: the crate's instances are the only ones (the
/// controller's error bounds are stated for them).
mod sealed {
    pub trait Sealed {}
    impl Sealed for super::F64 {}
    impl Sealed for super::Fixed {}
    #[cfg(feature = "f32")]
    impl Sealed for super::F32 {}
}

/// The numbers a policy is computed in. See the module docs for the formats.
pub trait Arith: sealed::Sealed {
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
    /// Whether a weight is within what the arithmetic computes exactly (finite; in fixed
    /// point [`WEIGHT_RAW_MAX`], or [`CONSTANT_WEIGHT_RAW_MAX`] for the constant feature's).
    fn weight_ok(w: Self::Weight, constant: bool) -> bool;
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
