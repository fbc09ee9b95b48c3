//! Online LSPI in the tree (thesis 5.6: "the learner can interact directly with the tree in
//! an online fashion, making binary decisions at each level"; Buşoniu et al. 2010).
//!
//! The learner drives the plant itself. Every transition becomes its tree samples at once,
//! added to the LSTD statistics; every K transitions the policy is improved: each sample's
//! greedy next is re-evaluated under the current weights (a rank-one correction of the
//! statistics where it changed) and w = (A + λI)⁻¹ b, one policy-iteration step on every
//! sample so far. (Buşoniu et al. keep each sample's next as it was when the sample came;
//! measured here, that left every pendulum controller of seeds 1–3 falling within 11 steps:
//! the random stretch's samples stayed evaluated under the first policy.) Policy iteration
//! need not converge, so the controller, the one that explores and the one returned, is the
//! recent iterate that the policy improvement theorem promises most, not simply the last.
//! Exploration is per level of the tree: at each binary decision, with probability ε a
//! random child, otherwise the better one, ε decaying from fully random. The feature map
//! (its principal component and grid) is fitted to the states of the first, purely random
//! stretch, whose episodes are the plant's random-collection ones; later episodes end at a
//! fall or at the test horizon.
//!
//! With the project's map (`--features full`, online-lspi's default) the learner explores
//! with the thesis's map and, at the end of the budget, fits the project's map to every
//! transition it gathered by BAS-FQI (`project_map`): the narrow map's LSTD fixed
//! point is not safe off-policy, its early-stopped fitted iteration is.
use anyhow::{bail, Result};
use nalgebra::{DMatrix, DVector};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::data::{code_values, has_mirror_images, mirror, random_codes, Transition};
use crate::explore::{explore_search, left_better};
use crate::learn::{self, Learned};
use crate::model::{Model, Provenance};
use crate::plant::{Domain, Plant};
use crate::train::{
    calibration_sample, skeleton, thesis_features, FeatureSet, Formulation, TrainConfig,
};
use crate::tree;
use bas_embedded::AnyPolicyF64;

mod project_map;
use project_map::fit_project_map;

/// How the online learner interacts with the plant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OnlineOptions {
    /// The interaction budget: plant steps in all, over every episode.
    pub steps: usize,
    /// At most this many episodes (each ends at a fall or at the plant's test horizon).
    pub episodes: Option<usize>,
    /// Steps of purely random interaction before learning starts (their states fit the
    /// feature map; their transitions are the first samples).
    pub warmup: usize,
    /// Transitions between two policy improvements (K).
    pub improve_every: usize,
    /// Steps after the warm-up in which the exploration probability halves.
    pub explore_half_life: usize,
    /// The exploration probability it decays to.
    pub explore_min: f64,
    /// The ridge of the LSTD solves, relative to the mean eigenvalue of ΦᵀΦ.
    pub delta: f64,
}

impl OnlineOptions {
    /// The defaults for a budget of `steps`: the first 30 % purely random, then ε halving
    /// every 30 % of the budget (from 1 to 0.2 at the end of it, never below 1 %), an
    /// improvement every 20 transitions, a ridge of 10⁻⁷ of ΦᵀΦ's mean eigenvalue.
    ///
    /// Measured while choosing them (pendulum thesis features, 10,000 steps, seeds 1–5,
    /// fixed point, 20 test episodes): a random stretch of 10 % gave 2,428–2,666, of 30 %
    /// 2,821–2,856 (50 %: 2,791–2,853); ε halving every 10 % instead of 30 % lost 50 on
    /// average; a ridge of 10⁻⁴ (the batch learner's order at 1,000 transitions) let two
    /// seeds in three fall at once, 10⁻⁶ to 10⁻⁹ all balanced; an improvement every 100
    /// transitions instead of 20 gave 2,405–2,645.
    pub fn for_steps(steps: usize) -> OnlineOptions {
        let part = (steps * 3 / 10).max(1);
        OnlineOptions {
            steps,
            episodes: None,
            warmup: part,
            improve_every: 20,
            explore_half_life: part,
            explore_min: 0.01,
            delta: 1e-7,
        }
    }

    /// The exploration probability at step `t` (counted from the first step).
    pub fn epsilon(&self, t: usize) -> f64 {
        if t < self.warmup {
            return 1.0;
        }
        let k = (t - self.warmup) as f64 / self.explore_half_life.max(1) as f64;
        0.5f64.powf(k).max(self.explore_min)
    }
}

