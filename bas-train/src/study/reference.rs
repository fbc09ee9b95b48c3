//! References a control engineer would put beside the learning curves: discounted LQR on the
//! double integrator (spec 2.7), and tuned linear state feedback on the pendulum and the
//! bicycle (LQR on the linearised plant as the start, then a search over the gains for the
//! best total reward). They act in continuous values, clipped to the action ranges, so they
//! show what a linear controller can do, not what fits an 8-bit grid.
use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;
use serde::Serialize;

use crate::eval::{evaluate, EvalReport};
use crate::plant::{Domain, Plant};

/// A linear state feedback u = clip(-K s).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LinearFeedback {
    /// Gain, one row per action variable.
    pub gain: Vec<Vec<f64>>,
    /// Action ranges (min, max).
    pub ranges: Vec<(f64, f64)>,
}

impl LinearFeedback {
    /// The action for a state.
    pub fn act(&self, s: &[f64]) -> Vec<f64> {
        self.gain
            .iter()
            .zip(&self.ranges)
            .map(|(k, (lo, hi))| {
                (-k.iter().zip(s).map(|(a, b)| a * b).sum::<f64>()).clamp(*lo, *hi)
            })
            .collect()
    }
}

/// Discounted discrete-time LQR: minimises Σ γ^t (sᵀQs + uᵀRu) for s' = A s + B u.
/// Returns K with u = -K s (Riccati iteration to convergence).
pub fn lqr(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    gamma: f64,
) -> DMatrix<f64> {
    let mut p = q.clone();
    let mut k = DMatrix::zeros(b.ncols(), a.nrows());
    for _ in 0..100_000 {
        let g = r + gamma * b.transpose() * &p * b;
        let Some(gi) = g.try_inverse() else { break };
        k = gamma * &gi * b.transpose() * &p * a;
        let p_new = q + gamma * a.transpose() * &p * a - gamma * a.transpose() * &p * b * &k;
        let delta = (&p_new - &p).amax();
        p = p_new;
        if delta < 1e-13 {
            break;
        }
    }
    k
}

/// Central-difference Jacobian of `f` at 0 (an `n`-vector function of `dim` inputs), with
/// step `h(j)` for input j.
fn jacobian(
    n: usize,
    dim: usize,
    h: impl Fn(usize) -> f64,
    f: impl Fn(&[f64]) -> Vec<f64>,
) -> DMatrix<f64> {
    let mut out = DMatrix::zeros(n, dim);
    for j in 0..dim {
        let (mut xp, mut xm) = (vec![0.0; dim], vec![0.0; dim]);
        xp[j] = h(j);
        xm[j] = -h(j);
        let (fp, fm) = (f(&xp), f(&xm));
        for i in 0..n {
            out[(i, j)] = (fp[i] - fm[i]) / (2.0 * h(j));
        }
    }
    out
}

/// Jacobians of the plant's noise-free step at the origin (central differences).
pub fn linearise(plant: &dyn Plant) -> (DMatrix<f64>, DMatrix<f64>) {
    let n = plant.state_names().len();
    let vars = plant.action_variables();
    let (zero_s, zero_a) = (vec![0.0; n], vec![0.0; vars.len()]);
    let a = jacobian(n, n, |_| 1e-6, |s| plant.nominal_next(s, &zero_a));
    let b = jacobian(
        n,
        vars.len(),
        |j| vars[j].max.abs().max(1e-3) * 1e-4,
        |u| plant.nominal_next(&zero_s, u),
    );
    (a, b)
}

fn to_rows(k: &DMatrix<f64>) -> Vec<Vec<f64>> {
    (0..k.nrows())
        .map(|i| k.row(i).iter().copied().collect())
        .collect()
}

/// The reference controller for a domain, and how it was made.
pub struct Reference {
    /// The feedback law.
    pub law: LinearFeedback,
    /// One line saying what it is.
    pub label: String,
}

fn score(plant: &dyn Plant, law: &LinearFeedback, episodes: usize, seed: u64) -> f64 {
    let ctl = |s: &[f64]| law.act(s);
    evaluate(plant, &ctl, episodes, seed).mean_return
}

