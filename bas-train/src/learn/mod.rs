//! Batch learners over transformed samples: LSPI (LSTD-Q policy iteration) and Fitted
//! (V or Q) Iteration with a linear least-squares regressor, in both formulations.
//!
//! Every least-squares problem here is ridge-regularised with a λ chosen from the data
//! (see [`Ridge::Chosen`]): FQI's regressions by generalised cross-validation, LSPI's LSTD
//! solves by K-fold cross-validation of the temporal-difference residual. Narrow, overlapping
//! RBF grids make the normal equations nearly singular; an unregularised fit then spends
//! large weights of alternating sign on directions the data barely determine, which the
//! fixed-point controller cannot reproduce.
use nalgebra::{DMatrix, DVector};

use crate::tree::{QSamples, VSamples};

mod fqi;
mod ridge;
pub use fqi::{fqi_q, fqi_v};
use ridge::LstdRidge;
pub use ridge::{gcv, gcv_choice, lstd, lstd_cv, ridge_grid, LSTD_CHOOSE_AT, LSTD_FOLDS};

/// How a learner regularises its least-squares problems.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Ridge {
    /// λ chosen from the data, for every solve, from the grid [`ridge_grid`] (relative to the
    /// mean eigenvalue of ΦᵀΦ): by generalised cross-validation for FQI's regressions
    /// ([`gcv_choice`]) and by K-fold cross-validation of the TD residual for LSPI's LSTD
    /// solves ([`lstd_cv`]). Deterministic: no random folds.
    Chosen,
    /// A fixed ridge: `λ = ridge · n` on FQI's normal equations; for LSPI only a fallback added
    /// (growing from `ridge` times A's largest diagonal entry) where A is singular.
    Fixed(f64),
}

/// Stopping rule and regularisation of a learner.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LearnOptions {
    /// Stop when ‖w - w_old‖ drops below this.
    pub epsilon: f64,
    /// Iteration limit.
    pub max_iterations: usize,
    /// The ridge of the least-squares problems.
    pub ridge: Ridge,
}

impl LearnOptions {
    /// LSPI's defaults: ε = 1e-5, 30 iterations, ridge chosen from the data.
    pub fn lspi() -> Self {
        LearnOptions {
            epsilon: 1e-5,
            max_iterations: 30,
            ridge: Ridge::Chosen,
        }
    }
    /// The baselines' LSPI (exhaustive and coarse): as the thesis ran them, a fixed ridge
    /// only where A is singular. (With the ridge chosen by the TD cross-validation the
    /// exhaustive learner's pendulum controllers fell at once, seeds 1 and 2: the held-out
    /// TD update of the original MDP's samples does not rank λ as the tree's samples do.)
    pub fn baseline() -> Self {
        LearnOptions {
            ridge: Ridge::Fixed(FALLBACK_RIDGE),
            ..LearnOptions::lspi()
        }
    }
    /// FQI's defaults for a tree of `comparisons` levels a decision: ε = 1e-4, ridge chosen
    /// from the data, and a limit of 150 iterations or [`FQI_ITERATIONS_PER_LEVEL`] per
    /// level, whichever is more.
    ///
    /// The limit is what stops it: on the tree every iteration carries value one level back,
    /// and FQI is nowhere near its fixed point by then (‖Δw‖ still ~0.3 at 400 iterations
    /// on the 8-level pendulum). Stopping early regularises, as the ridge does: more
    /// iterations earned less on the pendulum at every sample size tried, and the converged
    /// fixed point fell; fewer (100) failed seeds. A plant step is `comparisons` iterations,
    /// so on a deeper tree 150 iterations look fewer steps ahead (9 at 16 levels, where
    /// pendulum episodes fell that 300 iterations balance): there the limit keeps the 8-level
    /// tree's 18.75 plant steps. (A shallower tree keeps 150: 18.75 steps of 4 levels, 75
    /// iterations, balanced half the pendulum's episodes.) The README's "Choosing the learner"
    /// has the figures.
    pub fn fqi(comparisons: u32) -> Self {
        LearnOptions {
            epsilon: 1e-4,
            max_iterations: FQI_MIN_ITERATIONS
                .max((FQI_ITERATIONS_PER_LEVEL * f64::from(comparisons)).ceil() as usize),
            ridge: Ridge::Chosen,
        }
    }
}

/// FQI's iterations per tree level of its default limit on deep trees ([`LearnOptions::fqi`]):
/// the 8-level tree's 150, 18.75 plant steps.
pub const FQI_ITERATIONS_PER_LEVEL: f64 = 150.0 / 8.0;
/// The fewest iterations of FQI's default limit ([`LearnOptions::fqi`]).
pub const FQI_MIN_ITERATIONS: usize = 150;

