//! The ridge of the least-squares problems, chosen from the data: generalised
//! cross-validation for FQI's regressions, K-fold cross-validation of the TD update for
//! LSTD.
use nalgebra::{DMatrix, DVector};

use super::{solve, try_ridge, Ridge, FALLBACK_RIDGE};

/// The candidate ridges, relative to the mean eigenvalue of ΦᵀΦ: 10^-10 … 10^0 in half
/// decades (21 values, ascending). The bottom is below any λ that changes a fit of these
/// problems measurably; the top shrinks every direction to half its unregularised size or less.
pub fn ridge_grid() -> Vec<f64> {
    (0..=20)
        .map(|j| 10f64.powf(-10.0 + 0.5 * j as f64))
        .collect()
}

/// The mean eigenvalue of ΦᵀΦ, ‖Φ‖²_F / columns (at least a tiny positive number).
pub(super) fn gram_scale(phi: &DMatrix<f64>) -> f64 {
    (phi.norm_squared() / phi.ncols().max(1) as f64).max(1e-300)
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
        Ridge::Chosen => lstd_cv_folds(phi, phi_t, next, reward, None, &mut None),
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
pub(super) struct LstdRidge {
    ridge: Ridge,
    iteration: usize,
    frozen: Option<f64>,
    /// The folds' `b_k`, which do not change across the iterations.
    folds: Option<Vec<DVector<f64>>>,
}

impl LstdRidge {
    pub(super) fn new(ridge: Ridge) -> LstdRidge {
        LstdRidge {
            ridge,
            iteration: 0,
            frozen: None,
            folds: None,
        }
    }
    pub(super) fn solve(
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
        let (w, l) = lstd_cv_folds(phi, phi_t, next, reward, self.frozen, &mut self.folds);
        if self.iteration >= LSTD_CHOOSE_AT && self.frozen.is_none() {
            self.frozen = Some(l);
        }
        (w, l)
    }
}

/// `(A + λI)⁻¹ b`; where that fails or is unbounded, the fixed rule's fallback.
fn ridge_solve(a: &DMatrix<f64>, b: &DVector<f64>, lambda: f64) -> (DVector<f64>, f64) {
    match try_ridge(a, b, lambda) {
        Some(w) => (w, lambda),
        None => solve(a, b, FALLBACK_RIDGE),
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
    lstd_cv_folds(phi, &phi.transpose(), next, reward, given, &mut None)
}

/// [`lstd_cv`] given Φᵀ, and the folds' `b_k = Φ_kᵀ r_k` where an earlier solve over the
/// same Φ and r left them (LSPI's iterations change only `next`).
fn lstd_cv_folds(
    phi: &DMatrix<f64>,
    phi_t: &DMatrix<f64>,
    next: &DMatrix<f64>,
    reward: &DVector<f64>,
    given: Option<f64>,
    fold_b: &mut Option<Vec<DVector<f64>>>,
) -> (DVector<f64>, f64) {
    let (n, p) = phi.shape();
    let k = LSTD_FOLDS.min(n);
    let ranges: Vec<(usize, usize)> = (0..k)
        .map(|f| (f * n / k, (f + 1) * n / k - f * n / k))
        .filter(|&(_, len)| len > 0)
        .collect();
    let bs = fold_b.get_or_insert_with(|| {
        ranges
            .iter()
            .map(|&(start, len)| phi_t.columns(start, len) * reward.rows(start, len))
            .collect()
    });
    let mut a = DMatrix::zeros(p, p);
    let mut b = DVector::zeros(p);
    let mut folds = Vec::with_capacity(ranges.len());
    for (&(start, len), bk) in ranges.iter().zip(bs.iter()) {
        // Φ_kᵀ as columns of Φᵀ (the same strides as a transposed copy of Φ_k).
        let ak = phi_t.columns(start, len) * (phi.rows(start, len) - next.rows(start, len));
        a += &ak;
        b += bk;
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
            for &(ref ak, bk) in &folds {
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
    match best.1 {
        Some(lambda) => ridge_solve(&a, &b, lambda),
        None => solve(&a, &b, FALLBACK_RIDGE),
    }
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
/// so that every fit can choose its λ by GCV given only Φᵀy and ‖y‖².
pub(super) struct Regressor {
    n: usize,
    /// Eigenvectors of ΦᵀΦ (columns) and eigenvalues (clamped at 0).
    v: DMatrix<f64>,
    s: DVector<f64>,
    /// The absolute candidate ridges, or the one fixed ridge.
    grid: Vec<f64>,
}

impl Regressor {
    pub(super) fn new(phi: &DMatrix<f64>, ridge: Ridge) -> Regressor {
        // Through the blocked matrix product (`tr_mul` is a dot product per entry).
        let g = phi.transpose() * phi;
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
            n,
            v: eig.eigenvectors,
            s: eig.eigenvalues.map(|x| x.max(0.0)),
            grid,
        }
    }

    /// The fit of the targets y given only what it needs of them, Φᵀy and ‖y‖², and its λ.
    pub(super) fn fit_moments(&self, phi_y: &DVector<f64>, yy: f64) -> (DVector<f64>, f64) {
        let c = self.v.tr_mul(phi_y);
        let lambda = if self.grid.len() == 1 {
            self.grid[0]
        } else {
            gcv_choice(&self.s, &c, yy, self.n, &self.grid)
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::learn::*;

    /// A deterministic ill-conditioned regression: 12 features that are one signal plus 1 %
    /// of their own, true weights w*, targets with noise.
    pub(super) fn collinear(n: usize, noise: f64) -> (DMatrix<f64>, DVector<f64>, DVector<f64>) {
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
    pub(super) fn gcv_picks_a_ridge_near_the_oracle_on_collinear_features() {
        let (phi, w_true, y) = collinear(400, 0.5);
        let reg = Regressor::new(&phi, Ridge::Chosen);
        let (w, lambda) = reg.fit_moments(&phi.tr_mul(&y), y.norm_squared());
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
    pub(super) fn chosen_ridges_are_deterministic() {
        let (phi, _, y) = collinear(300, 0.3);
        let fit =
            || Regressor::new(&phi, Ridge::Chosen).fit_moments(&phi.tr_mul(&y), y.norm_squared());
        let (a, b) = (fit(), fit());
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
    pub(super) fn ridge_lstd_recovers_a_chain_value() {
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