/// Coordinate search over the gains (multiplicative steps), maximising the mean total reward
/// of `episodes` tuning episodes (seeded apart from the test episodes).
fn tune(
    plant: &dyn Plant,
    mut law: LinearFeedback,
    episodes: usize,
    rounds: usize,
) -> LinearFeedback {
    let mut best = score(plant, &law, episodes, 9_999);
    for round in 0..rounds {
        let spread = 2.0f64.powf(1.0 / (round + 1) as f64);
        for i in 0..law.gain.len() {
            for j in 0..law.gain[i].len() {
                let factors = [1.0 / spread, spread, -1.0, 0.0];
                let tries: Vec<(f64, LinearFeedback)> = factors
                    .par_iter()
                    .map(|f| {
                        let mut cand = law.clone();
                        cand.gain[i][j] *= f;
                        if *f == 0.0 {
                            cand.gain[i][j] = 0.0;
                        }
                        (score(plant, &cand, episodes, 9_999), cand)
                    })
                    .collect();
                for (v, cand) in tries {
                    if v > best {
                        best = v;
                        law = cand;
                    }
                }
            }
        }
    }
    law
}

/// The domain's reference: LQR (double integrator, exact) or tuned linear feedback.
pub fn reference(domain: Domain, plant: &dyn Plant) -> Reference {
    let ranges: Vec<(f64, f64)> = plant
        .action_variables()
        .iter()
        .map(|v| (v.min, v.max))
        .collect();
    let (a, b) = linearise(plant);
    // LQR with diagonal costs on the linearisation, then tuned on the plant itself.
    let tuned_lqr = |q: &[f64], r: &[f64], gamma: f64, episodes: usize, rounds: usize| {
        let q = DMatrix::from_diagonal(&DVector::from_vec(q.to_vec()));
        let r = DMatrix::from_diagonal(&DVector::from_vec(r.to_vec()));
        let k = lqr(&a, &b, &q, &r, gamma);
        let law = LinearFeedback {
            gain: to_rows(&k),
            ranges: ranges.clone(),
        };
        tune(plant, law, episodes, rounds)
    };
    match domain {
        Domain::DoubleIntegrator => {
            let q = DMatrix::from_diagonal(&DVector::from_vec(vec![1.0, 0.0]));
            let r = DMatrix::identity(1, 1);
            let k = lqr(&a, &b, &q, &r, plant.gamma());
            Reference {
                label: format!("discounted LQR, K = ({:.6}, {:.6})", k[(0, 0)], k[(0, 1)]),
                law: LinearFeedback {
                    gain: to_rows(&k),
                    ranges: ranges.clone(),
                },
            }
        }
        Domain::Pendulum => {
            // Start from LQR on the linearisation (angle cost, force cost as in the reward).
            let law = tuned_lqr(&[1.0, 0.0], &[1.0 / 2500.0], plant.gamma(), 6, 4);
            Reference {
                label: format!(
                    "tuned linear state feedback, u = {:.1} θ + {:.1} θ̇",
                    -law.gain[0][0], -law.gain[0][1]
                ),
                law,
            }
        }
        Domain::Bicycle => {
            let law = tuned_lqr(
                &[0.0, 0.0, 1.0, 0.0],
                &[1.0 / 4.0, 1.0 / 0.0004],
                plant.gamma().max(0.99),
                3,
                2,
            );
            Reference {
                label: "tuned linear state feedback (from LQR on the linearised bicycle)".into(),
                law,
            }
        }
    }
}

/// Evaluate a reference like any controller.
pub fn evaluate_reference(
    plant: &dyn Plant,
    r: &Reference,
    episodes: usize,
    seed: u64,
) -> EvalReport {
    let ctl = |s: &[f64]| r.law.act(s);
    evaluate(plant, &ctl, episodes, seed)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Spec 2.7: K = (0.687328, 1.160282), and the 200-step total from (1, 0) is -3.3730.
    #[test]
    fn double_integrator_lqr_matches_the_spec() {
        let plant = Domain::DoubleIntegrator.plant();
        let r = reference(Domain::DoubleIntegrator, plant.as_ref());
        assert!(
            (r.law.gain[0][0] - 0.687328).abs() < 1e-5,
            "{:?}",
            r.law.gain
        );
        assert!(
            (r.law.gain[0][1] - 1.160282).abs() < 1e-5,
            "{:?}",
            r.law.gain
        );
        let e = evaluate_reference(plant.as_ref(), &r, 1, 0);
        assert!((e.mean_return - -3.3730).abs() < 1e-3, "{}", e.mean_return);
    }
}
