//! Fitted (V or Q) iteration with the statistics of its targets kept up to date instead of
//! recomputed.
//!
//! Every iteration regresses `y_i = r_i + d_i · max_c x_ic · w` on the samples' features. The
//! regression's factorisation is fixed ([`Regressor`]); what it needs of y is `Φᵀy` and
//! `‖y‖²` (for the generalised cross-validation). With `x_i` the candidate the max picks,
//! both are linear and quadratic in w:
//!
//! `Φᵀy = Φᵀr + G w`, `‖y‖² = ‖r‖² + 2 h·w + wᵀ H w`, where
//! `G = Σ d_i φ_i x_iᵀ`, `h = Σ d_i r_i x_i`, `H = Σ d_i² x_i x_iᵀ`.
//!
//! G, h and H change only where a sample's greedy candidate changes, which after the first
//! few iterations is a few hundred of ~70,000 samples per iteration (pendulum, 1,000 episodes):
//! each such sample is a rank-one correction. An iteration then costs one product of the
//! candidates' feature differences with w (to find the greedy candidates) instead of three
//! products with the samples' matrices. The arithmetic differs from regressing the targets
//! directly only in rounding.

use nalgebra::{DMatrix, DVector, Dyn, MatrixView, U1};

use super::ridge::Regressor;
use super::{iterate, LearnOptions, Learned};
use crate::tree::{QSamples, VSamples};

/// A row of a sample matrix.
type Row<'a> = MatrixView<'a, f64, U1, Dyn, U1, Dyn>;

/// Where every sample's next-state candidates are, and which is greedy under w.
trait Candidates {
    /// Weight blocks (1 for the V form, the number of choices for the Q form).
    fn blocks(&self) -> usize;
    /// The greedy candidate of every sample under w.
    fn greedy(&mut self, w: &DVector<f64>, out: &mut [u8]);
    /// Candidate `c` of sample `i`: its features and the weight block they multiply.
    fn candidate(&self, i: usize, c: u8) -> (Row<'_>, usize);
}

/// The V form: the better of the two children, left only where strictly better.
///
/// Which is better is decided in f32 (as the exhaustive baseline's greedy action is): the
/// products of the differences with w are most of an iteration's work, and at half the
/// memory the differences of two concurrent fits stay in this machine's last-level cache
/// (the README's "Training cost" has the measurement). Where the two children's values lie
/// within f32's rounding of each other, either is the max to within that rounding; the
/// targets and statistics use the chosen child's f64 features.
struct Children<'a> {
    s: &'a VSamples,
    /// left − right, one row per sample.
    diff: DMatrix<f32>,
    /// `diff · w`, kept between iterations.
    d: DVector<f32>,
}

impl<'a> Children<'a> {
    fn new(s: &'a VSamples) -> Self {
        let (n, f) = s.left.shape();
        let diff = DMatrix::from_iterator(
            n,
            f,
            s.left
                .iter()
                .zip(s.right.iter())
                .map(|(l, r)| (l - r) as f32),
        );
        Children {
            s,
            diff,
            d: DVector::zeros(n),
        }
    }
}

impl Candidates for Children<'_> {
    fn blocks(&self) -> usize {
        1
    }
    fn greedy(&mut self, w: &DVector<f64>, out: &mut [u8]) {
        let wf: DVector<f32> = w.map(|x| x as f32);
        self.diff.mul_to(&wf, &mut self.d);
        for (o, m) in out.iter_mut().zip(self.d.iter()) {
            *o = u8::from(*m <= 0.0);
        }
    }
    fn candidate(&self, i: usize, c: u8) -> (Row<'_>, usize) {
        let m = if c == 0 { &self.s.left } else { &self.s.right };
        (m.row(i), 0)
    }
}

/// The Q form: the next augmented state's best block.
struct Blocks<'a> {
    s: &'a QSamples,
}

impl Candidates for Blocks<'_> {
    fn blocks(&self) -> usize {
        self.s.blocks
    }
    fn greedy(&mut self, w: &DVector<f64>, out: &mut [u8]) {
        let f = self.s.next.ncols();
        let q: Vec<DVector<f64>> = (0..self.s.blocks)
            .map(|c| &self.s.next * w.rows(c * f, f))
            .collect();
        for (i, o) in out.iter_mut().enumerate() {
            let mut best = 0;
            for (c, qc) in q.iter().enumerate().skip(1) {
                if qc[i] >= q[best][i] {
                    best = c;
                }
            }
            *o = best as u8;
        }
    }
    fn candidate(&self, i: usize, c: u8) -> (Row<'_>, usize) {
        (self.s.next.row(i), usize::from(c))
    }
}