/// One tree sample: its features (placed in weight block `block`), the two candidates for
/// its next (each a feature row and the block it multiplies), reward and discount.
struct Sample {
    phi: DVector<f64>,
    block: usize,
    cand: [(DVector<f64>, usize); 2],
    reward: f64,
    discount: f64,
    /// The candidate the current policy picks.
    pick: usize,
}

impl Sample {
    /// A non-terminal leaf: its nexts are the root's children of s′ (discount γ; an internal
    /// node's is 1, a terminal leaf's 0).
    fn is_open_leaf(&self) -> bool {
        self.discount > 0.0 && self.discount < 1.0
    }
}

/// The LSTD statistics of every sample so far, `A = P − G`, `b`: P = Σ φφᵀ and b = Σ r φ grow
/// with the samples; G = Σ d φ xᵀ follows each sample's greedy next x, re-evaluated for every
/// sample at every improvement (a rank-one correction where the pick changed).
struct Lstd {
    samples: Vec<Sample>,
    /// The indices of the samples that are [`Sample::is_open_leaf`].
    leaves: Vec<usize>,
    f: usize,
    p: DMatrix<f64>,
    g: DMatrix<f64>,
    b: DVector<f64>,
    formulation: Formulation,
}

impl Lstd {
    fn new(f: usize, formulation: Formulation) -> Lstd {
        let n = f * if formulation == Formulation::Q { 2 } else { 1 };
        Lstd {
            samples: Vec::new(),
            leaves: Vec::new(),
            f,
            p: DMatrix::zeros(n, n),
            g: DMatrix::zeros(n, n),
            b: DVector::zeros(n),
            formulation,
        }
    }

    /// The value of sample `s`'s candidate `c` under w.
    fn value(f: usize, s: &Sample, c: usize, w: &DVector<f64>) -> f64 {
        let (row, block) = &s.cand[c];
        row.dot(&w.rows(block * f, f))
    }

    /// The first candidate only where strictly better: ties go right, or to "increase".
    fn greedy(f: usize, s: &Sample, w: &DVector<f64>) -> usize {
        usize::from(Self::value(f, s, 0, w) <= Self::value(f, s, 1, w))
    }

    /// Add (sign 1) or remove (−1) sample `s`'s pick from G.
    fn g_update(g: &mut DMatrix<f64>, f: usize, s: &Sample, sign: f64) {
        let (row, block) = &s.cand[s.pick];
        g.view_mut((s.block * f, block * f), (f, f))
            .ger(sign * s.discount, &s.phi, row, 1.0);
    }

    /// Add a transition's tree samples, each picking its greedy next under `w`.
    fn add(
        &mut self,
        policy: &AnyPolicyF64,
        t: &Transition,
        gamma: f64,
        w: &DVector<f64>,
    ) -> Result<()> {
        let one = std::slice::from_ref(t);
        let mut fresh = Vec::new();
        match self.formulation {
            Formulation::V => {
                let s = tree::v_samples(policy, one, gamma)?;
                for i in 0..s.phi.nrows() {
                    fresh.push(Sample {
                        phi: s.phi.row(i).transpose(),
                        block: 0,
                        cand: [
                            (s.left.row(i).transpose(), 0),
                            (s.right.row(i).transpose(), 0),
                        ],
                        reward: s.reward[i],
                        discount: s.discount[i],
                        pick: 1,
                    });
                }
            }
            Formulation::Q => {
                let s = tree::q_samples(policy, one, gamma)?;
                for i in 0..s.phi.nrows() {
                    let next = s.next.row(i).transpose();
                    fresh.push(Sample {
                        phi: s.phi.row(i).transpose(),
                        block: usize::from(s.choice[i]),
                        cand: [(next.clone(), 0), (next, 1)],
                        reward: s.reward[i],
                        discount: s.discount[i],
                        pick: 1,
                    });
                }
            }
        }
        let f = self.f;
        for mut s in fresh {
            s.pick = Self::greedy(f, &s, w);
            let o = s.block * f;
            self.p
                .view_mut((o, o), (f, f))
                .ger(1.0, &s.phi, &s.phi, 1.0);
            self.b.rows_mut(o, f).axpy(s.reward, &s.phi, 1.0);
            Self::g_update(&mut self.g, f, &s, 1.0);
            if s.is_open_leaf() {
                self.leaves.push(self.samples.len());
            }
            self.samples.push(s);
        }
        Ok(())
    }

    /// Re-evaluate every sample's pick under w.
    fn repick(&mut self, w: &DVector<f64>) {
        let f = self.f;
        for s in &mut self.samples {
            let pick = Self::greedy(f, s, w);
            if pick != s.pick {
                Self::g_update(&mut self.g, f, s, -1.0);
                s.pick = pick;
                Self::g_update(&mut self.g, f, s, 1.0);
            }
        }
    }

