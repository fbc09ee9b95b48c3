//! The policy: how the state becomes coordinates, the feature map, the weights, and how the
//! search reads them.
use heapless::Vec;
use serde::{Deserialize, Serialize};

use crate::action::ActionSpace;
use crate::error::Error;
use crate::features::{cells, grid_sums, Features, MAX_AXES, MAX_CELLS, MAX_CENTRES};
use crate::kernel::Kernel;
use crate::num::{Arith, MAX_WEIGHTS};

/// Most comparisons (⌈log2 levels⌉ summed over the dimensions) of an action space an
/// exhaustive search may enumerate: at most 2^16 joint actions.
pub const EXHAUSTIVE_MAX_COMPARISONS: u32 = 16;

/// How values steer the search (thesis chapter 5, appendix A, and the baselines).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[non_exhaustive]
pub enum Search {
    /// V-value formulation: compare V(s, p - Δ) with V(s, p + Δ) (one weight block).
    BinaryV,
    /// Q-value formulation: compare Q((s, p), decrease) with Q((s, p), increase) (two blocks).
    BinaryQ,
    /// The exhaustive baseline: Q(s, a) over every leaf, the largest wins (one block).
    Exhaustive,
    /// An ordinary discrete-action controller (the coarse baseline): `count` actions equally
    /// spaced over dimension 0's range (both ends included), one weight block of state-only
    /// features per action; the largest Q wins (ties go to the later action).
    Discrete {
        /// Number of actions, 2 to 16.
        count: u8,
    },
}

impl Search {
    /// Weight blocks this search reads.
    pub fn blocks(self) -> usize {
        match self {
            Search::BinaryQ => 2,
            Search::Discrete { count } => usize::from(count),
            _ => 1,
        }
    }
}

/// One state coordinate: `clamp(row · s + offset, ±limit)`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(bound = "")]
pub struct StateAxis<A: Arith, const S: usize> {
    /// Coefficient per state variable.
    pub row: Vec<A::Coef, S>,
    /// Constant term.
    pub offset: A::Coord,
    /// Saturation limit (readings far outside the trained range saturate here).
    pub limit: A::Coord,
}

/// One action coordinate: `origin + h · step` for a search point of h half-codes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(bound = "")]
pub struct ActionAxis<A: Arith> {
    /// Coordinate of half-code 0 (code 0).
    pub origin: A::Coord,
    /// Coordinate change per half-code.
    pub step: A::Step,
}

/// A complete controller: S state variables, D action dimensions, F weights at most.
///
/// The same type serves the trainer (`Policy<F64, ..>`) and the microcontroller
/// (`Policy<Fixed, ..>`, loaded from a blob by [`Policy::from_blob`](crate::blob)). Its
/// fields are read through accessors and a policy is built from [`PolicyParts`], checked
/// ([`from_parts`](Self::from_parts)), so that every `Policy` is a valid one; a blob decides
/// through a [`Controller`](crate::Controller).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(bound = "")]
pub struct Policy<A: Arith, const S: usize, const D: usize, const F: usize> {
    /// The action space, in search order.
    pub(crate) action: ActionSpace<D>,
    /// How the values steer the search.
    pub(crate) search: Search,
    /// Number of state variables a decision reads.
    pub(crate) state_len: u8,
    /// State coordinates.
    pub(crate) state_axes: Vec<StateAxis<A, S>, MAX_AXES>,
    /// One coordinate per action dimension.
    pub(crate) action_axes: Vec<ActionAxis<A>, D>,
    /// The feature map.
    pub(crate) features: Features<A>,
    /// Weights: `search.blocks()` blocks of `features.len()`.
    pub(crate) weights: Vec<A::Weight, F>,
    /// Weights are `raw · 2^-weight_exp` (fixed point; 0 in f64). Informative only: the
    /// search compares values and never needs the scale.
    pub(crate) weight_exp: i8,
}

