//! The feature map φ(s, p) over the augmented state (state, search point).
//!
//! Coordinates: the state is projected to a few coordinates (the thesis: the first principal
//! component of the z-scored state, divided by n_pc), each search point to one coordinate
//! per action dimension (u / n_u); all are in *kernel units* (divided by σ² for the thesis
//! kernel, by σ for the Gaussian) so the kernels below need no parameters.
//!
//! Two families:
//! - [`Features::Rbf`]: a constant, then a regular grid of radial basis functions over all
//!   axes (state axes first, then action axes; the last axis varies fastest). Thesis kernel
//!   exp(-‖x - c‖ / 2σ²) (distance *not* squared) or the Gaussian exp(-‖x - c‖² / 2σ²).
//! - [`Features::Poly`]: monomials of the axes (the double integrator's 12 terms).
use heapless::Vec;
use serde::{Deserialize, Serialize};

use crate::kernel::Kernel;
use crate::num::Arith;

/// Most axes (state coordinates + action dimensions) a feature map may have.
pub const MAX_AXES: usize = 6;
/// Most RBF centres along one axis.
pub const MAX_CENTRES: usize = 8;
/// Most cells of the state part (or of the action part) of an RBF grid.
pub const MAX_CELLS: usize = 64;
/// Most monomials of a polynomial feature map.
pub const MAX_TERMS: usize = 32;

/// The feature family and its parameters (centres in kernel units).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
// One map per policy, loaded once: the variants' size difference costs nothing.
#[allow(clippy::large_enum_variant)]
#[serde(bound = "")]
pub enum Features<A: Arith> {
    /// A constant plus an RBF grid over every axis.
    Rbf {
        /// The kernel.
        kernel: Kernel,
        /// Centres per axis: the state axes, then the action axes.
        centres: Vec<Vec<A::Coord, MAX_CENTRES>, MAX_AXES>,
    },
    /// Monomials: each term lists the exponent of every axis (all zero = the constant).
    Poly {
        /// Exponents per term, one per axis (state axes, then action axes).
        terms: Vec<Vec<u8, MAX_AXES>, MAX_TERMS>,
    },
}

impl<A: Arith> Features<A> {
    /// Number of features (per weight block).
    pub fn len(&self) -> usize {
        match self {
            // At most 8^6 cells (MAX_CENTRES^MAX_AXES): the product cannot wrap.
            Features::Rbf { centres, .. } => cells(centres).wrapping_add(1),
            Features::Poly { terms } => terms.len(),
        }
    }
    /// The cargo feature of bas-embedded that links this map's kernel table (or the
    /// polynomials): what a firmware for it must enable.
    pub fn cargo_feature(&self) -> &'static str {
        match self {
            Features::Rbf {
                kernel: Kernel::Thesis,
                ..
            } => "kernel-thesis",
            Features::Rbf { .. } => "kernel-gaussian",
            Features::Poly { .. } => "poly",
        }
    }
    /// Whether the map has no features (never true of a valid policy).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// The index of the constant feature within a weight block, if the map has one (an RBF
    /// map's first; a polynomial's term with every exponent zero, in a build with them).
    pub(crate) fn constant_index(&self) -> Option<usize> {
        match self {
            Features::Rbf { .. } => Some(0),
            Features::Poly { terms } if cfg!(feature = "poly") => {
                terms.iter().position(|t| t.iter().all(|&e| e == 0))
            }
            Features::Poly { .. } => None,
        }
    }
}

/// Number of cells of the grid over `axes` (product of centre counts).
pub(crate) fn cells<C>(axes: &[Vec<C, MAX_CENTRES>]) -> usize {
    // At most 8^6 (MAX_CENTRES^MAX_AXES): the product cannot wrap (a saturating multiply
    // would cost a 64-bit product per node on Cortex-M0).
    axes.iter().fold(1usize, |acc, c| acc.wrapping_mul(c.len()))
}

/// Squared-distance sums of every cell of the grid over `coords`, last axis fastest.
///
/// Cell (c_0, c_1, …) gets `add_sq(…add_sq(add_sq(0, d_0), d_1)…)` with
/// `d_a = sq_dist(coords[a], centres[a][c_a])`. Writes `out` from the start and returns the
/// number of cells (0 if they would not fit `out` or [`MAX_CELLS`]; a valid policy never
/// needs more). Fixed trip
/// counts set by the blob, no data-dependent branches, no allocation.
#[inline(always)]
pub(crate) fn grid_sums<A: Arith>(
    coords: &[A::Coord],
    centres: &[Vec<A::Coord, MAX_CENTRES>],
    out: &mut [A::Sq],
) -> usize {
    let mut axes = coords.iter().zip(centres);
    // The first axis: add_sq(0, d) = d, so its distances are the sums.
    let Some((x, cs)) = axes.next() else {
        return match out.first_mut() {
            Some(first) => {
                *first = A::sq_zero();
                1
            }
            None => 0,
        };
    };
    let mut len = cs.len();
    if len == 0 || len > out.len().min(MAX_CELLS) {
        return 0;
    }
    for (slot, c) in out.iter_mut().zip(cs) {
        *slot = A::sq_dist(*x, *c);
    }
    for (x, cs) in axes {
        let mut d = [A::sq_zero(); MAX_CENTRES];
        for (slot, c) in d.iter_mut().zip(cs) {
            *slot = A::sq_dist(*x, *c);
        }
        let n = cs.len();
        // len ≤ 64 and n ≤ 8: the product cannot wrap.
        if n == 0 || len.wrapping_mul(n) > out.len().min(MAX_CELLS) {
            return 0;
        }
        let d = d.get(..n).unwrap_or(&[]);
        // Replace every partial sum by its n extensions along this axis, in place from the end
        // (cell i's extensions land at i·n.., at or after every partial sum not yet read).
        for i in (0..len).rev() {
            let base = out.get(i).copied().unwrap_or_else(A::sq_zero);
            let at = i.wrapping_mul(n);
            if let Some(dst) = out.get_mut(at..at.wrapping_add(n)) {
                for (slot, t) in dst.iter_mut().zip(d) {
                    *slot = A::add_sq(base, *t);
                }
            }
        }
        len = len.wrapping_mul(n);
    }
    len
}