    /// max_c Q̂_w(s′, c) at leaf sample `i`'s next state s′ (V̂_w(s′)).
    fn next_value(&self, i: usize, w: &DVector<f64>) -> f64 {
        let s = &self.samples[i];
        Self::value(self.f, s, 0, w).max(Self::value(self.f, s, 1, w))
    }

    /// `(P − G + λI)⁻¹ b` with λ = `delta` times P's mean eigenvalue.
    fn solve(&self, delta: f64) -> DVector<f64> {
        let n = self.p.nrows();
        let scale = (self.p.trace() / n.max(1) as f64).max(1e-12);
        let mut a = &self.p - &self.g;
        for i in 0..n {
            a[(i, i)] += delta * scale;
        }
        learn::solve(&a, &self.b, 1e-6).0
    }
}

/// How many of policy iteration's latest iterates the controller is chosen from: twice the
/// longest cycle measured (3).
const RECENT: usize = 6;

/// Policy iteration's last [`RECENT`] iterates (newest last) and the choice among them.
///
/// On a narrow map policy iteration need not converge: with `--features full` the pendulum's
/// iterates cycled with period 3 (seeds 1, 2, 4: one of the three balances, 2,827–2,947;
/// one falls at once, its evaluation's values negative where every reward is ≥ 0; one
/// falls within 13 steps), and the controller was whichever the budget ended on, on four
/// seeds of five one that falls. The controller is the recent iterate w whose greedy
/// policy the policy improvement theorem promises most: the largest mean over the samples'
/// next states of max_c Q̂_w(s′, c) (w is the evaluation of the policy before it; greedy in
/// w, the next policy earns at least that, were the evaluation exact). In each measured
/// cycle that was the one that balances.
#[derive(Default)]
struct Recent(Vec<Iterate>);

/// One iterate and its sum of [`Lstd::next_value`] over the first `seen` leaves (the sum is
/// brought up to date as samples come, in their order, so it equals a pass over all of them).
struct Iterate {
    w: DVector<f64>,
    sum: f64,
    seen: usize,
}

impl Recent {
    fn push(&mut self, w: DVector<f64>) {
        if self.0.len() == RECENT {
            self.0.remove(0);
        }
        self.0.push(Iterate {
            w,
            sum: 0.0,
            seen: 0,
        });
    }

    /// The iterate with the largest improved value on every sample so far, the mean of
    /// [`Lstd::next_value`] over the leaves (ties to the newest).
    fn best(&mut self, lstd: &Lstd) -> Option<&DVector<f64>> {
        let mut best: Option<(f64, usize)> = None;
        for (k, it) in self.0.iter_mut().enumerate() {
            for &i in &lstd.leaves[it.seen..] {
                it.sum += lstd.next_value(i, &it.w);
            }
            it.seen = lstd.leaves.len();
            let v = it.sum / it.seen.max(1) as f64;
            if best.is_none_or(|(top, _)| v >= top) {
                best = Some((v, k));
            }
        }
        best.map(|(_, k)| &self.0[k].w)
    }
}

/// The configuration of the map the learner explores with: `cfg`'s own, or, when the model
/// is to be the project's map (fitted at the end), the thesis's map with its own kernel and
/// the formulation and z-scores asked for. (The stopping rule is the final fit's: online
/// LSTD has none.)
fn exploring_config(domain: Domain, cfg: &TrainConfig) -> TrainConfig {
    match cfg.features {
        FeatureSet::Thesis => cfg.clone(),
        FeatureSet::Full => TrainConfig {
            features: FeatureSet::Thesis,
            kernel: FeatureSet::Thesis.kernel(domain),
            learn: None,
            ..cfg.clone()
        },
    }
}

