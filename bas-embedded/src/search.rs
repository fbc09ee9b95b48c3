//! Binary action search (thesis figure 5.3) and the exhaustive search of the baseline.
//!
//! All dimensions start at their middles; dimension 0's levels are searched first, then
//! dimension 1's, and so on. At each level the two children of the current node are
//! compared; the search goes left only when the left value is strictly greater (ties go
//! right, in f64 and in fixed point alike). The choice is applied with a mask, not a branch,
//! so a decision costs the same for every state.
use heapless::Vec;

use crate::action::{Action, Node};
use crate::error::Error;
use crate::num::{Arith, F64};
use crate::policy::{Policy, Search, StateTerms};

/// Largest number of action dimensions any search supports (a bound on stack use).
pub const MAX_DIMS: usize = 4;

/// Per-node values visited by a search, for tests and for the trainer's diagnostics.
#[derive(Clone, Copy, Debug)]
pub struct Probe<V> {
    /// Dimension searched.
    pub dim: usize,
    /// Level within the dimension, 1-based.
    pub level: u32,
    /// The node compared (before the choice); a leaf when the comparison is below one of
    /// the dimension's shallow leaves, and changes nothing.
    pub node: Node,
    /// Value of the left child (or of "decrease").
    pub left: V,
    /// Value of the right child (or of "increase").
    pub right: V,
}

impl<const S: usize, const D: usize, const F: usize> Policy<F64, S, D, F> {
    /// The f64 twin's decision for one state: one code per dimension (what the trainer
    /// optimises; a blob decides through [`Controller::decide`](crate::Controller::decide)).
    ///
    /// `state` must hold exactly `state_len` readings.
    pub fn decide(&self, state: &[f64]) -> Result<Action<D>, Error> {
        self.decide_general(state)
    }

    /// [`decide`](Self::decide), reporting every comparison to `probe`.
    pub fn decide_with(
        &self,
        state: &[f64],
        probe: impl FnMut(Probe<f64>),
    ) -> Result<Action<D>, Error> {
        self.decide_general_with(state, probe)
    }
}

/// The general search's entry points: crate-private in a firmware build, public with the
/// `host` feature (for host tests and diagnostics; a blob decides through
/// [`Controller::decide`](crate::Controller::decide), which takes its tables when it has
/// them).
macro_rules! general_search {
    ($vis:vis) => {
        impl<A: Arith, const S: usize, const D: usize, const F: usize> Policy<A, S, D, F> {
            /// The general search for one state: one code per dimension (the feature map at
            /// both children of every node). `state` must hold exactly `state_len` readings.
            #[inline(never)]
            $vis fn decide_general(&self, state: &[A::Input]) -> Result<Action<D>, Error> {
                self.search_tree(state, None::<fn(Probe<A::Value>)>)
            }

            /// [`decide_general`](Self::decide_general), reporting every comparison to `probe` (the same
            /// decision: this path evaluates each child on its own to report both values,
            /// `decide_general` compares them in one pass; tests hold the two equal).
            #[cfg_attr(not(any(test, feature = "host")), allow(dead_code))]
            $vis fn decide_general_with(
                &self,
                state: &[A::Input],
                probe: impl FnMut(Probe<A::Value>),
            ) -> Result<Action<D>, Error> {
                self.search_tree(state, Some(probe))
            }
        }
    };
}
#[cfg(feature = "host")]
general_search!(pub);
#[cfg(not(feature = "host"))]
general_search!(pub(crate));

