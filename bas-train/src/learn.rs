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
    /// FQI's defaults: ε = 1e-4, 400 iterations (γ = 0.98 needs a long horizon), ridge
    /// chosen from the data.
    pub fn fqi() -> Self {
        LearnOptions {
            epsilon: 1e-4,
            max_iterations: 400,
            ridge: Ridge::Chosen,
        }
    }
}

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
}

/// The candidate ridges, relative to the mean eigenvalue of ΦᵀΦ: 10^-10 … 10^0 in half
/// decades (21 values, ascending). The bottom is below any λ that changes a fit of these
/// problems measurably; the top shrinks every direction to half its unregularised size or less.
pub fn ridge_grid() -> Vec<f64> {
    (0..=20)
        .map(|j| 10f64.powf(-10.0 + 0.5 * j as f64))
        .collect()
}

/// The mean eigenvalue of ΦᵀΦ, ‖Φ‖²_F / columns (at least a tiny positive number).
fn gram_scale(phi: &DMatrix<f64>) -> f64 {
    (phi.norm_squared() / phi.ncols().max(1) as f64).max(1e-300)
}

/// Weights a learner should not continue from: not finite, or beyond 1e9 (no value of
/// these problems comes near; only a diverging fixed-point iteration gets there).
fn diverged(w: &DVector<f64>) -> bool {
    w.iter().any(|x| !x.is_finite() || x.abs() > 1e9)
}

/// Solve A w = b; where A is singular or the solution is not finite, add a growing ridge.
pub fn solve(a: &DMatrix<f64>, b: &DVector<f64>, ridge: f64) -> (DVector<f64>, f64) {
    if let Some(w) = a.clone().lu().solve(b) {
        if w.iter().all(|x| x.is_finite()) && w.amax() < 1e12 {
            return (w, 0.0);
        }
    }
    let scale = a.diagonal().amax().max(1e-12);
    let mut lambda = ridge * scale;
    loop {
        let mut r = a.clone();
        for i in 0..r.nrows() {
            r[(i, i)] += lambda;
        }
        if let Some(w) = r.lu().solve(b) {
            if w.iter().all(|x| x.is_finite()) && w.amax() < 1e12 {
                return (w, lambda);
            }
        }
        lambda *= 10.0;
        if lambda > scale * 1e6 {
            return (DVector::zeros(b.len()), lambda);
        }
    }
}

/// Folds of LSPI's cross-validation: contiguous blocks of rows (the samples of consecutive
/// transitions, so whole episodes are held out together rather than a transition's neighbours).
pub const LSTD_FOLDS: usize = 5;

/// One LSTD solve, `A w = b` with `A = Φᵀ(Φ − next)` and `b = Φᵀ r` (`next` already
/// discounted), regularised as `ridge` says; returns the weights and the λ added to A.
pub fn lstd(
    phi: &DMatrix<f64>,
    phi_t: &DMatrix<f64>,
    next: &DMatrix<f64>,
    reward: &DVector<f64>,
    ridge: Ridge,
) -> (DVector<f64>, f64) {
    match ridge {
        Ridge::Fixed(r) => {
            let a = phi_t * (phi - next);
            solve(&a, &(phi_t * reward), r)
        }
        Ridge::Chosen => lstd_cv(phi, next, reward, None),
    }
}

/// The LSPI iteration whose policy chooses the ridge that every later iteration keeps.
///
/// Iteration 1 evaluates the arbitrary initial policy (w = 0: every tie goes right), the
/// first policy that depends on the data is evaluated at iteration 2, so λ is chosen there
/// and then kept: LSPI stays the iteration of one fixed map. Measured (pendulum, 1,000
/// episodes, seeds 1–5, fixed point, 20 test episodes): re-choosing λ at every iteration
/// makes policy iteration wander (with `--features full`, 2 of 5 seeds ended on a policy
/// that falls at once); choosing at iteration 1 lowered the thesis map's mean from 2,772 to
/// 2,715 and the full map's from 2,908 to 2,894; choosing at iteration 2 gave 2,785 and
/// 2,909 (every seed at least as good as before, or within 100).
pub const LSTD_CHOOSE_AT: usize = 2;