/// The smallest ridge of the fixed rule, used as the fallback where a chosen solve fails.
const FALLBACK_RIDGE: f64 = 1e-6;

/// What a learner returns.
#[derive(Clone, Debug, PartialEq)]
pub struct Learned {
    /// The weights.
    pub weights: Vec<f64>,
    /// Iterations run.
    pub iterations: usize,
    /// Whether the stopping rule was met before the limit.
    pub converged: bool,
    /// The ridge λ of the solve that produced the weights (added to A's diagonal for LSPI, to
    /// ΦᵀΦ's for FQI; the largest over the blocks of the Q form's FQI), 0 if none.
    pub ridge_used: f64,
    /// Where the iteration stopped at its limit: the last [`RECENT_ITERATES`] iterates'
    /// weights, oldest first, the last of them `weights` (empty where it converged or ran
    /// away). Policy iteration can cycle instead of settling (the pendulum's project map
    /// under LSPI goes round three policies, two of which fall), and which of them the limit
    /// lands on is the cycle's phase, not their merit; these are the candidates a choice by
    /// validation takes from.
    pub recent: Vec<Vec<f64>>,
}

/// How many of the last iterates a learner that hit its iteration limit keeps
/// ([`Learned::recent`]): a cycle of up to six policies is covered.
pub const RECENT_ITERATES: usize = 6;

/// Weights a learner should not continue from: not finite, or beyond 1e9 (no value of
/// these problems comes near; only a diverging fixed-point iteration gets there).
fn diverged(w: &DVector<f64>) -> bool {
    w.iter().any(|x| !x.is_finite() || x.abs() > 1e9)
}

/// `(A + λI)⁻¹ b`, where it exists and is bounded.
pub(crate) fn try_ridge(a: &DMatrix<f64>, b: &DVector<f64>, lambda: f64) -> Option<DVector<f64>> {
    let mut r = a.clone();
    for i in 0..r.nrows() {
        r[(i, i)] += lambda;
    }
    r.lu()
        .solve(b)
        .filter(|w| w.iter().all(|x| x.is_finite()) && w.amax() < 1e12)
}

/// Solve A w = b; where A is singular or the solution is not finite, add a growing ridge.
pub fn solve(a: &DMatrix<f64>, b: &DVector<f64>, ridge: f64) -> (DVector<f64>, f64) {
    if let Some(w) = try_ridge(a, b, 0.0) {
        return (w, 0.0);
    }
    let scale = a.diagonal().amax().max(1e-12);
    let mut lambda = ridge * scale;
    while lambda <= scale * 1e6 {
        if let Some(w) = try_ridge(a, b, lambda) {
            return (w, lambda);
        }
        lambda *= 10.0;
    }
    (DVector::zeros(b.len()), lambda)
}

/// Into `next`: the rows of `left` where `left·w > right·w` strictly, otherwise of `right`
/// (ties go right), each scaled by its discount (every entry written).
fn greedy_next(s: &VSamples, w: &DVector<f64>, next: &mut DMatrix<f64>) {
    let vl = &s.left * w;
    let vr = &s.right * w;
    let left: Vec<bool> = vl.iter().zip(vr.iter()).map(|(l, r)| l > r).collect();
    // Column by column (the matrices are column-major).
    for j in 0..s.right.ncols() {
        let (lc, rc) = (s.left.column(j), s.right.column(j));
        for (i, x) in next.column_mut(j).iter_mut().enumerate() {
            *x = if left[i] { lc[i] } else { rc[i] } * s.discount[i];
        }
    }
}

/// LSPI in the V form: the policy picks the better child; LSTD on the transformed samples.
pub fn lspi_v(s: &VSamples, opts: LearnOptions, progress: impl FnMut(usize)) -> Learned {
    let f = s.phi.ncols();
    let phi_t = s.phi.transpose();
    let mut rs = LstdRidge::new(opts.ridge);
    // One buffer for the next features across the iterations.
    let mut next = DMatrix::zeros(s.phi.nrows(), f);
    iterate(opts, f, progress, |w| {
        greedy_next(s, w, &mut next);
        rs.solve(&s.phi, &phi_t, &next, &s.reward)
    })
}

