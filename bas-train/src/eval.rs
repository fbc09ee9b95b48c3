//! Closed-loop evaluation: a controller against a plant, repeated, with a 95 % interval.
use anyhow::{anyhow, Result};
use bas_embedded::num::input_from_f64;
use bas_embedded::{AnyController, AnyPolicyF64};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::plant::{ActionVariable, Plant};

/// Results of a set of test episodes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalReport {
    /// Episodes run.
    pub episodes: usize,
    /// Mean undiscounted total reward.
    pub mean_return: f64,
    /// Half-width of the 95 % confidence interval of the mean (1.96 standard errors).
    pub ci95: f64,
    /// Mean episode length in steps.
    pub mean_steps: f64,
    /// Fraction of episodes that reached the step limit without terminating.
    pub balanced_fraction: f64,
    /// Total reward of each episode.
    pub returns: Vec<f64>,
    /// Length of each episode.
    pub steps: Vec<usize>,
    /// Chatter: the mean |u_t − u_{t−1}| between consecutive decisions of an episode, per
    /// action dimension, in the action's unit (over every step of every episode).
    #[serde(default)]
    pub chatter: Vec<f64>,
}

/// Mean and 95 % half-width (1.96 · s / √n) of `xs`.
pub fn mean_ci95(xs: &[f64]) -> (f64, f64) {
    let n = xs.len() as f64;
    if xs.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let mean = xs.iter().sum::<f64>() / n;
    if xs.len() < 2 {
        return (mean, 0.0);
    }
    let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, 1.96 * (var / n).sqrt())
}

/// The random stream of test episode `i` under `seed` (independent of the others, so
/// episodes can run in parallel and still give the same bits).
pub fn episode_rng(seed: u64, i: usize) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(i as u64 + 1);
    rng
}

/// One episode from the plant's test start; `visit` sees every state the controller acts on.
/// Returns the total reward, the steps and whether it lasted the horizon.
pub fn episode(
    plant: &dyn Plant,
    controller: &(dyn Fn(&[f64]) -> Vec<f64> + Sync),
    rng: &mut ChaCha8Rng,
    horizon: usize,
    visit: impl FnMut(&[f64]),
) -> (f64, usize, bool) {
    let e = run_episode(plant, controller, rng, horizon, visit);
    (e.total, e.steps, e.balanced)
}

/// What one episode did.
struct Episode {
    total: f64,
    steps: usize,
    balanced: bool,
    /// Σ |u_t − u_{t−1}| per action dimension.
    abs_du: Vec<f64>,
}

fn run_episode(
    plant: &dyn Plant,
    controller: &(dyn Fn(&[f64]) -> Vec<f64> + Sync),
    rng: &mut ChaCha8Rng,
    horizon: usize,
    mut visit: impl FnMut(&[f64]),
) -> Episode {
    let mut s = plant.test_start(rng);
    let mut total = 0.0;
    let mut abs_du = vec![0.0; plant.action_variables().len()];
    let mut last: Option<Vec<f64>> = None;
    for t in 0..horizon {
        visit(&s);
        let a = controller(&s);
        if let Some(prev) = &last {
            for ((d, u), p) in abs_du.iter_mut().zip(&a).zip(prev) {
                *d += (u - p).abs();
            }
        }
        let step = plant.step(&s, &a, rng);
        last = Some(a);
        total += step.reward;
        if step.terminal {
            return Episode {
                total,
                steps: t + 1,
                balanced: false,
                abs_du,
            };
        }
        s = step.next;
    }
    Episode {
        total,
        steps: horizon,
        balanced: true,
        abs_du,
    }
}

/// Run `episodes` test episodes (in parallel, deterministic in `seed`).
pub fn evaluate(
    plant: &dyn Plant,
    controller: &(dyn Fn(&[f64]) -> Vec<f64> + Sync),
    episodes: usize,
    seed: u64,
) -> EvalReport {
    let horizon = plant.test_horizon();
    let runs: Vec<Episode> = (0..episodes)
        .into_par_iter()
        .map(|i| {
            run_episode(
                plant,
                controller,
                &mut episode_rng(seed, i),
                horizon,
                |_| {},
            )
        })
        .collect();
    let returns: Vec<f64> = runs.iter().map(|r| r.total).collect();
    let steps: Vec<usize> = runs.iter().map(|r| r.steps).collect();
    let (mean_return, ci95) = mean_ci95(&returns);
    // Consecutive pairs of decisions: steps − 1 per episode.
    let pairs = steps
        .iter()
        .map(|n| n.saturating_sub(1))
        .sum::<usize>()
        .max(1) as f64;
    let chatter = (0..plant.action_variables().len())
        .map(|j| runs.iter().map(|r| r.abs_du[j]).sum::<f64>() / pairs)
        .collect();
    EvalReport {
        episodes,
        mean_return,
        ci95,
        mean_steps: steps.iter().sum::<usize>() as f64 / episodes.max(1) as f64,
        balanced_fraction: runs.iter().filter(|r| r.balanced).count() as f64
            / episodes.max(1) as f64,
        returns,
        steps,
        chatter,
    }
}

/// Physical action values of a decision's codes, whatever the dimensions' spacing (listed
/// values are read from the blob).
pub fn codes_to_values(controller: &AnyController<'_>, codes: &[u16]) -> Vec<f64> {
    codes
        .iter()
        .enumerate()
        .map(|(j, &k)| controller.action_value(j, k))
        .collect()
}