/// LSPI's ridge across its iterations: chosen by [`lstd_cv`] until iteration
/// [`LSTD_CHOOSE_AT`], then kept.
struct LstdRidge {
    ridge: Ridge,
    iteration: usize,
    frozen: Option<f64>,
}

impl LstdRidge {
    fn new(ridge: Ridge) -> LstdRidge {
        LstdRidge {
            ridge,
            iteration: 0,
            frozen: None,
        }
    }
    fn solve(
        &mut self,
        phi: &DMatrix<f64>,
        phi_t: &DMatrix<f64>,
        next: &DMatrix<f64>,
        reward: &DVector<f64>,
    ) -> (DVector<f64>, f64) {
        self.iteration += 1;
        if self.ridge != Ridge::Chosen {
            return lstd(phi, phi_t, next, reward, self.ridge);
        }
        let (w, l) = lstd_cv(phi, next, reward, self.frozen);
        if self.iteration >= LSTD_CHOOSE_AT && self.frozen.is_none() {
            self.frozen = Some(l);
        }
        (w, l)
    }
}

/// Ridge LSTD, `w = (A + λI)⁻¹ b`, with λ chosen by [`LSTD_FOLDS`]-fold cross-validation
/// of the LSTD equation itself.
///
/// For each candidate λ of [`ridge_grid`] (times the mean eigenvalue of ΦᵀΦ, so the grid
/// does not depend on the features' scale or the number of samples) and each fold k, the
/// weights are solved from the other folds, `w = (A − A_k + λI)⁻¹ (b − b_k)`, and scored on
/// fold k by `‖b_k − A_k w‖²`, the squared norm of the held-out TD update `Σ_i φ_i δ_i`
/// (δ_i = r_i + d_i V(s'_i) − V(s_i) under the same policy's next features); the λ with
/// the smallest sum over folds is taken (ties to the smaller λ) and the weights are
/// re-solved on every sample. (The one-standard-error rule, the largest λ within one
/// standard error of the best, was tried for its smaller weights: measured on the pendulum,
/// seeds 1-5, it cost `--features full` 73 points of return and left a Gaussian grid that
/// falls at once.)
///
/// Why this is sound: (A + λI)⁻¹ b is the usual ridge LSTD, the fixed point of the
/// projected Bellman equation with an L2 penalty on w. LSTD makes the *training* TD update
/// zero for every λ, so no training-set quantity can rank λ; an independent fold can. For
/// weights fixed by the other folds, `b_k − A_k w` is a sum of n_k independent terms whose
/// mean is n_k E[φ δ], zero exactly at the TD fixed point (the objective "NEU" of Sutton et
/// al. 2009), so the score is n_k² ‖E[φ δ]‖² plus a variance of order n_k: the signal
/// dominates, and the choice does not hinge on the plant's noise. (The held-out *squared TD
/// error* Σ δ_i² was tried first and is unsound here: on the tree's samples the internal
/// nodes' residuals V(node) − max V(child) vanish for V ≡ 0, so it picked the largest λ and
/// a pendulum controller that falls at once.) A and b are sums over rows, so one pass gives
/// every fold's `A_k, b_k`, and each (λ, k) costs one LU of a features × features matrix.
/// The folds are fixed blocks of rows, so the same samples give the same bits.
pub fn lstd_cv(
    phi: &DMatrix<f64>,
    next: &DMatrix<f64>,
    reward: &DVector<f64>,
    given: Option<f64>,
) -> (DVector<f64>, f64) {
    let (n, p) = phi.shape();
    let k = LSTD_FOLDS.min(n);
    let mut a = DMatrix::zeros(p, p);
    let mut b = DVector::zeros(p);
    let mut folds = Vec::with_capacity(k);
    for f in 0..k {
        let (start, end) = (f * n / k, (f + 1) * n / k);
        let len = end - start;
        if len == 0 {
            continue;
        }
        let pt = phi.rows(start, len).transpose();
        let ak = &pt * (phi.rows(start, len) - next.rows(start, len));
        let bk = &pt * reward.rows(start, len);
        a += &ak;
        b += &bk;
        folds.push((ak, bk));
    }
    let with_ridge = |m: &DMatrix<f64>, lambda: f64| {
        let mut r = m.clone();
        for i in 0..p {
            r[(i, i)] += lambda;
        }
        r
    };
    let bounded = |w: &DVector<f64>| w.iter().all(|x| x.is_finite()) && w.amax() < 1e12;
    let mut best = (f64::INFINITY, given);
    if given.is_none() && folds.len() >= 2 {
        let scale = gram_scale(phi);
        let mut scores: Vec<(f64, f64)> = Vec::new();
        for rel in ridge_grid() {
            let lambda = rel * scale;
            let mut errs = Vec::with_capacity(folds.len());
            for (ak, bk) in &folds {
                let m = with_ridge(&(&a - ak), lambda);
                match m.lu().solve(&(&b - bk)) {
                    Some(w) if bounded(&w) => errs.push((bk - ak * &w).norm_squared()),
                    _ => {
                        errs.clear();
                        break;
                    }
                }
            }
            if errs.is_empty() {
                continue;
            }
            scores.push((lambda, errs.iter().sum::<f64>()));
        }
        if let Some(&(l, m)) = scores.iter().min_by(|x, y| x.1.total_cmp(&y.1)) {
            best = (m, Some(l));
        }
    }
    if let Some(lambda) = best.1 {
        if let Some(w) = with_ridge(&a, lambda).lu().solve(&b) {
            if bounded(&w) {
                return (w, lambda);
            }
        }
    }
    solve(&a, &b, FALLBACK_RIDGE)
}