/// What a decision computes once from the state, before walking the tree.
///
/// The cell buffers hold F entries: a grid's state (or action) cells never outnumber the
/// weights, so a policy sized for its blob keeps its stack small.
pub(crate) struct StateTerms<A: Arith, const F: usize> {
    /// The state coordinates.
    pub(crate) coords: [A::Coord; MAX_AXES],
    /// How many coordinates.
    pub(crate) n_coords: usize,
    /// RBF features: the squared-distance sum of every cell of the state grid.
    pub(crate) sums: [A::Sq; F],
    /// How many state cells (0 for polynomial features).
    pub(crate) n_sums: usize,
    /// Scratch for the action cells' sums of one node (kept here so that a node does not
    /// clear a fresh buffer).
    pub(crate) scratch: [A::Sq; F],
}

impl<A: Arith, const F: usize> StateTerms<A, F> {
    /// Nothing computed yet (what `fill_state_terms` fills).
    #[inline(always)]
    pub(crate) fn new() -> Self {
        StateTerms {
            coords: [A::Coord::default(); MAX_AXES],
            n_coords: 0,
            sums: [A::sq_zero(); F],
            n_sums: 0,
            scratch: [A::sq_zero(); F],
        }
    }
    /// The state coordinates in use.
    #[inline(always)]
    #[cfg_attr(not(feature = "poly"), allow(dead_code))]
    pub(crate) fn coords(&self) -> &[A::Coord] {
        self.coords.get(..self.n_coords).unwrap_or(&[])
    }

    /// The state cells' squared-distance sums.
    #[cfg(test)]
    pub(crate) fn sums(&self) -> &[A::Sq] {
        self.sums.get(..self.n_sums).unwrap_or(&[])
    }
}

/// The parts of a policy, to build one with [`Policy::from_parts`] (which checks that they
/// agree: a `Policy` is always a valid one).
///
/// ```
/// use bas_embedded::{AnyPolicyF64, PolicyParts};
/// # fn parts() -> PolicyParts<bas_embedded::F64, 8, 4, 512> { unimplemented!() }
/// # fn demo() -> Result<(), bas_embedded::Error> {
/// let policy = AnyPolicyF64::from_parts(parts())?;
/// let mut again = policy.into_parts();
/// again.weights.clear();
/// assert!(AnyPolicyF64::from_parts(again).is_err(), "the weights no longer fit the features");
/// # Ok(()) }
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct PolicyParts<A: Arith, const S: usize, const D: usize, const F: usize> {
    /// The action space, in search order.
    pub action: ActionSpace<D>,
    /// How the values steer the search.
    pub search: Search,
    /// Number of state variables a decision reads.
    pub state_len: u8,
    /// State coordinates.
    pub state_axes: Vec<StateAxis<A, S>, MAX_AXES>,
    /// One coordinate per action dimension.
    pub action_axes: Vec<ActionAxis<A>, D>,
    /// The feature map.
    pub features: Features<A>,
    /// Weights: `search.blocks()` blocks of `features.len()`.
    pub weights: Vec<A::Weight, F>,
    /// Weights are `raw · 2^-weight_exp` (fixed point; 0 in f64).
    pub weight_exp: i8,
}

impl<A: Arith, const S: usize, const D: usize, const F: usize> Policy<A, S, D, F> {
    /// A policy with nothing in it, to be filled in place (by `load_blob` in fixed point,
    /// `to_f32_into` in f32); it does not validate as it is.
    pub const EMPTY: Self = Policy {
        action: ActionSpace {
            dims: Vec::new(),
            schedule: crate::action::Schedule::Sequential,
        },
        search: Search::BinaryV,
        state_len: 0,
        state_axes: Vec::new(),
        action_axes: Vec::new(),
        features: Features::Rbf {
            kernel: crate::kernel::Kernel::Thesis,
            centres: Vec::new(),
        },
        weights: Vec::new(),
        weight_exp: 0,
    };

    const CAPACITY_OK: () = assert!(F <= MAX_WEIGHTS && D >= 1 && S >= 1);

    /// A policy from its parts, if they agree ([`validate`](Self::validate)).
    pub fn from_parts(parts: PolicyParts<A, S, D, F>) -> Result<Self, Error> {
        let p = Policy {
            action: parts.action,
            search: parts.search,
            state_len: parts.state_len,
            state_axes: parts.state_axes,
            action_axes: parts.action_axes,
            features: parts.features,
            weights: parts.weights,
            weight_exp: parts.weight_exp,
        };
        p.validate()?;
        Ok(p)
    }