impl<A: Arith, const S: usize, const D: usize, const F: usize> Policy<A, S, D, F> {
    /// The search; with a probe, every child's value is computed and reported.
    #[inline(always)]
    fn search_tree<P: FnMut(Probe<A::Value>)>(
        &self,
        state: &[A::Input],
        mut probe: Option<P>,
    ) -> Result<Action<D>, Error> {
        self.check_state_len(state.len())?;
        let mut terms = StateTerms::<A, F>::new();
        self.fill_state_terms(&mut terms, state);
        let nd = self.action.dims.len().min(D);
        // The current node of each dimension and its search point (half-codes); every
        // dimension starts at its root, the middle.
        let mut node = [Node::default(); D];
        let mut h = [0u32; D];
        for ((n, x), dim) in node.iter_mut().zip(h.iter_mut()).zip(&self.action.dims) {
            *n = Node::root(dim);
            *x = n.point();
        }
        match self.search {
            Search::BinaryV | Search::BinaryQ => {
                // V: compare V(left child) with V(right child); Q: Q(p, decrease) with
                // Q(p, increase) at the node's own point.
                let q = self.search == Search::BinaryQ;
                for (j, level) in self.action.steps() {
                    let here = node.get(j).copied().unwrap_or_default();
                    let (l, r) = here.children();
                    let mask = if let (false, None) = (q, probe.as_ref()) {
                        // V, no probe: one pass for both children.
                        let mut left = h;
                        let mut right = h;
                        if let (Some(a), Some(b)) = (left.get_mut(j), right.get_mut(j)) {
                            *a = l.point();
                            *b = r.point();
                        }
                        let d = self.children_diff(
                            &mut terms,
                            left.get(..nd).unwrap_or(&[]),
                            right.get(..nd).unwrap_or(&[]),
                        );
                        A::left_mask(d, A::zero())
                    } else {
                        let mut v = [A::zero(); 2];
                        for (side, slot) in v.iter_mut().enumerate() {
                            let mut pts = h;
                            if let (Some(x), false) = (pts.get_mut(j), q) {
                                *x = if side == 0 { l.point() } else { r.point() };
                            }
                            let block = if q { side } else { 0 };
                            *slot = self.node_value(
                                &mut terms,
                                pts.get(..nd).unwrap_or(&[]),
                                block,
                                None,
                            );
                        }
                        let [left, right] = v;
                        if let Some(p) = probe.as_mut() {
                            p(Probe {
                                dim: j,
                                level,
                                node: here,
                                left,
                                right,
                            });
                        }
                        A::left_mask(left, right)
                    };
                    // The left child if its value is strictly greater, else the right.
                    let next = here.choose(mask);
                    if let (Some(n), Some(x)) = (node.get_mut(j), h.get_mut(j)) {
                        *n = next;
                        *x = next.point();
                    }
                }
            }
            Search::Discrete { count } => {
                let pts = h.get(..nd).unwrap_or(&[]);
                let mut best = 0u32;
                let mut best_value = A::zero();
                for k in 0..u32::from(count) {
                    let v = self.node_value(&mut terms, pts, k as usize, None);
                    // The first action is taken unconditionally (an index test, not data).
                    let take = A::ge_mask(v, best_value) | if k == 0 { u32::MAX } else { 0 };
                    // Opaque on ARMv6-M: seen through, a mask select becomes a branch there.
                    #[cfg(any(armv6m, armv8m_base))]
                    let take = core::hint::black_box(take);
                    best = (k & take) | (best & !take);
                    best_value = A::select_value(take, v, best_value);
                }
                // Codes are half-codes until the end: the index k is reported as h = 2k.
                if let Some(x) = h.get_mut(0) {
                    *x = best.wrapping_mul(2);
                }
            }
            Search::Exhaustive => {
                // Every leaf (h = 2k per dimension), last dimension fastest; the later of equal
                // maxima wins. The choice is a mask, so every state costs the same.
                let mut leaf = [0u32; D];
                let mut best = [0u32; D];
                let mut best_value = A::zero();
                let mut first = u32::MAX;
                loop {
                    let v = self.node_value(&mut terms, leaf.get(..nd).unwrap_or(&[]), 0, None);
                    let take = A::ge_mask(v, best_value) | first;
                    #[cfg(any(armv6m, armv8m_base))]
                    let take = core::hint::black_box(take);
                    first = 0;
                    for (b, x) in best.iter_mut().zip(leaf.iter()) {
                        *b = (*x & take) | (*b & !take);
                    }
                    best_value = A::select_value(take, v, best_value);
                    // Odometer step (trip count depends on the leaf index only).
                    let mut carry = true;
                    for (x, dim) in leaf.iter_mut().zip(self.action.dims.iter()).rev() {
                        if !carry {
                            break;
                        }
                        let top = u32::from(dim.max_code()).wrapping_mul(2);
                        if *x >= top {
                            *x = 0;
                        } else {
                            *x = x.wrapping_add(2);
                            carry = false;
                        }
                    }
                    if carry {
                        break;
                    }
                }
                h = best;
            }
        }
        let mut codes = Vec::new();
        for x in h.iter().take(nd) {
            let _ = codes.push(((x >> 1) & 0xFFFF) as u16);
        }
        Ok(Action { codes })
    }

    /// The feature vectors φ(s, p) of one state at one or more search points, for the trainer.
    ///
    /// `points` holds the search points one after another (half-codes, one per action
    /// dimension each); `out` receives one [`feature_len`](Self::feature_len) row per point,
    /// in order. The state's own terms are computed once for all of them.
    pub fn features_at(
        &self,
        state: &[A::Input],
        points: &[u32],
        out: &mut [A::Feat],
    ) -> Result<(), Error> {
        self.check_state_len(state.len())?;
        let dims = self.action.dims.len();
        let n = self.feature_len();
        let count = points.len().checked_div(dims).unwrap_or(0);
        if count == 0 || !points.len().is_multiple_of(dims) || out.len() < count.saturating_mul(n) {
            return Err(Error::Invalid(
                "features_at: buffer or search points of the wrong size",
            ));
        }
        let mut terms = self.state_terms(state);
        for (h, row) in points.chunks_exact(dims).zip(out.chunks_exact_mut(n)) {
            let _ = self.node_value(&mut terms, h, 0, Some(row));
        }
        Ok(())
    }

    /// The value of search point `h` under weight block `block` (0, or 1 = "increase").
    pub fn value_at(&self, state: &[A::Input], h: &[u32], block: usize) -> Result<A::Value, Error> {
        self.check_state_len(state.len())?;
        let mut terms = self.state_terms(state);
        Ok(self.node_value(&mut terms, h, block, None))
    }
}