/// Rows of `left` where `left·w > right·w` strictly, otherwise of `right` (ties go right),
/// each scaled by its discount.
fn greedy_next(s: &VSamples, w: &DVector<f64>) -> DMatrix<f64> {
    let vl = &s.left * w;
    let vr = &s.right * w;
    let mut next = s.right.clone();
    for i in 0..next.nrows() {
        if vl[i] > vr[i] {
            next.row_mut(i).copy_from(&s.left.row(i));
        }
        let d = s.discount[i];
        next.row_mut(i).scale_mut(d);
    }
    next
}

/// LSPI in the V form: the policy picks the better child; LSTD on the transformed samples.
pub fn lspi_v(s: &VSamples, opts: LearnOptions, progress: impl FnMut(usize)) -> Learned {
    let f = s.phi.ncols();
    let phi_t = s.phi.transpose();
    let mut rs = LstdRidge::new(opts.ridge);
    iterate(opts, f, progress, |w| {
        let next = greedy_next(s, w);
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
    let done = |w: &DVector<f64>, it, converged, ridge_used| Learned {
        weights: w.iter().copied().collect(),
        iterations: it,
        converged,
        ridge_used,
    };
    for it in 1..=opts.max_iterations {
        let (w_new, r) = step(&w);
        if diverged(&w_new) {
            return done(&w, it, false, ridge_used);
        }
        let delta = (&w_new - &w).norm();
        w = w_new;
        ridge_used = r;
        progress(it);
        if delta < opts.epsilon {
            return done(&w, it, true, ridge_used);
        }
    }
    done(&w, opts.max_iterations, false, ridge_used)
}

/// Generalised cross-validation (Golub, Heath & Wahba 1979) of ridge regression, given the
/// eigenvalues `s` of ΦᵀΦ, the targets' coordinates `c = Vᵀ Φᵀ y` in its eigenvectors, ‖y‖²
/// and the number of rows n:
/// `GCV(λ) = n ‖(I − H_λ) y‖² / (n − tr H_λ)²` with `H_λ = Φ (ΦᵀΦ + λI)⁻¹ Φᵀ`.
///
/// With Φ = U S Vᵀ, `z_i = c_i / √s_i` are y's coordinates in U, so
/// `‖(I − H) y‖² = (‖y‖² − ‖z‖²) + Σ (λ / (s_i + λ))² z_i²` and `tr H = Σ s_i / (s_i + λ)`:
/// each λ costs O(columns). GCV is the leave-one-out error of the fit made invariant to
/// rotations of the data; it needs no noise level and no held-out split, and its minimiser
/// is asymptotically optimal for the prediction error (Craven & Wahba 1979). Eigenvalues
/// below 1e-13 of the largest are treated as 0 (those directions carry no signal: c_i ≈ 0).
pub fn gcv(s: &DVector<f64>, c: &DVector<f64>, yy: f64, n: usize, lambda: f64) -> f64 {
    let tol = s.max() * 1e-13;
    let (mut zz, mut tail, mut tr) = (0.0, 0.0, 0.0);
    for (&si, &ci) in s.iter().zip(c.iter()) {
        if si <= tol {
            continue;
        }
        let z2 = ci * ci / si;
        let shrink = lambda / (si + lambda);
        zz += z2;
        tail += shrink * shrink * z2;
        tr += si / (si + lambda);
    }
    let rss = (yy - zz).max(0.0) + tail;
    let dof = n as f64 - tr;
    if dof <= 0.0 {
        return f64::INFINITY;
    }
    n as f64 * rss / (dof * dof)
}

/// The λ of `grid` (ascending) with the smallest [`gcv`]; ties go to the smaller λ.
pub fn gcv_choice(s: &DVector<f64>, c: &DVector<f64>, yy: f64, n: usize, grid: &[f64]) -> f64 {
    let mut best = (f64::INFINITY, grid[0]);
    for &l in grid {
        let g = gcv(s, c, yy, n, l);
        if g < best.0 {
            best = (g, l);
        }
    }
    best.1
}

/// Ridge regression `(ΦᵀΦ + λI)⁻¹ Φᵀ y` through the eigendecomposition of ΦᵀΦ, computed once,
/// so that every fit can choose its λ by GCV at the cost of one Φᵀ y.
struct Regressor {
    phi_t: DMatrix<f64>,
    n: usize,
    /// Eigenvectors of ΦᵀΦ (columns) and eigenvalues (clamped at 0).
    v: DMatrix<f64>,
    s: DVector<f64>,
    /// The absolute candidate ridges, or the one fixed ridge.
    grid: Vec<f64>,
}

impl Regressor {
    fn new(phi: &DMatrix<f64>, ridge: Ridge) -> Regressor {
        let phi_t = phi.transpose();
        let g = &phi_t * phi;
        let n = phi.nrows();
        let grid = match ridge {
            Ridge::Fixed(r) => vec![r * (n as f64).max(1.0)],
            Ridge::Chosen => {
                let scale = gram_scale(phi);
                ridge_grid().iter().map(|r| r * scale).collect()
            }
        };
        let eig = g.symmetric_eigen();
        Regressor {
            phi_t,
            n,
            v: eig.eigenvectors,
            s: eig.eigenvalues.map(|x| x.max(0.0)),
            grid,
        }
    }

    /// The fit of `y` and its λ.
    fn fit(&self, y: &DVector<f64>) -> (DVector<f64>, f64) {
        let c = self.v.tr_mul(&(&self.phi_t * y));
        let lambda = if self.grid.len() == 1 {
            self.grid[0]
        } else {
            gcv_choice(&self.s, &c, y.norm_squared(), self.n, &self.grid)
        };
        let scaled = DVector::from_iterator(
            c.len(),
            c.iter().zip(self.s.iter()).map(|(&ci, &si)| {
                if si + lambda > 0.0 {
                    ci / (si + lambda)
                } else {
                    0.0
                }
            }),
        );
        (&self.v * scaled, lambda)
    }
}

/// Fitted V iteration: regress V on r + d · max(V(left), V(right)), repeat.
pub fn fqi_v(s: &VSamples, opts: LearnOptions, progress: impl FnMut(usize)) -> Learned {
    let reg = Regressor::new(&s.phi, opts.ridge);
    iterate(opts, s.phi.ncols(), progress, |w| {
        let vl = &s.left * w;
        let vr = &s.right * w;
        let y = DVector::from_iterator(
            s.phi.nrows(),
            (0..s.phi.nrows()).map(|i| s.reward[i] + s.discount[i] * vl[i].max(vr[i])),
        );
        reg.fit(&y)
    })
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

/// Fitted Q iteration in the Q form: one least-squares regressor per choice (block).
pub fn fqi_q(s: &QSamples, opts: LearnOptions, progress: impl FnMut(usize)) -> Learned {
    let f = s.phi.ncols();
    let k = s.blocks;
    let idx: Vec<Vec<usize>> = (0..k)
        .map(|c| {
            (0..s.choice.len())
                .filter(|&i| usize::from(s.choice[i]) == c)
                .collect()
        })
        .collect();
    let regs: Vec<Regressor> = idx
        .iter()
        .map(|r| Regressor::new(&s.phi.select_rows(r.iter()), opts.ridge))
        .collect();
    iterate(opts, k * f, progress, |w| {
        let q = q_values(&s.next, w, k);
        let best: Vec<f64> = (0..q.nrows()).map(|i| q.row(i).max()).collect();
        let mut w_new = DVector::zeros(k * f);
        let mut lambda: f64 = 0.0;
        for c in 0..k {
            let y = DVector::from_iterator(
                idx[c].len(),
                idx[c]
                    .iter()
                    .map(|&i| s.reward[i] + s.discount[i] * best[i]),
            );
            let (wc, l) = regs[c].fit(&y);
            w_new.rows_mut(c * f, f).copy_from(&wc);
            lambda = lambda.max(l);
        }
        (w_new, lambda)
    })
}

/// LSPI with one combined approximator Q(s, a) = w·φ(s, a), maximised over every action
/// (the exhaustive baseline). `next_all[i]` holds φ(s'_i, a') for every action a', one row
/// each (f32 to halve the memory of 2^N rows per sample).
pub fn lspi_exhaustive(
    phi: &DMatrix<f64>,
    next_all: &[DMatrix<f32>],
    reward: &DVector<f64>,
    discount: &DVector<f64>,
    opts: LearnOptions,
    progress: impl FnMut(usize),
) -> Learned {
    let f = phi.ncols();
    let phi_t = phi.transpose();
    let mut rs = LstdRidge::new(opts.ridge);
    iterate(opts, f, progress, |w| {
        let wf: DVector<f32> = w.map(|x: f64| x as f32);
        let mut next = DMatrix::zeros(phi.nrows(), f);
        for (i, all) in next_all.iter().enumerate() {
            if discount[i] == 0.0 || all.nrows() == 0 {
                continue;
            }
            let q = all * &wf;
            let mut best = 0;
            for a in 1..q.len() {
                if q[a] >= q[best] {
                    best = a;
                }
            }
            for j in 0..f {
                next[(i, j)] = f64::from(all[(best, j)]) * discount[i];
            }
        }
        rs.solve(phi, &phi_t, &next, reward)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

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
        let f = fqi_v(&s, LearnOptions::fqi(), |_| {});
        assert!(
            (f.weights[0] - 0.9).abs() < 1e-3 && (f.weights[1] - 1.0).abs() < 1e-3,
            "{:?}",
            f.weights
        );
    }

    /// A deterministic ill-conditioned regression: 12 features that are one signal plus 1 %
    /// of their own, true weights w*, targets with noise.
    fn collinear(n: usize, noise: f64) -> (DMatrix<f64>, DVector<f64>, DVector<f64>) {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let p = 12;
        let mut phi = DMatrix::zeros(n, p);
        for i in 0..n {
            let t: f64 = rng.gen_range(-1.0..1.0);
            for j in 0..p {
                phi[(i, j)] = t + 0.01 * rng.gen_range(-1.0..1.0);
            }
        }
        let w_true = DVector::from_iterator(p, (0..p).map(|j| 1.0 + 0.1 * j as f64));
        let y = &phi * &w_true
            + DVector::from_iterator(n, (0..n).map(|_| noise * rng.gen_range(-1.0..1.0)));
        (phi, w_true, y)
    }

    #[test]
    fn gcv_picks_a_ridge_near_the_oracle_on_collinear_features() {
        let (phi, w_true, y) = collinear(400, 0.5);
        let reg = Regressor::new(&phi, Ridge::Chosen);
        let (w, lambda) = reg.fit(&y);
        // The oracle: the λ of a fine grid with the smallest true prediction error.
        let truth = &phi * &w_true;
        let pred_err = |l: f64| {
            let mut g = phi.transpose() * &phi;
            for i in 0..g.nrows() {
                g[(i, i)] += l;
            }
            let wl = g.cholesky().unwrap().solve(&(phi.transpose() * &y));
            (&phi * wl - &truth).norm_squared()
        };
        let fine: Vec<f64> = (0..=200)
            .map(|j| 10f64.powf(-6.0 + 0.05 * j as f64))
            .collect();
        let (best_err, best_l) = fine
            .iter()
            .map(|&l| (pred_err(l), l))
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .unwrap();
        assert!(
            (lambda / best_l).log10().abs() <= 1.0,
            "GCV λ {lambda:e}, oracle {best_l:e}"
        );
        assert!(
            pred_err(lambda) <= 1.5 * best_err,
            "{} vs {best_err}",
            pred_err(lambda)
        );
        // Well below the nearly unregularised fit's error, whose weights blow up.
        let tiny = fine[0];
        assert!(pred_err(lambda) < 0.5 * pred_err(tiny));
        assert!(w.amax() < 5.0, "{w}");
        // GCV's value agrees with its definition computed the slow way.
        let mut g = phi.transpose() * &phi;
        for i in 0..g.nrows() {
            g[(i, i)] += lambda;
        }
        let h = &phi * g.try_inverse().unwrap() * phi.transpose();
        let n = phi.nrows() as f64;
        let resid = (DMatrix::identity(400, 400) - &h) * &y;
        let slow = n * resid.norm_squared() / (n - h.trace()).powi(2);
        let c = reg.v.tr_mul(&(phi.transpose() * &y));
        let fast = gcv(&reg.s, &c, y.norm_squared(), 400, lambda);
        assert!((fast - slow).abs() < 1e-6 * slow, "{fast} vs {slow}");
    }

    #[test]
    fn chosen_ridges_are_deterministic() {
        let (phi, _, y) = collinear(300, 0.3);
        let a = Regressor::new(&phi, Ridge::Chosen).fit(&y);
        let b = Regressor::new(&phi, Ridge::Chosen).fit(&y);
        let bits = |w: &DVector<f64>| w.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&a.0), bits(&b.0));
        assert_eq!(a.1.to_bits(), b.1.to_bits());
        // LSTD's cross-validation: the same samples give the same bits.
        let next = phi.map(|x| 0.5 * x);
        let l1 = lstd_cv(&phi, &next, &y, None);
        let l2 = lstd_cv(&phi, &next, &y, None);
        assert_eq!(bits(&l1.0), bits(&l2.0));
        assert_eq!(l1.1.to_bits(), l2.1.to_bits());
    }

    /// A 6-state chain, i → i + 1, reward 1 on leaving the last (terminal); features: a
    /// constant plus one-hot per state (collinear: the constant is their sum, so A is
    /// singular without a ridge). V(i) = γ^(5 − i).
    #[test]
    fn ridge_lstd_recovers_a_chain_value() {
        use rand::{Rng, SeedableRng};
        let (states, gamma) = (6, 0.9);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let rows: Vec<usize> = (0..600).map(|_| rng.gen_range(0..states)).collect();
        let feat = |i: usize| {
            let mut f = vec![0.0; states + 1];
            f[0] = 1.0;
            f[1 + i] = 1.0;
            f
        };
        let n = rows.len();
        let mut phi = DMatrix::zeros(n, states + 1);
        let mut next = DMatrix::zeros(n, states + 1);
        let mut reward = DVector::zeros(n);
        for (r, &i) in rows.iter().enumerate() {
            phi.row_mut(r).copy_from_slice(&feat(i));
            if i + 1 < states {
                let f: Vec<f64> = feat(i + 1).iter().map(|x| gamma * x).collect();
                next.row_mut(r).copy_from_slice(&f);
            } else {
                reward[r] = 1.0;
            }
        }
        let phi_t = phi.transpose();
        let (w, lambda) = lstd(&phi, &phi_t, &next, &reward, Ridge::Chosen);
        assert!(lambda > 0.0);
        for i in 0..states {
            let v = w.dot(&DVector::from_vec(feat(i)));
            let want = gamma.powi((states - 1 - i) as i32);
            assert!(
                (v - want).abs() < 1e-3,
                "V({i}) = {v}, want {want}; λ {lambda:e}"
            );
        }
    }
}