/// Learn a controller for a built-in plant by interacting with it (`train --method
/// online-lspi --steps N`).
pub fn train_online(
    domain: Domain,
    plant: &dyn Plant,
    seed: u64,
    cfg: &TrainConfig,
    opts: OnlineOptions,
    mut progress: impl FnMut(usize),
) -> Result<(Model, Learned)> {
    if opts.steps == 0 {
        bail!("--steps must be at least 1");
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let vars = plant.action_variables();
    let gamma = plant.gamma();
    let mut data: Vec<Transition> = Vec::with_capacity(opts.steps);
    // Whether the mirror images are learned too (as `train_on` decides it).
    let mirror_grid = cfg.mirrors() && has_mirror_images(plant);
    let mut learner: Option<(Model, AnyPolicyF64, Lstd, DVector<f64>)> = None;
    let explore_cfg = exploring_config(domain, cfg);
    // The random stretch's transitions (and mirror images): what both maps are fitted to.
    let mut warm_len = 0usize;
    let mut episodes = 0usize;
    let mut improvements = 0usize;
    let mut recent = Recent::default();
    let mut state = plant.training_start(&mut rng);
    let mut in_episode = 0usize;
    episodes += 1;
    let mut steps = 0usize;
    for t in 0..opts.steps {
        let codes = match &learner {
            Some((_, policy, _, _)) => {
                explore_search(
                    policy.action(),
                    None,
                    opts.epsilon(t),
                    &mut rng,
                    |h, j, l, r| left_better(policy, &state, h, j, l, r),
                )?
                .0
            }
            None => random_codes(&vars, &mut rng),
        };
        let action = code_values(&vars, &codes);
        let step = plant.step(&state, &action, &mut rng);
        in_episode += 1;
        steps += 1;
        let tr = Transition {
            state: state.clone(),
            codes,
            reward: step.reward,
            next: step.next.clone(),
            terminal: step.terminal,
        };
        // The project's map learns each transition's mirror image too (train_on's rule).
        let mirrored = mirror_grid.then(|| mirror(&tr, &vars));
        if let Some((_, policy, lstd, w)) = &mut learner {
            lstd.add(policy, &tr, gamma, w)?;
            if let Some(m) = &mirrored {
                lstd.add(policy, m, gamma, w)?;
            }
        }
        data.push(tr);
        data.extend(mirrored);
        if learner.is_none() && t + 1 >= opts.warmup {
            // The feature map from the random stretch's states, then its samples.
            warm_len = data.len();
            let features = thesis_features(domain, &data, &explore_cfg)?;
            let mut sk = skeleton(
                plant.state_names(),
                vars.clone(),
                plant.schedule(),
                gamma,
                features,
                Provenance::default(),
            );
            sk.search = explore_cfg.formulation.search();
            let policy = sk.compile()?;
            let f = policy.feature_len();
            let blocks = if explore_cfg.formulation == Formulation::Q {
                2
            } else {
                1
            };
            let mut lstd = Lstd::new(f, explore_cfg.formulation);
            let w0 = DVector::zeros(blocks * f);
            for tr in &data {
                lstd.add(&policy, tr, gamma, &w0)?;
            }
            learner = Some((sk, policy, lstd, w0));
        }
        if let Some((sk, policy, lstd, w)) = &mut learner {
            if (t + 1 - opts.warmup.min(t + 1)).is_multiple_of(opts.improve_every.max(1)) {
                // One policy-iteration step on every sample so far (its iterate picks the
                // samples' nexts); the controller is the best recent iterate.
                lstd.repick(w);
                *w = lstd.solve(opts.delta);
                recent.push(w.clone());
                sk.weights = recent.best(lstd).unwrap_or(w).iter().copied().collect();
                *policy = sk.compile()?;
                improvements += 1;
                progress(t + 1);
            }
        }
        // The random stretch keeps the plant's random-collection episodes; learning runs to
        // the test horizon.
        let horizon = if learner.is_some() {
            plant.test_horizon()
        } else {
            plant.training_horizon()
        };
        if step.terminal || in_episode >= horizon {
            if opts.episodes.is_some_and(|m| episodes >= m) {
                break;
            }
            state = plant.training_start(&mut rng);
            in_episode = 0;
            episodes += 1;
        } else {
            state = step.next;
        }
    }
    let Some((mut model, _, mut lstd, w)) = learner else {
        bail!(
            "the interaction ended in the warm-up ({} steps): no learning happened",
            steps
        );
    };
    lstd.repick(&w);
    let w = lstd.solve(opts.delta);
    recent.push(w.clone());
    model.weights = recent.best(&lstd).unwrap_or(&w).iter().copied().collect();
    model.compile()?;
    model.provenance = Provenance {
        method: "online-lspi".to_string(),
        source: plant.name().to_string(),
        episodes,
        seed,
        transitions: steps,
        samples: lstd.samples.len(),
        iterations: improvements,
        converged: false,
        options: std::iter::once(format!("steps={}", opts.steps))
            .chain(mirror_grid.then(|| "mirror=on".to_string()))
            .collect(),
        tool: concat!("bas-train ", env!("CARGO_PKG_VERSION")).to_string(),
    };
    model.calibration_states = calibration_sample(&data);
    let learned = Learned {
        weights: model.weights.clone(),
        iterations: improvements,
        converged: false,
        ridge_used: opts.delta,
        recent: vec![],
    };
    if cfg.features == FeatureSet::Full {
        if let Some(project) = fit_project_map(domain, &model, &data, warm_len, cfg)? {
            return Ok(project);
        }
    }
    Ok((model, learned))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::train::Method;
    use bas_embedded::Kernel;

    /// A one-feature leaf sample whose two nexts have features `a` and `b`.
    fn sample(a: f64, b: f64, discount: f64) -> Sample {
        Sample {
            phi: DVector::from_element(1, 1.0),
            block: 0,
            cand: [
                (DVector::from_element(1, a), 0),
                (DVector::from_element(1, b), 0),
            ],
            reward: 0.0,
            discount,
            pick: 1,
        }
    }

    fn lstd(samples: Vec<Sample>) -> Lstd {
        let mut l = Lstd::new(1, Formulation::V);
        for s in samples {
            if s.is_open_leaf() {
                l.leaves.push(l.samples.len());
            }
            l.samples.push(s);
        }
        l
    }

    /// The improved value is the mean of the better next's value over the non-terminal
    /// leaves (internal nodes, discount 1, and terminal leaves, 0, do not count), brought up
    /// to date as samples come.
    #[test]
    fn improved_value_averages_the_leaves_best_next() {
        let mut l = lstd(vec![
            sample(1.0, 2.0, 0.98),
            sample(100.0, 100.0, 1.0),
            sample(100.0, 100.0, 0.0),
        ]);
        // Two iterates: 2 promises max(2, 4) = 4, -1 promises max(-1, -2) = -1.
        let mut recent = Recent::default();
        recent.push(DVector::from_element(1, 2.0));
        recent.push(DVector::from_element(1, -1.0));
        assert_eq!(recent.best(&l), Some(&DVector::from_element(1, 2.0)));
        // A leaf with nexts (-10, -20): w = 2 promises max(-20, -40) = -20 there, w = -1
        // max(10, 20) = 20, so the means become (4 - 20)/2 and (-1 + 20)/2.
        let extra = lstd(vec![sample(-10.0, -20.0, 0.98)]).samples.remove(0);
        l.leaves.push(l.samples.len());
        l.samples.push(extra);
        assert_eq!(recent.best(&l), Some(&DVector::from_element(1, -1.0)));
        assert_eq!(
            recent.0[0].sum / recent.0[0].seen as f64,
            (4.0 - 20.0) / 2.0
        );
        assert_eq!(
            recent.0[1].sum / recent.0[1].seen as f64,
            (-1.0 + 20.0) / 2.0
        );
    }

    /// Of a cycle's iterates the one promising most is chosen, whatever its place; equal
    /// ones go to the newest; only the last [`RECENT`] are kept.
    #[test]
    fn the_controller_is_the_recent_iterate_promising_most() {
        let l = lstd(vec![sample(1.0, 0.5, 0.98)]);
        let w = |x: f64| DVector::from_element(1, x);
        let mut recent = Recent::default();
        assert!(recent.best(&l).is_none());
        for x in [-4.0, 3.0, 1.0, -4.0, 3.0, 1.0] {
            recent.push(w(x));
        }
        assert_eq!(recent.best(&l), Some(&w(3.0)));
        let chosen: *const DVector<f64> = recent.best(&l).unwrap();
        assert!(std::ptr::eq(chosen, &recent.0[4].w));
        for x in [2.0, 2.5, 0.0, 1.0, 0.5] {
            recent.push(w(x));
        }
        assert_eq!(recent.0.len(), RECENT);
        assert_eq!(recent.best(&l), Some(&w(2.5)));
    }

    /// With the project's map, the exploring map is the thesis's: on the defaults exactly
    /// the thesis's configuration (so online-lspi's default runs are those measured), and the
    /// formulation and z-scores asked for otherwise.
    #[test]
    fn the_exploring_map_is_the_thesis_s_with_the_options_asked_for() {
        for d in [Domain::Pendulum, Domain::Bicycle, Domain::DoubleIntegrator] {
            let full = TrainConfig::with_features(d, Method::OnlineLspi, FeatureSet::Full);
            let thesis = TrainConfig::thesis(d, Method::OnlineLspi);
            assert_eq!(exploring_config(d, &full), thesis, "{d:?}");
            assert_eq!(exploring_config(d, &thesis), thesis, "{d:?}");
            let asked = TrainConfig {
                zscore: false,
                formulation: Formulation::Q,
                ..full
            };
            let got = exploring_config(d, &asked);
            assert_eq!(
                (got.zscore, got.formulation),
                (false, Formulation::Q),
                "{d:?}"
            );
            assert_eq!(
                (got.features, got.kernel),
                (FeatureSet::Thesis, Kernel::Thesis)
            );
        }
    }
}