/// The fixed-point iteration every learner shares: `step` maps the current weights to the
/// next (and the ridge of that solve); stop at ‖Δw‖ < ε, at the limit, or where the iteration
/// runs away (then the last bounded weights are kept and it did not converge).
fn iterate(
    opts: LearnOptions,
    n: usize,
    mut progress: impl FnMut(usize),
    mut step: impl FnMut(&DVector<f64>) -> (DVector<f64>, f64),
) -> Learned {
    let mut w = DVector::zeros(n);
    let mut ridge_used = 0.0;
    let mut recent: std::collections::VecDeque<Vec<f64>> = Default::default();
    let done = |w: &DVector<f64>, it, converged, ridge_used, recent: Vec<Vec<f64>>| Learned {
        weights: w.iter().copied().collect(),
        iterations: it,
        converged,
        ridge_used,
        recent,
    };
    for it in 1..=opts.max_iterations {
        let (w_new, r) = step(&w);
        if diverged(&w_new) {
            return done(&w, it, false, ridge_used, vec![]);
        }
        let delta = (&w_new - &w).norm();
        w = w_new;
        ridge_used = r;
        progress(it);
        if delta < opts.epsilon {
            return done(&w, it, true, ridge_used, vec![]);
        }
        if recent.len() == RECENT_ITERATES {
            recent.pop_front();
        }
        recent.push_back(w.iter().copied().collect());
    }
    done(&w, opts.max_iterations, false, ridge_used, recent.into())
}

/// Features of (x, c) in the block layout: φ in block c, zeros in the others.
fn blocked(phi: &DMatrix<f64>, blocks: usize, choice: impl Fn(usize) -> usize) -> DMatrix<f64> {
    let (n, f) = phi.shape();
    let mut out = DMatrix::zeros(n, blocks * f);
    for i in 0..n {
        let c = choice(i);
        out.view_mut((i, c * f), (1, f)).copy_from(&phi.row(i));
    }
    out
}

/// Values of every block at every next state (n × blocks).
fn q_values(next: &DMatrix<f64>, w: &DVector<f64>, blocks: usize) -> DMatrix<f64> {
    let f = next.ncols();
    let mut q = DMatrix::zeros(next.nrows(), blocks);
    for c in 0..blocks {
        q.set_column(c, &(next * w.rows(c * f, f)));
    }
    q
}

/// The greedy choice at each next state: the largest Q, ties to the later block (with two
/// blocks: "increase" unless "decrease" is strictly larger, as the search does).
fn q_greedy(next: &DMatrix<f64>, w: &DVector<f64>, blocks: usize) -> Vec<usize> {
    let q = q_values(next, w, blocks);
    (0..next.nrows())
        .map(|i| {
            let mut best = 0;
            for c in 1..blocks {
                if q[(i, c)] >= q[(i, best)] {
                    best = c;
                }
            }
            best
        })
        .collect()
}

/// LSPI in the Q form of appendix A: a two-action MDP over (s, p), one block per choice.
/// With more blocks it is ordinary discrete-action LSPI (the coarse baseline).
pub fn lspi_q(s: &QSamples, opts: LearnOptions, progress: impl FnMut(usize)) -> Learned {
    let f = s.phi.ncols();
    let k = s.blocks;
    let phi_sa = blocked(&s.phi, k, |i| usize::from(s.choice[i]));
    let phi_t = phi_sa.transpose();
    let mut rs = LstdRidge::new(opts.ridge);
    iterate(opts, k * f, progress, |w| {
        let pi = q_greedy(&s.next, w, k);
        let mut next = blocked(&s.next, k, |i| pi[i]);
        for i in 0..next.nrows() {
            next.row_mut(i).scale_mut(s.discount[i]);
        }
        rs.solve(&phi_sa, &phi_t, &next, &s.reward)
    })
}

/// φ(s'_i, a) of every action a at each sample's next state, for the exhaustive baseline:
/// one column-major block (`actions` rows, one per action, by the features) per
/// non-terminal next state, in f32 to halve the memory of 2^N rows per sample.
pub struct NextActions<'a> {
    /// The blocks end to end.
    pub features: &'a [f32],
    /// Actions (rows) per block.
    pub actions: usize,
    /// Sample i's block, or none where its next state is terminal.
    pub at: Vec<Option<usize>>,
}