    /// The policy's parts (to change some and build a policy again).
    pub fn into_parts(self) -> PolicyParts<A, S, D, F> {
        PolicyParts {
            action: self.action,
            search: self.search,
            state_len: self.state_len,
            state_axes: self.state_axes,
            action_axes: self.action_axes,
            features: self.features,
            weights: self.weights,
            weight_exp: self.weight_exp,
        }
    }

    /// The action space, in search order.
    pub fn action(&self) -> &ActionSpace<D> {
        &self.action
    }

    /// How the values steer the search.
    pub fn search(&self) -> Search {
        self.search
    }

    /// Number of state variables a decision reads.
    pub fn state_len(&self) -> u8 {
        self.state_len
    }

    /// State coordinates.
    pub fn state_axes(&self) -> &[StateAxis<A, S>] {
        &self.state_axes
    }

    /// One coordinate per action dimension.
    pub fn action_axes(&self) -> &[ActionAxis<A>] {
        &self.action_axes
    }

    /// The feature map.
    pub fn features(&self) -> &Features<A> {
        &self.features
    }

    /// Weights: `search.blocks()` blocks of `features.len()` (raw in fixed point).
    pub fn weights(&self) -> &[A::Weight] {
        &self.weights
    }

    /// Weights are `raw · 2^-weight_exp` (fixed point; 0 in f64). Informative only: the
    /// search compares values and never needs the scale.
    pub fn weight_exp(&self) -> i8 {
        self.weight_exp
    }

    /// Number of features per weight block.
    pub fn feature_len(&self) -> usize {
        self.features.len()
    }

    /// Whether weight `i` (of any block) is the constant feature's (host tools: the firmware's
    /// `validate` counts instead of dividing).
    #[cfg_attr(not(feature = "host"), allow(dead_code))]
    pub(crate) fn is_constant_weight(&self, i: usize) -> bool {
        let n = self.feature_len();
        i.checked_rem(n)
            .is_some_and(|j| self.features.constant_index() == Some(j))
    }

    /// Physical value of `code` in action dimension `dim` for a computed spacing (NaN for
    /// listed values, which only the blob holds: [`Controller::action_value`](crate::Controller::action_value)).
    /// For [`Search::Discrete`] the code is the action's index.
    pub(crate) fn action_value(&self, dim: usize, code: u16) -> f64 {
        let Some(d) = self.action.dims.get(dim) else {
            return f64::NAN;
        };
        match self.search {
            // The coarse baseline's `count` actions span the dimension's range.
            Search::Discrete { count } => crate::action::point_value(
                f64::from(d.min),
                f64::from(d.max),
                u16::from(count.saturating_sub(1)),
                u32::from(code).wrapping_mul(2),
            ),
            _ => d.value(code).unwrap_or(f64::NAN),
        }
    }