/// A blob loaded as the microcontroller loads it ([`AnyController::load`]), its tables also
/// verified against its weights (what only a host can afford).
pub fn load_controller(bytes: &[u8]) -> Result<AnyController<'_>> {
    let c = AnyController::from_blob(bytes).map_err(|e| anyhow!("{e}"))?;
    c.verify().map_err(|e| anyhow!("tables: {e}"))?;
    Ok(c)
}

/// The controller exactly as the firmware runs it: readings saturate into I16F16 by the
/// crate's rule, [`AnyController::decide`] takes the path the blob says, and the codes become
/// physical values.
pub fn blob_controller<'a>(
    controller: &'a AnyController<'a>,
) -> impl Fn(&[f64]) -> Vec<f64> + Sync + 'a {
    move |s: &[f64]| match decide_codes(controller, s) {
        Ok(codes) => codes_to_values(controller, &codes),
        Err(_) => vec![f64::NAN; controller.action_space().dims.len()],
    }
}

/// The codes the firmware answers for readings `s` in the plant's units (any f64: NaN reads
/// as 0, values beyond the I16F16 range saturate, as on the microcontroller).
pub fn decide_codes(controller: &AnyController<'_>, s: &[f64]) -> Result<Vec<u16>> {
    let input: Vec<_> = s.iter().map(|&x| input_from_f64(x)).collect();
    let a = controller.decide(&input).map_err(|e| anyhow!("{e}"))?;
    Ok(a.codes.to_vec())
}

/// The f64 controller of a compiled model whose action variables are `actions`.
pub fn f64_controller<'a>(
    policy: &'a AnyPolicyF64,
    actions: &'a [ActionVariable],
) -> impl Fn(&[f64]) -> Vec<f64> + Sync + 'a {
    move |s: &[f64]| match policy.decide(s) {
        Ok(a) => crate::data::code_values(actions, &a.codes),
        Err(_) => vec![f64::NAN; policy.action().dims.len()],
    }
}

/// The readings the microcontroller receives for a state `s`, as f64: each value as the
/// I16F16 it becomes (saturated, NaN read as 0), exactly.
pub fn readings(s: &[f64]) -> Vec<f64> {
    s.iter().map(|&x| input_from_f64(x).to_num()).collect()
}

/// Decide with both instances on the same readings ([`readings`]: what the microcontroller
/// receives), so that a difference is one of arithmetic, not of the I16F16 input
/// resolution; `Err` if either refuses. The fixed-point decision is the microcontroller's
/// ([`decide_codes`]).
pub fn both_codes(
    controller: &AnyController<'_>,
    float: &AnyPolicyF64,
    s: &[f64],
) -> Result<(Vec<u16>, Vec<u16>)> {
    let a = decide_codes(controller, s)?;
    let b = float.decide(&readings(s)).map_err(|e| anyhow!("{e}"))?;
    Ok((a, b.codes.to_vec()))
}

/// `n` states from closed-loop runs of the blob's own controller on `domain`'s plant, from
/// the plant's test starts (episode `i` from [`episode_rng`]`(seed, i)`), each episode
/// giving at most `n / episodes` of them (so that the states cover several starts) and
/// running at most the plant's test horizon.
pub fn closed_loop_states(
    controller: &AnyController<'_>,
    domain: crate::plant::Domain,
    n: usize,
    seed: u64,
    episodes: usize,
) -> Vec<Vec<f64>> {
    let plant = domain.plant();
    let ctl = blob_controller(controller);
    let per_episode = n.div_ceil(episodes.max(1)).max(1);
    let horizon = plant.test_horizon().min(per_episode);
    let mut states = Vec::with_capacity(n);
    let mut i = 0;
    while states.len() < n && i < 10_000 {
        let mut rng = episode_rng(seed, i);
        let mut taken = 0;
        let _ = episode(plant.as_ref(), &ctl, &mut rng, horizon, |s| {
            if taken < per_episode && states.len() < n {
                states.push(s.to_vec());
                taken += 1;
            }
        });
        i += 1;
    }
    states
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::Domain;

    /// Chatter is the mean |u_t − u_{t−1}| over consecutive decisions: 0 for a constant
    /// controller, and for a proportional one what its states say, episode by episode.
    #[test]
    fn chatter_is_the_mean_change_of_the_action() {
        let plant = Domain::Pendulum.plant();
        let constant = |_: &[f64]| vec![3.0];
        assert_eq!(evaluate(plant.as_ref(), &constant, 3, 5).chatter, vec![0.0]);
        let proportional = |s: &[f64]| vec![-100.0 * s[0] - 20.0 * s[1]];
        let r = evaluate(plant.as_ref(), &proportional, 3, 5);
        let (mut sum, mut pairs) = (0.0, 0usize);
        for i in 0..3 {
            let mut us = Vec::new();
            episode(
                plant.as_ref(),
                &proportional,
                &mut episode_rng(5, i),
                plant.test_horizon(),
                |s| us.push(proportional(s)[0]),
            );
            sum += us.windows(2).map(|w| (w[1] - w[0]).abs()).sum::<f64>();
            pairs += us.len() - 1;
        }
        assert_eq!(r.chatter.len(), 1);
        assert!(
            (r.chatter[0] - sum / pairs as f64).abs() < 1e-9,
            "{:?}",
            r.chatter
        );
        assert!(r.chatter[0] > 0.0);
    }
}