/// One regression (the V form's only one, or one block of the Q form): its samples, its
/// factorisation and the statistics of its targets under the current greedy candidates.
struct Regression {
    rows: Vec<usize>,
    /// Its samples' features and rewards, where it does not hold every sample.
    own: Option<(DMatrix<f64>, DVector<f64>)>,
    reg: Regressor,
    /// Φᵀr and ‖r‖² (fixed).
    phi_r: DVector<f64>,
    rr: f64,
    /// Σ d φ xᵀ (f × blocks·f), Σ d r x, Σ d² x xᵀ.
    g: DMatrix<f64>,
    h: DVector<f64>,
    hh: DMatrix<f64>,
}

/// The learner's state: every regression and every sample's greedy candidate.
struct Targets<'a, C: Candidates> {
    cand: C,
    phi: &'a DMatrix<f64>,
    reward: &'a DVector<f64>,
    discount: &'a DVector<f64>,
    regs: Vec<Regression>,
    /// Which regression each sample belongs to.
    member: Vec<usize>,
    choice: Vec<u8>,
    fresh: Vec<u8>,
}

impl<'a, C: Candidates> Targets<'a, C> {
    fn new(
        cand: C,
        phi: &'a DMatrix<f64>,
        reward: &'a DVector<f64>,
        discount: &'a DVector<f64>,
        member: Vec<usize>,
        opts: LearnOptions,
    ) -> Self {
        let f = phi.ncols();
        let kf = cand.blocks() * f;
        // One regression per weight block: the V form's only one, the Q form's per choice.
        let regs = (0..cand.blocks())
            .map(|b| {
                let rows: Vec<usize> = (0..member.len()).filter(|&i| member[i] == b).collect();
                let own = (rows.len() < phi.nrows()).then(|| {
                    let r_b = DVector::from_iterator(rows.len(), rows.iter().map(|&i| reward[i]));
                    (phi.select_rows(rows.iter()), r_b)
                });
                let (phi_b, r_b) = own.as_ref().map_or((phi, reward), |(p, r)| (p, r));
                Regression {
                    reg: Regressor::new(phi_b, opts.ridge),
                    phi_r: phi_b.tr_mul(r_b),
                    rr: r_b.norm_squared(),
                    g: DMatrix::zeros(f, kf),
                    h: DVector::zeros(kf),
                    hh: DMatrix::zeros(kf, kf),
                    rows,
                    own,
                }
            })
            .collect();
        let n = phi.nrows();
        let mut t = Targets {
            cand,
            phi,
            reward,
            discount,
            regs,
            member,
            choice: vec![0; n],
            fresh: vec![0; n],
        };
        t.cand.greedy(&DVector::zeros(kf), &mut t.choice);
        t.rebuild();
        t
    }