    /// Check the policy's parts agree with each other and with the capacities.
    pub fn validate(&self) -> Result<(), Error> {
        let () = Self::CAPACITY_OK;
        let dims = self.action.dims.len();
        if dims == 0 {
            return Err(Error::Invalid("action.dims: none"));
        }
        for d in self.action.dims.iter() {
            if d.levels < crate::action::MIN_LEVELS || d.levels > crate::action::MAX_LEVELS {
                return Err(Error::Invalid("action.dims.levels: not in 2..=65536"));
            }
            // In integer operations (a float compare links a library routine on Cortex-M):
            // total order, and -0 vs +0 is no range either.
            if !d.min.is_finite()
                || !d.max.is_finite()
                || d.min.total_cmp(&d.max) != core::cmp::Ordering::Less
                || (d.min.to_bits() | d.max.to_bits()) << 1 == 0
            {
                return Err(Error::Invalid(
                    "action.dims: min must be below max, both finite",
                ));
            }
        }
        if self.action_axes.len() != dims {
            return Err(Error::Invalid("action_axes: one per action dimension"));
        }
        if usize::from(self.state_len) > S || self.state_len == 0 {
            return Err(Error::Invalid("state_len: zero or above capacity"));
        }
        if self.state_axes.is_empty() {
            return Err(Error::Invalid("state_axes: none"));
        }
        if self
            .state_axes
            .iter()
            .any(|a| a.row.len() != usize::from(self.state_len))
        {
            return Err(Error::Invalid(
                "state_axes.row: length differs from state_len",
            ));
        }
        // Coordinates within ±64, so that a difference of two is exact in 32 bits.
        if self.state_axes.iter().any(|a| !A::coord_ok(a.limit)) {
            return Err(Error::Invalid("state_axes.limit: beyond 64"));
        }
        for (axis, dim) in self.action_axes.iter().zip(&self.action.dims) {
            let top = u32::from(dim.max_code()).wrapping_mul(2);
            if !A::coord_ok(axis.origin) || !A::coord_ok(A::point(axis.origin, axis.step, top)) {
                return Err(Error::Invalid("action_axes: search points beyond ±64"));
            }
        }
        let action_feature_axes = match self.search {
            Search::Discrete { count } => {
                // (Its `count` actions span the range evenly whatever the dimension's
                // spacing: the trainer writes an even one.)
                if dims != 1 || !(2..=16).contains(&count) {
                    return Err(Error::Invalid(
                        "search.discrete: one action dimension and 2 to 16 actions",
                    ));
                }
                0
            }
            _ => dims,
        };
        let axes = self.state_axes.len().saturating_add(action_feature_axes);
        match &self.features {
            Features::Rbf { centres, kernel } => {
                if !crate::kernel::kernel_available(*kernel) {
                    return Err(Error::Invalid(
                        "features.kernel: this build leaves the kernel's table out \
                         (bas-embedded features kernel-thesis, kernel-gaussian)",
                    ));
                }
                if centres.len() != axes {
                    return Err(Error::Invalid("features.centres: one list per axis"));
                }
                if centres.iter().any(|c| c.is_empty()) {
                    return Err(Error::Invalid("features.centres: an axis has no centre"));
                }
                if centres.iter().flatten().any(|c| !A::coord_ok(*c)) {
                    return Err(Error::Invalid("features.centres: beyond ±64"));
                }
                let (state, action) = centres.split_at(self.state_axes.len());
                if cells(state) > MAX_CELLS || cells(action) > MAX_CELLS {
                    return Err(Error::Capacity {
                        what: "grid cells",
                        needed: cells(state).max(cells(action)),
                        capacity: MAX_CELLS,
                    });
                }
            }
            Features::Poly { terms } => {
                if !cfg!(feature = "poly") {
                    return Err(Error::Invalid(
                        "features.poly: this build leaves polynomial features out \
                         (bas-embedded feature poly)",
                    ));
                }
                if terms.is_empty() || terms.iter().any(|t| t.len() != axes) {
                    return Err(Error::Invalid("features.terms: one exponent per axis"));
                }
                if terms.iter().flatten().any(|&e| e > 4) {
                    return Err(Error::Invalid("features.terms: exponent above 4"));
                }
            }
        }
        // The exhaustive search enumerates every joint action: bound it (at most 2^16
        // evaluations, as the product of the levels is at most 2^(Σ ⌈log2 levels⌉)), so no
        // blob can make a decision that never returns.
        let comparisons = self.action.comparisons();
        if self.search == Search::Exhaustive && comparisons > EXHAUSTIVE_MAX_COMPARISONS {
            return Err(Error::Capacity {
                what: "comparisons (⌈log2 levels⌉ summed) of an exhaustively searched action space",
                needed: comparisons as usize,
                capacity: EXHAUSTIVE_MAX_COMPARISONS as usize,
            });
        }
        // At most 64 · 64 + 1 features (checked above) times 16 blocks: no overflow, and no
        // 64-bit multiply routine on a Cortex-M0.
        let want = self.feature_len().wrapping_mul(self.search.blocks());
        if self.weights.len() != want {
            return Err(Error::Invalid(
                "weights: count differs from features × blocks",
            ));
        }
        // The weights' bounds, which the products of the general search and of the factor
        // path need (a firmware that decides by node tables alone reads no weight; its blob
        // was checked on the host when the firmware was built). Each block's features in
        // turn: a counter, not `i % n` (no division routine on a Cortex-M0).
        if cfg!(any(feature = "general-search", feature = "factor-tables")) {
            let (n, constant) = (self.feature_len(), self.features.constant_index());
            let mut j = 0usize;
            for w in self.weights.iter() {
                if !A::weight_ok(*w, Some(j) == constant) {
                    return Err(Error::Invalid(
                        "weights: beyond 2^23 raw (the constant's 2^28), or not finite",
                    ));
                }
                j = j.wrapping_add(1);
                if j == n {
                    j = 0;
                }
            }
        }
        Ok(())
    }