/// LSPI with one combined approximator Q(s, a) = w·φ(s, a), maximised over every action
/// (the exhaustive baseline); ties go to the later action.
pub fn lspi_exhaustive(
    phi: &DMatrix<f64>,
    next_all: &NextActions<'_>,
    reward: &DVector<f64>,
    discount: &DVector<f64>,
    opts: LearnOptions,
    progress: impl FnMut(usize),
) -> Learned {
    let f = phi.ncols();
    let m = next_all.actions;
    let phi_t = phi.transpose();
    let mut rs = LstdRidge::new(opts.ridge);
    // One buffer for the next features across the iterations: a terminal sample's row is
    // never written and stays zero.
    let mut next = DMatrix::zeros(phi.nrows(), f);
    iterate(opts, f, progress, |w| {
        let wf: Vec<f32> = w.iter().map(|&x| x as f32).collect();
        // w = 0 (the first iteration) values every action alike: the last one is greedy.
        let zero = wf.iter().all(|&x| x == 0.0);
        let mut q = vec![0f32; m];
        for (i, at) in next_all.at.iter().enumerate() {
            let Some(k) = *at else { continue };
            if discount[i] == 0.0 || m == 0 {
                continue;
            }
            let block = &next_all.features[k * m * f..(k + 1) * m * f];
            let best = if zero {
                m - 1
            } else {
                // Column by column, as a column-major matrix-vector product accumulates.
                for (j, (col, &wj)) in block.chunks_exact(m).zip(&wf).enumerate() {
                    if j == 0 {
                        q.iter_mut().zip(col).for_each(|(y, &x)| *y = x * wj);
                    } else {
                        q.iter_mut().zip(col).for_each(|(y, &x)| *y += x * wj);
                    }
                }
                let mut best = 0;
                for a in 1..m {
                    if q[a] >= q[best] {
                        best = a;
                    }
                }
                best
            };
            for j in 0..f {
                next[(i, j)] = f64::from(block[j * m + best]) * discount[i];
            }
        }
        rs.solve(phi, &phi_t, &next, reward)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// FQI's default limit: 150 iterations up to the thesis's 8 levels, then 18.75 plant
    /// steps' worth (one iteration a level).
    #[test]
    fn fqi_limit_counts_plant_steps_on_deep_trees() {
        let limit = |c| LearnOptions::fqi(c).max_iterations;
        assert_eq!([limit(0), limit(3), limit(8)], [150, 150, 150]);
        assert_eq!(
            [limit(10), limit(12), limit(16), limit(20)],
            [188, 225, 300, 375]
        );
    }

    #[test]
    fn solve_falls_back_to_ridge_on_singular_a() {
        let a = DMatrix::from_row_slice(2, 2, &[1.0, 1.0, 1.0, 1.0]);
        let b = DVector::from_vec(vec![2.0, 2.0]);
        let (w, ridge) = solve(&a, &b, 1e-6);
        assert!(ridge > 0.0);
        assert!(((&a * &w) - &b).norm() < 1e-3, "{w}");
    }

    /// A two-state chain with exact features: LSPI must recover V exactly.
    #[test]
    fn lspi_v_recovers_a_known_value() {
        // One sample: node features [1], reward 1, terminal (discount 0): V = 1.
        let s = VSamples {
            phi: DMatrix::from_row_slice(2, 2, &[1.0, 0.0, 0.0, 1.0]),
            left: DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 0.0, 0.0]),
            right: DMatrix::from_row_slice(2, 2, &[0.0, 0.0, 0.0, 0.0]),
            reward: DVector::from_vec(vec![0.0, 1.0]),
            discount: DVector::from_vec(vec![0.9, 0.0]),
        };
        // Two samples cannot be cross-validated (a held-out sample is the only one that
        // determines its weight): the exact solve, with the fixed rule.
        let fixed = LearnOptions {
            ridge: Ridge::Fixed(1e-6),
            ..LearnOptions::lspi()
        };
        let l = lspi_v(&s, fixed, |_| {});
        assert!(l.converged);
        assert!((l.weights[1] - 1.0).abs() < 1e-9);
        assert!(
            (l.weights[0] - 0.9).abs() < 1e-9,
            "V(x0) = 0.9 · max(V(x1), 0)"
        );
        // Ten copies of the pair: every fold sees both samples, and the chosen ridge is small
        // enough to keep the exact answer.
        let copies = |m: &DMatrix<f64>| DMatrix::from_fn(20, m.ncols(), |i, j| m[(i % 2, j)]);
        let ten = VSamples {
            phi: copies(&s.phi),
            left: copies(&s.left),
            right: copies(&s.right),
            reward: DVector::from_fn(20, |i, _| s.reward[i % 2]),
            discount: DVector::from_fn(20, |i, _| s.discount[i % 2]),
        };
        let c = lspi_v(&ten, LearnOptions::lspi(), |_| {});
        assert!(c.converged && c.ridge_used > 0.0);
        assert!(
            (c.weights[0] - 0.9).abs() < 1e-6 && (c.weights[1] - 1.0).abs() < 1e-6,
            "{:?}",
            c.weights
        );
        let f = fqi_v(&s, LearnOptions::fqi(8), |_| {});
        assert!(
            (f.weights[0] - 0.9).abs() < 1e-3 && (f.weights[1] - 1.0).abs() < 1e-3,
            "{:?}",
            f.weights
        );
    }
}