    /// G, h and H from every sample (at the start, and where most candidates changed).
    fn rebuild(&mut self) {
        let f = self.phi.ncols();
        let kf = self.cand.blocks() * f;
        for reg in &mut self.regs {
            // Each sample's greedy candidate once, then column by column (the matrices are
            // column-major): each pass reads one column of the candidates in row order.
            let picked: Vec<(Row<'_>, usize, f64)> = reg
                .rows
                .iter()
                .map(|&i| {
                    let (row, block) = self.cand.candidate(i, self.choice[i]);
                    (row, block, self.discount[i])
                })
                .collect();
            let mut x = DMatrix::zeros(reg.rows.len(), kf);
            for k in 0..f {
                for (j, (row, block, d)) in picked.iter().enumerate() {
                    x[(j, block * f + k)] = d * row[k];
                }
            }
            let (phi_b, r_b) = reg
                .own
                .as_ref()
                .map_or((self.phi, self.reward), |(p, r)| (p, r));
            // Through the blocked matrix product (`tr_mul` is a dot product per entry).
            let xt = x.transpose();
            reg.g = phi_b.transpose() * &x;
            reg.h = &xt * r_b;
            reg.hh = &xt * &x;
        }
    }

    /// Add (`sign` = 1) or remove (−1) sample i's candidate `c` from the statistics.
    fn update(&mut self, i: usize, c: u8, sign: f64) {
        let d = self.discount[i];
        if d == 0.0 {
            return;
        }
        let f = self.phi.ncols();
        let (row, block) = self.cand.candidate(i, c);
        let reg = &mut self.regs[self.member[i]];
        let phi_i = self.phi.row(i).transpose();
        let x = row.transpose();
        let o = block * f;
        // Column by column (the matrices are column-major): G[:, o + b] += s d x_b φ_i,
        // H[o.., o + b] += s d² x_b x, h[o..] += s d r x.
        for (b, &xb) in x.iter().enumerate() {
            reg.g.column_mut(o + b).axpy(sign * d * xb, &phi_i, 1.0);
            reg.hh
                .column_mut(o + b)
                .rows_mut(o, f)
                .axpy(sign * d * d * xb, &x, 1.0);
        }
        reg.h
            .rows_mut(o, f)
            .axpy(sign * d * self.reward[i], &x, 1.0);
    }

    /// One fitted-iteration step: the greedy candidates under w, the statistics brought up to
    /// date, every regression refitted.
    fn step(&mut self, w: &DVector<f64>) -> (DVector<f64>, f64) {
        let mut fresh = std::mem::take(&mut self.fresh);
        self.cand.greedy(w, &mut fresh);
        let changed: Vec<usize> = (0..fresh.len())
            .filter(|&i| fresh[i] != self.choice[i])
            .collect();
        // A rank-one correction costs about 3 f² operations, a rebuild about 2 n f² in
        // matrix products (several times faster per operation).
        if changed.len() > self.choice.len() / 8 {
            self.choice.copy_from_slice(&fresh);
            self.rebuild();
        } else {
            for &i in &changed {
                self.update(i, self.choice[i], -1.0);
                self.update(i, fresh[i], 1.0);
                self.choice[i] = fresh[i];
            }
        }
        self.fresh = fresh;
        let f = self.phi.ncols();
        let mut w_new = DVector::zeros(self.cand.blocks() * f);
        let mut lambda: f64 = 0.0;
        for (b, reg) in self.regs.iter().enumerate() {
            let phi_y = &reg.phi_r + &reg.g * w;
            let yy = reg.rr + 2.0 * reg.h.dot(w) + (&reg.hh * w).dot(w);
            let (wb, l) = reg.reg.fit_moments(&phi_y, yy.max(0.0));
            w_new.rows_mut(b * f, f).copy_from(&wb);
            lambda = lambda.max(l);
        }
        (w_new, lambda)
    }
}

/// Fitted V iteration: regress V on r + d · max(V(left), V(right)), repeat.
pub fn fqi_v(s: &VSamples, opts: LearnOptions, progress: impl FnMut(usize)) -> Learned {
    let cand = Children::new(s);
    let member = vec![0; s.phi.nrows()];
    let mut t = Targets::new(cand, &s.phi, &s.reward, &s.discount, member, opts);
    iterate(opts, s.phi.ncols(), progress, |w| t.step(w))
}

/// Fitted Q iteration in the Q form: one least-squares regressor per choice (block).
pub fn fqi_q(s: &QSamples, opts: LearnOptions, progress: impl FnMut(usize)) -> Learned {
    let member: Vec<usize> = s.choice.iter().map(|&c| usize::from(c)).collect();
    let mut t = Targets::new(Blocks { s }, &s.phi, &s.reward, &s.discount, member, opts);
    iterate(opts, s.blocks * s.phi.ncols(), progress, |w| t.step(w))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::learn::Ridge;
    use rand::{Rng, SeedableRng};

    fn random(rng: &mut impl Rng, n: usize, f: usize) -> DMatrix<f64> {
        DMatrix::from_fn(n, f, |_, _| rng.gen_range(-1.0..1.0))
    }

    /// The regression the statistics stand for, done directly: targets
    /// `r + d · max_c x_ic · w` regressed on each block's rows.
    fn direct(
        phi: &DMatrix<f64>,
        member: &[usize],
        y: &DVector<f64>,
        blocks: usize,
        opts: LearnOptions,
    ) -> DVector<f64> {
        let f = phi.ncols();
        let mut w = DVector::zeros(blocks * f);
        for b in 0..blocks {
            let rows: Vec<usize> = (0..member.len()).filter(|&i| member[i] == b).collect();
            let p = phi.select_rows(rows.iter());
            let yb = DVector::from_iterator(rows.len(), rows.iter().map(|&i| y[i]));
            let (wb, _) =
                Regressor::new(&p, opts.ridge).fit_moments(&p.tr_mul(&yb), yb.norm_squared());
            w.rows_mut(b * f, f).copy_from(&wb);
        }
        w
    }

    /// Over a sequence of weights that flips some greedy children and most of them (both
    /// the rank-one corrections and the rebuild), every step equals the direct regression
    /// of the targets, in both forms, to rounding.
    #[test]
    fn kept_statistics_give_the_direct_regression() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let (n, f) = (400, 6);
        let reward = DVector::from_fn(n, |_, _| rng.gen_range(-1.0..1.0));
        let discount = DVector::from_fn(n, |i, _| [0.0, 1.0, 0.9][i % 3]);
        let opts = LearnOptions::fqi(8);
        let v = VSamples {
            phi: random(&mut rng, n, f),
            left: random(&mut rng, n, f),
            right: random(&mut rng, n, f),
            reward: reward.clone(),
            discount: discount.clone(),
        };
        let q = QSamples {
            phi: random(&mut rng, n, f),
            choice: (0..n).map(|i| (i % 2) as u8).collect(),
            next: random(&mut rng, n, f),
            reward,
            discount,
            blocks: 2,
        };
        let base = DVector::from_fn(2 * f, |_, _| rng.gen_range(-1.0..1.0));
        // Small moves (a few flips each), then a jump (most of them).
        let mut ws: Vec<DVector<f64>> = (0..6)
            .map(|_| &base + DVector::from_fn(2 * f, |_, _| rng.gen_range(-0.05..0.05)))
            .collect();
        ws.push(-&base * 3.0);
        let greedy = |w: &DVector<f64>| -> Vec<bool> {
            let d = (&v.left - &v.right) * w.rows(0, f);
            d.iter().map(|x| *x > 0.0).collect()
        };
        let flips: Vec<usize> = ws
            .windows(2)
            .map(|p| {
                greedy(&p[0])
                    .iter()
                    .zip(greedy(&p[1]))
                    .filter(|(a, b)| **a != *b)
                    .count()
            })
            .collect();
        assert!(flips[..5].iter().all(|&k| k > 0 && k <= n / 8), "{flips:?}");
        assert!(flips[5] > n / 8, "{flips:?}");
        let close = |a: &DVector<f64>, b: &DVector<f64>| {
            assert!((a - b).amax() <= 1e-9 * (1.0 + b.amax()), "{a} vs {b}");
        };
        let mut tv = Targets::new(
            Children::new(&v),
            &v.phi,
            &v.reward,
            &v.discount,
            vec![0; n],
            opts,
        );
        let member: Vec<usize> = q.choice.iter().map(|&c| usize::from(c)).collect();
        let mut tq = Targets::new(
            Blocks { s: &q },
            &q.phi,
            &q.reward,
            &q.discount,
            member.clone(),
            opts,
        );
        for w in &ws {
            let wv = w.rows(0, f).into_owned();
            let y = DVector::from_fn(n, |i, _| {
                v.reward[i]
                    + v.discount[i]
                        * v.left
                            .row(i)
                            .dot(&wv.transpose())
                            .max(v.right.row(i).dot(&wv.transpose()))
            });
            close(&tv.step(&wv).0, &direct(&v.phi, &vec![0; n], &y, 1, opts));
            let y = DVector::from_fn(n, |i, _| {
                let qc = |c: usize| q.next.row(i).dot(&w.rows(c * f, f).transpose());
                q.reward[i] + q.discount[i] * qc(0).max(qc(1))
            });
            close(&tq.step(w).0, &direct(&q.phi, &member, &y, 2, opts));
        }
        // The fixed rule too.
        let fixed = LearnOptions {
            ridge: Ridge::Fixed(1e-3),
            ..opts
        };
        let mut t = Targets::new(
            Blocks { s: &q },
            &q.phi,
            &q.reward,
            &q.discount,
            member.clone(),
            fixed,
        );
        let y = DVector::from_fn(n, |i, _| {
            let qc = |c: usize| q.next.row(i).dot(&base.rows(c * f, f).transpose());
            q.reward[i] + q.discount[i] * qc(0).max(qc(1))
        });
        close(&t.step(&base).0, &direct(&q.phi, &member, &y, 2, fixed));
    }
}