    /// `Err(StateLength)` unless `len` readings are what the policy takes.
    #[inline(always)]
    pub(crate) fn check_state_len(&self, len: usize) -> Result<(), Error> {
        if len != usize::from(self.state_len) {
            return Err(Error::StateLength {
                expected: self.state_len,
                got: len,
            });
        }
        Ok(())
    }

    /// The state part of every feature, computed once per decision.
    #[inline(always)]
    pub(crate) fn state_terms(&self, state: &[A::Input]) -> StateTerms<A, F> {
        let mut t = StateTerms::new();
        self.fill_state_terms(&mut t, state);
        t
    }

    /// [`state_terms`](Self::state_terms) into an existing buffer (no copy of it).
    #[inline(always)]
    pub(crate) fn fill_state_terms(&self, t: &mut StateTerms<A, F>, state: &[A::Input]) {
        t.n_coords = self.state_axes.len().min(MAX_AXES);
        t.n_sums = 0;
        for (slot, axis) in t.coords.iter_mut().zip(&self.state_axes) {
            *slot = A::project(&axis.row, state, axis.offset, axis.limit);
        }
        if let Features::Rbf { centres, .. } = &self.features {
            let n = t.n_coords;
            t.n_sums = grid_sums::<A>(
                t.coords.get(..n).unwrap_or(&[]),
                centres.get(..n).unwrap_or(&[]),
                &mut t.sums,
            );
        }
    }

    /// `V(s, left) - V(s, right)` under weight block 0: the binary V search's comparison.
    ///
    /// RBF features take one pass over the weights for both children (their action cells'
    /// sums side by side in the scratch buffer); otherwise, or when the two would not fit
    /// it, the difference of the two node values. Comparing with zero decides as comparing
    /// the two values ([`Arith::rbf_diff`]).
    #[inline(never)]
    pub(crate) fn children_diff(
        &self,
        terms: &mut StateTerms<A, F>,
        left: &[u32],
        right: &[u32],
    ) -> A::Value {
        if let Features::Rbf { kernel, centres } = &self.features {
            let w = self.weights.get(..self.feature_len()).unwrap_or(&[]);
            let action_centres = centres.get(terms.n_coords..).unwrap_or(&[]);
            let mut ys = [A::Coord::default(); D];
            let (lbuf, rbuf) = terms.scratch.split_at_mut(F / 2);
            let nd = self.action_coords(left, &mut ys);
            let nl = grid_sums::<A>(ys.get(..nd).unwrap_or(&[]), action_centres, lbuf);
            let nd = self.action_coords(right, &mut ys);
            let nr = grid_sums::<A>(ys.get(..nd).unwrap_or(&[]), action_centres, rbuf);
            if nl == nr && nl > 0 {
                return A::rbf_diff(
                    *kernel,
                    w,
                    terms.sums.get(..terms.n_sums).unwrap_or(&[]),
                    lbuf.get(..nl).unwrap_or(&[]),
                    rbuf.get(..nr).unwrap_or(&[]),
                );
            }
        }
        let l = self.node_value(terms, left, 0, None);
        let r = self.node_value(terms, right, 0, None);
        A::diff(l, r)
    }

