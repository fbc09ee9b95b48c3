//! A check of a controller learned from logs, before it runs on the plant: the controller in
//! closed loop with a linear model of the logs themselves.
//!
//! A controller trained on a user's logs cannot be validated on the plant, as the built-in
//! plants' are (`select::validate`), and a round of the improvement loop can make one that
//! falls at once (the README's table: a policy of the wrong sign, pushing with ±40 N the way
//! the pendulum leans). Near its operating point a plant is close to linear, and a controller
//! of the wrong sign, or one that drives the state away, does so on the linear model too. So
//! the logged transitions are fitted by least squares, s′ = A s + B u + c, and the controller
//! is run on that model from the logs' own episode starts, each step's noise a residual of the
//! fit drawn at random (so the model's noise is the logs' own, model error included). Both the
//! fit and the starts are those within a standard deviation of the logged states' mean in
//! every coordinate: the plant near its operating point, where it is near linear, and starts
//! it can recover from (from a random start at a wall, as the double integrator's can be,
//! every controller leaves). The fit needs logs that vary the action independently of the
//! state ([`MIN_INDEPENDENT`]); a fixed controller's log alone gets no check rather than a
//! wrong one. An episode *holds* if the state stays within the range of the logged states
//! (where the plant was seen alive) for every step. It is a check, not a proof: a controller
//! that holds here can still fail on the plant, and the model is only as good as its fit
//! (R², printed).
use std::fmt;

use anyhow::{bail, Result};
use nalgebra::{DMatrix, DVector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::data::{code_values, Transition};
use crate::eval::f64_controller;
use crate::model::Model;
use crate::plant::ActionVariable;

/// Episodes of the check.
pub const PREFLIGHT_EPISODES: usize = 20;
/// Steps of each episode of the check.
pub const PREFLIGHT_STEPS: usize = 1000;
/// The least share of each action's logged variance that must not be a linear function of
/// the state, for its effect to be fitted.
pub const MIN_INDEPENDENT: f64 = 0.1;

/// The least-squares fit s′ = A s + B u + c of logged transitions, and its residuals.
#[derive(Clone, Debug)]
pub struct LinearModel {
    /// (A B c), one row per state coordinate.
    pub coefficients: DMatrix<f64>,
    /// R² of each state coordinate's fit.
    pub r2: Vec<f64>,
    residuals: Vec<DVector<f64>>,
}

fn regressors<'a>(state: &'a [f64], action: &'a [f64]) -> impl Iterator<Item = f64> + 'a {
    state
        .iter()
        .chain(action.iter())
        .copied()
        .chain(std::iter::once(1.0))
}

impl LinearModel {
    /// Fit every transition (the last step before a fall too: it is the plant's dynamics).
    pub fn fit(transitions: &[&Transition], actions: &[ActionVariable]) -> Result<Self> {
        let Some(first) = transitions.first() else {
            bail!("no transitions to fit a linear model to");
        };
        let (d, m) = (first.state.len(), actions.len());
        let p = d + m + 1;
        if transitions.len() < 2 * p {
            bail!(
                "{} transitions are too few for a linear model of {d} states and {m} actions",
                transitions.len()
            );
        }
        let n = transitions.len();
        let mut x = DMatrix::zeros(n, p);
        let mut y = DMatrix::zeros(n, d);
        for (i, t) in transitions.iter().enumerate() {
            let u = code_values(actions, &t.codes);
            for (j, v) in regressors(&t.state, &u).enumerate() {
                x[(i, j)] = v;
            }
            for (j, v) in t.next.iter().enumerate() {
                y[(i, j)] = *v;
            }
        }
        // An action's effect can be told from the state's only as far as the logs vary it
        // independently of the state: not in a log of a fixed controller alone, whose action
        // is (all but) a function of the state, so that any split of its effect between A
        // and B fits as well.
        let state_and_offset: Vec<usize> = (0..d).chain(std::iter::once(p - 1)).collect();
        let with_offset = x.select_columns(&state_and_offset);
        let svd = with_offset.clone().svd(true, true);
        for k in 0..m {
            let u = x.column(d + k).clone_owned();
            let mean = u.mean();
            let spread: f64 = u.iter().map(|v| (v - mean).powi(2)).sum();
            let independent = match svd.solve(&u, 1e-12) {
                Ok(g) if spread > 0.0 => (&u - &with_offset * g).norm_squared() / spread,
                _ => 0.0,
            };
            if independent < MIN_INDEPENDENT {
                bail!(
                    "the logs do not vary action {} independently of the states ({:.1} % of its \
                     variance is not a linear function of the state; {:.0} % needed), so its \
                     effect cannot be fitted",
                    k + 1,
                    100.0 * independent,
                    100.0 * MIN_INDEPENDENT
                );
            }
        }
        let solved = x.clone().svd(true, true).solve(&y, 1e-12);
        let Ok(beta) = solved else {
            bail!("the linear model's least squares cannot be solved");
        };
        let fitted = &x * &beta;
        let r2 = (0..d)
            .map(|j| {
                let col = y.column(j);
                let mean = col.mean();
                let total: f64 = col.iter().map(|v| (v - mean).powi(2)).sum();
                let resid = (col - fitted.column(j)).norm_squared();
                if total > 0.0 {
                    1.0 - resid / total
                } else {
                    1.0
                }
            })
            .collect();
        let residuals = (0..n)
            .map(|i| (y.row(i) - fitted.row(i)).transpose())
            .collect();
        Ok(LinearModel {
            coefficients: beta.transpose(),
            r2,
            residuals,
        })
    }

    /// The model's next state for `state` and `action`, plus one residual drawn by `rng`.
    pub fn step(&self, state: &[f64], action: &[f64], rng: &mut ChaCha8Rng) -> Vec<f64> {
        let z = DVector::from_iterator(self.coefficients.ncols(), regressors(state, action));
        let noise = &self.residuals[rng.gen_range(0..self.residuals.len())];
        (&self.coefficients * z + noise).iter().copied().collect()
    }
}

/// What the check found.
#[derive(Clone, Debug, PartialEq)]
pub struct Preflight {
    /// R² of the linear model's fit, per state coordinate.
    pub r2: Vec<f64>,
    /// Episodes run.
    pub episodes: usize,
    /// Episodes that stayed within the logged range for every step.
    pub held: usize,
    /// Mean steps of the episodes that left the range, before they left (0 if none did).
    pub left_after: f64,
    /// Steps an episode runs.
    pub steps: usize,
}

impl Preflight {
    /// Whether every episode held.
    pub fn passed(&self) -> bool {
        self.held == self.episodes
    }
}

impl fmt::Display for Preflight {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let r2: Vec<String> = self.r2.iter().map(|r| format!("{r:.3}")).collect();
        let model = format!(
            "on a linear model of the logs (s' = A s + B u + c, R² {} per state)",
            r2.join(", ")
        );
        if self.passed() {
            write!(
                f,
                "pre-flight check {model}: the controller keeps the state within the logged range in all {} episodes of {} steps",
                self.episodes, self.steps
            )
        } else {
            write!(
                f,
                "warning: pre-flight check {model}: the controller leaves the logged range in {} of {} episodes, after {:.0} steps on average; it may well fall on the plant: log more episodes (random ones, or exploring with a controller that held) and train again",
                self.episodes - self.held,
                self.episodes,
                self.left_after
            )
        }
    }
}