    /// Value of the search point `h` (half-codes per dimension) under weight block `block`.
    /// With `out`, also writes the feature vector there (the trainer's use).
    #[inline(always)]
    pub(crate) fn node_value(
        &self,
        terms: &mut StateTerms<A, F>,
        h: &[u32],
        block: usize,
        out: Option<&mut [A::Feat]>,
    ) -> A::Value {
        let n = self.feature_len();
        let start = block.wrapping_mul(n); // block ≤ 16, n ≤ 8^6 + 1
        let w = self
            .weights
            .get(start..start.saturating_add(n))
            .unwrap_or(&[]);
        match (&self.features, out) {
            (Features::Rbf { kernel, centres }, None) => {
                self.rbf_value(*kernel, centres, terms, h, w)
            }
            // Never reached: validate refuses polynomial features in a build without them
            // (and the firmware then links no general feature walk).
            #[cfg(not(feature = "poly"))]
            (Features::Poly { .. }, None) => A::zero(),
            (features, out) => {
                let mut ys = [A::Coord::default(); D];
                let nd = self.action_coords(h, &mut ys);
                self.node_features(features, terms, ys.get(..nd).unwrap_or(&[]), w, out)
            }
        }
    }

    /// The action coordinates of search point `h`; returns how many.
    #[inline(always)]
    fn action_coords(&self, h: &[u32], ys: &mut [A::Coord; D]) -> usize {
        for ((y, axis), hj) in ys.iter_mut().zip(&self.action_axes).zip(h) {
            *y = A::point(axis.origin, axis.step, *hj);
        }
        self.action_axes.len().min(D)
    }

    /// The RBF value of a node: the hot path of a decision (one copy per kernel).
    #[inline(never)]
    fn rbf_value(
        &self,
        kernel: Kernel,
        centres: &[Vec<A::Coord, MAX_CENTRES>],
        terms: &mut StateTerms<A, F>,
        h: &[u32],
        w: &[A::Weight],
    ) -> A::Value {
        let mut ys = [A::Coord::default(); D];
        let nd = self.action_coords(h, &mut ys);
        let action_centres = centres.get(terms.n_coords..).unwrap_or(&[]);
        let na = grid_sums::<A>(
            ys.get(..nd).unwrap_or(&[]),
            action_centres,
            &mut terms.scratch,
        );
        let action = terms.scratch.get(..na).unwrap_or(&[]);
        let state = terms.sums.get(..terms.n_sums).unwrap_or(&[]);
        A::rbf_sum(kernel, w, state, action)
    }

    /// The general feature walk: value and, with `out`, the feature vector.
    fn node_features(
        &self,
        features: &Features<A>,
        terms: &mut StateTerms<A, F>,
        ys: &[A::Coord],
        w: &[A::Weight],
        mut out: Option<&mut [A::Feat]>,
    ) -> A::Value {
        let mut w = w.iter();
        let mut acc = A::zero();
        let mut k = 0usize;
        let mut emit = |f: A::Feat, acc: &mut A::Value| {
            if let Some(o) = out.as_deref_mut() {
                if let Some(slot) = o.get_mut(k) {
                    *slot = f;
                }
            }
            k = k.wrapping_add(1);
            if let Some(wi) = w.next() {
                *acc = A::mac(*acc, *wi, f);
            }
        };
        match features {
            Features::Rbf { kernel, centres } => {
                emit(A::one(), &mut acc);
                let action_centres = centres.get(terms.n_coords..).unwrap_or(&[]);
                let na = grid_sums::<A>(ys, action_centres, &mut terms.scratch);
                let action = terms.scratch.get(..na).unwrap_or(&[]);
                for s in terms.sums.get(..terms.n_sums).unwrap_or(&[]) {
                    for a in action {
                        emit(A::kernel_sum(*kernel, *s, *a), &mut acc);
                    }
                }
            }
            // A build without the feature refuses polynomial policies (validate).
            #[cfg(not(feature = "poly"))]
            Features::Poly { .. } => {}
            #[cfg(feature = "poly")]
            Features::Poly { terms: monomials } => {
                let mut all = [A::one(); MAX_AXES];
                let mut n = 0usize;
                for (slot, c) in all.iter_mut().zip(terms.coords().iter().chain(ys)) {
                    *slot = A::coord_feat(*c);
                    n = n.wrapping_add(1);
                }
                let all = all.get(..n).unwrap_or(&[]);
                for term in monomials {
                    let mut f = A::one();
                    for (e, x) in term.iter().zip(all.iter()) {
                        for _ in 0..*e {
                            f = A::mul_feat(f, *x);
                        }
                    }
                    emit(f, &mut acc);
                }
            }
        }
        acc
    }
}