/// The check of `model` against `logs` (each log's transitions in order: an episode starts
/// where a state is not the previous transition's next state), seeded by `seed`.
///
/// The linear model is fitted to the first of these whose actions vary independently of
/// the states ([`MIN_INDEPENDENT`]): the transitions near the operating point, every
/// transition, the first log's near it, the first log's. (Where a log of a good controller's
/// long runs outnumbers the random one, only the random one shows what the action does.)
pub fn preflight<'a>(model: &Model, logs: &'a [Vec<Transition>], seed: u64) -> Result<Preflight> {
    let transitions: Vec<&'a Transition> = logs.iter().flatten().collect();
    let transitions = transitions.as_slice();
    let Some(first) = transitions.first() else {
        bail!("no transitions to check the controller on");
    };
    let d = first.state.len();
    let mut range = vec![(f64::INFINITY, f64::NEG_INFINITY); d];
    for t in transitions {
        for (r, v) in range.iter_mut().zip(&t.state) {
            *r = (r.0.min(*v), r.1.max(*v));
        }
    }
    // Near the operating point: within a standard deviation of the logged states' mean in
    // every coordinate.
    let n = transitions.len() as f64;
    let mean: Vec<f64> = (0..d)
        .map(|j| transitions.iter().map(|t| t.state[j]).sum::<f64>() / n)
        .collect();
    let sd: Vec<f64> = (0..d)
        .map(|j| {
            let v = transitions
                .iter()
                .map(|t| (t.state[j] - mean[j]).powi(2))
                .sum::<f64>()
                / n;
            v.sqrt()
        })
        .collect();
    let is_near = |s: &[f64]| (0..d).all(|j| (s[j] - mean[j]).abs() <= sd[j]);
    let near = |ts: &[&'a Transition]| -> Vec<&'a Transition> {
        ts.iter().copied().filter(|t| is_near(&t.state)).collect()
    };
    let first_log: Vec<&Transition> = logs.first().into_iter().flatten().collect();
    let first_log = first_log.as_slice();
    let fit = |ts: &[&Transition]| LinearModel::fit(ts, &model.actions);
    let linear = fit(&near(transitions))
        .or_else(|_| fit(transitions))
        .or_else(|_| fit(&near(first_log)))
        .or_else(|e| fit(first_log).map_err(|_| e))?;
    // The logs' episode starts near the operating point (all of them if none is).
    let all_starts: Vec<&[f64]> = transitions
        .iter()
        .enumerate()
        .filter(|(i, t)| *i == 0 || transitions[i - 1].next != t.state)
        .map(|(_, t)| t.state.as_slice())
        .collect();
    let near_starts: Vec<&[f64]> = all_starts.iter().copied().filter(|s| is_near(s)).collect();
    let starts = if near_starts.is_empty() {
        all_starts
    } else {
        near_starts
    };
    let policy = model.compile()?;
    let controller = f64_controller(&policy, &model.actions);
    let inside = |s: &[f64]| s.iter().zip(&range).all(|(v, r)| *v >= r.0 && *v <= r.1);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (mut held, mut left_steps) = (0, 0);
    for _ in 0..PREFLIGHT_EPISODES {
        let mut s = starts[rng.gen_range(0..starts.len())].to_vec();
        let mut steps = 0;
        while steps < PREFLIGHT_STEPS {
            s = linear.step(&s, &controller(&s), &mut rng);
            if !inside(&s) {
                break;
            }
            steps += 1;
        }
        if steps == PREFLIGHT_STEPS {
            held += 1;
        } else {
            left_steps += steps;
        }
    }
    let left = PREFLIGHT_EPISODES - held;
    Ok(Preflight {
        r2: linear.r2,
        episodes: PREFLIGHT_EPISODES,
        held,
        left_after: if left > 0 {
            left_steps as f64 / left as f64
        } else {
            0.0
        },
        steps: PREFLIGHT_STEPS,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::collect_random;
    use crate::import::{spec_for_domain, train_spec, PlantSpec};
    use crate::plant::Domain;
    use crate::study::reference::linearise;
    use crate::train::FeatureSet;
    use std::path::{Path, PathBuf};

    /// A log as the fit takes it.
    fn refs(log: &[Transition]) -> Vec<&Transition> {
        log.iter().collect()
    }

    /// The double integrator is linear and noise-free: the fit is its linearisation, with
    /// no offset and no residual.
    #[test]
    fn the_model_of_a_linear_plant_is_its_linearisation() {
        let plant = Domain::DoubleIntegrator.plant();
        let log = collect_random(plant.as_ref(), 20, 1);
        let fit = LinearModel::fit(&refs(&log), &plant.action_variables()).unwrap();
        let (a, b) = linearise(plant.as_ref());
        for i in 0..2 {
            for j in 0..2 {
                assert!(
                    (fit.coefficients[(i, j)] - a[(i, j)]).abs() < 1e-9,
                    "{fit:?}"
                );
            }
            assert!(
                (fit.coefficients[(i, 2)] - b[(i, 0)]).abs() < 1e-9,
                "{fit:?}"
            );
            assert!(fit.coefficients[(i, 3)].abs() < 1e-9, "{fit:?}");
            assert!(fit.r2[i] > 1.0 - 1e-12, "{fit:?}");
        }
        let few = LinearModel::fit(&refs(&log[..7]), &plant.action_variables());
        assert!(few.unwrap_err().to_string().contains("too few"));
        // A log whose action never changes, or follows a fixed linear law of the state (up to
        // the code grid), cannot show what the action does.
        let vars = plant.action_variables();
        let mut same = log.clone();
        same.iter_mut().for_each(|t| t.codes = vec![3]);
        let e = LinearModel::fit(&refs(&same), &vars)
            .unwrap_err()
            .to_string();
        assert!(e.contains("do not vary action 1 independently"), "{e}");
        let mut law = log.clone();
        for t in &mut law {
            let u = (-0.5 * t.state[0] - 0.7 * t.state[1]).clamp(-1.0, 1.0);
            t.codes = vec![vars[0].nearest_code(u).unwrap()];
        }
        let e = LinearModel::fit(&refs(&law), &vars)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("% of its variance is not a linear function"),
            "{e}"
        );
    }

    /// The loop's first round (10 random pendulum episodes, seed 2; it balances every test
    /// episode of the plant) passes; the same model with its weights negated, which pushes
    /// the way the pendulum leans, is flagged within a few steps.
    #[test]
    fn a_controller_that_pushes_the_pendulum_over_is_flagged() {
        let plant = Domain::Pendulum.plant();
        let log = collect_random(plant.as_ref(), 10, 2);
        let text =
            spec_for_domain(Domain::Pendulum, plant.as_ref(), &log, FeatureSet::Full).unwrap();
        let spec = PlantSpec::parse(&text, Path::new("s.toml")).unwrap();
        let paths = [PathBuf::from("r1.csv")];
        let model = train_spec(
            &spec,
            vec![log.clone()],
            &paths,
            Path::new("s.toml"),
            |_| {},
        )
        .unwrap();
        let logs = [log];
        let good = preflight(&model, &logs, 1).unwrap();
        assert!(good.passed(), "{good}");
        assert!(good.to_string().starts_with("pre-flight check"), "{good}");
        let mut wrong = model.clone();
        wrong.weights.iter_mut().for_each(|w| *w = -*w);
        let bad = preflight(&wrong, &logs, 1).unwrap();
        assert_eq!(bad.held, 0, "{bad}");
        assert!(bad.left_after < 20.0, "{bad}");
        assert!(bad.to_string().starts_with("warning: "), "{bad}");
        assert_eq!(preflight(&model, &logs, 1).unwrap(), good, "seeded");
    }
}
