//! Transitions and random-episode sample collection.
use rand::Rng;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use anyhow::{bail, Result};
use bas_embedded::AnyController;

use crate::explore::explore_codes;
use crate::plant::{ActionVariable, Plant};

/// One logged interaction (s, a, r, s', terminal), with the action on the code grid.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Transition {
    /// State before the action.
    pub state: Vec<f64>,
    /// Code per action dimension.
    pub codes: Vec<u16>,
    /// Reward.
    pub reward: f64,
    /// State after the control interval.
    pub next: Vec<f64>,
    /// Whether `next` is absorbing.
    pub terminal: bool,
}

/// Physical value of code `k` of an action variable.
pub fn code_value(var: &ActionVariable, code: u16) -> f64 {
    var.value(code)
}

/// One uniformly random code per action variable (the random policy's action).
pub fn random_codes(vars: &[ActionVariable], rng: &mut ChaCha8Rng) -> Vec<u16> {
    vars.iter()
        .map(|v| rng.gen_range(0..v.levels) as u16)
        .collect()
}

/// The physical values of one code per action variable.
pub fn code_values(vars: &[ActionVariable], codes: &[u16]) -> Vec<f64> {
    vars.iter()
        .zip(codes)
        .map(|(v, &c)| code_value(v, c))
        .collect()
}

/// Collect `episodes` random-policy episodes (uniform over every dimension's codes) from the
/// plant's training start distribution, each until termination or the training horizon.
///
/// The same seed gives the same transitions, bit for bit.
pub fn collect_random(plant: &dyn Plant, episodes: usize, seed: u64) -> Vec<Transition> {
    let vars = plant.action_variables();
    collect(plant, episodes, seed, |_, rng| {
        let codes = random_codes(&vars, rng);
        let action = code_values(&vars, &codes);
        (codes, action)
    })
}

/// [`collect_random`] by interaction budget: random episodes until `steps` transitions, the
/// last one cut at the budget (the same seed gives the same episodes as [`collect_random`]).
pub fn collect_random_steps(
    plant: &dyn Plant,
    steps: usize,
    seed: u64,
) -> (Vec<Transition>, usize) {
    let mut episodes = steps.div_ceil(plant.training_horizon().max(1)).max(1);
    loop {
        let mut data = collect_random(plant, episodes, seed);
        if data.len() >= steps {
            data.truncate(steps);
            // Episodes begun within the budget: count the starts up to it.
            let begun = 1 + data
                .windows(2)
                .filter(|w| w[0].terminal || w[0].next != w[1].state)
                .count();
            return (data, begun);
        }
        episodes = episodes.saturating_mul(2);
    }
}

/// Like [`collect_random`], but the random policy picks uniformly among a few joint
/// `actions` (the coarse baseline's); a transition's code is the action's index.
pub fn collect_random_discrete(
    plant: &dyn Plant,
    actions: &[Vec<f64>],
    episodes: usize,
    seed: u64,
) -> Vec<Transition> {
    collect(plant, episodes, seed, |_, rng| {
        let k = rng.gen_range(0..actions.len());
        (vec![k as u16], actions[k].clone())
    })
}

/// Episodes of a blob's controller exploring ([`crate::explore`]: at each level of the
/// search a random child with probability `epsilon`), from the plant's training start
/// distribution, each until termination or the training horizon: the built-in plant standing
/// in for a user's, driven as `act --explore` drives theirs.
pub fn collect_exploring(
    plant: &dyn Plant,
    controller: &AnyController<'_>,
    epsilon: f64,
    episodes: usize,
    seed: u64,
) -> Result<Vec<Transition>> {
    let vars = plant.action_variables();
    let dims = &controller.policy().action().dims;
    if dims.len() != vars.len() || dims.iter().zip(&vars).any(|(d, v)| d.levels != v.levels) {
        bail!(
            "the blob's action space ({} dimensions) is not the {} plant's",
            dims.len(),
            plant.name()
        );
    }
    let mut failed = None;
    let data = collect(plant, episodes, seed, |s, rng| {
        let codes = match explore_codes(controller, s, epsilon, rng) {
            Ok((codes, _)) => codes,
            Err(e) => {
                failed.get_or_insert(e);
                vec![0; vars.len()]
            }
        };
        let action = code_values(&vars, &codes);
        (codes, action)
    });
    match failed {
        Some(e) => Err(e.context("the blob cannot decide the plant's states")),
        None => Ok(data),
    }
}

/// The episode loop every collector shares: `pick` draws a transition's codes and the
/// physical action at a state, from the same random stream as the plant's noise.
fn collect(
    plant: &dyn Plant,
    episodes: usize,
    seed: u64,
    mut pick: impl FnMut(&[f64], &mut ChaCha8Rng) -> (Vec<u16>, Vec<f64>),
) -> Vec<Transition> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::new();
    for _ in 0..episodes {
        let mut s = plant.training_start(&mut rng);
        for _ in 0..plant.training_horizon() {
            let (codes, action) = pick(&s, &mut rng);
            let step = plant.step(&s, &action, &mut rng);
            let terminal = step.terminal;
            out.push(Transition {
                state: s,
                codes,
                reward: step.reward,
                next: step.next.clone(),
                terminal,
            });
            s = step.next;
            if terminal {
                break;
            }
        }
    }
    out
}

/// Whether code k ↦ L − 1 − k negates the value on every action variable (every code of
/// every variable: an evenly spaced, cubic or logarithmic grid over a range symmetric about
/// 0, or a listed set symmetric about 0), the condition for a transition to have a mirror
/// image.
pub fn symmetric_grid(vars: &[ActionVariable]) -> bool {
    vars.iter().all(|v| asymmetric_code(v).is_none())
}

/// The first code k of `v` whose value is not the negative of code L − 1 − k's, if any.
pub(crate) fn asymmetric_code(v: &ActionVariable) -> Option<u16> {
    let top = v.max_code();
    let scale = v
        .value(0)
        .abs()
        .max(v.value(top).abs())
        .max(f64::MIN_POSITIVE);
    (0..=top).find(|&k| (v.value(k) + v.value(top - k)).abs() > 1e-9 * scale)
}

/// Whether a transition of `plant` has a mirror image: the plant is symmetric under x ↦ −x
/// and so is its action grid (see [`with_mirror_images`]).
pub fn has_mirror_images(plant: &dyn Plant) -> bool {
    plant.mirror_symmetric() && symmetric_grid(&plant.action_variables())
}

/// `data` followed by the mirror image of every transition — state, action and next state
/// negated, the same reward and termination — for a plant that is symmetric under x ↦ −x
/// ([`Plant::mirror_symmetric`]), where a transition's mirror image is an equally likely
/// transition. Learning from both fits a value function with the plant's symmetry, from
/// twice the samples. `Err(data)`, unchanged, when the plant is not symmetric or its action
/// grid is not symmetric about 0.
pub fn with_mirror_images(
    plant: &dyn Plant,
    data: Vec<Transition>,
) -> std::result::Result<Vec<Transition>, Vec<Transition>> {
    if !has_mirror_images(plant) {
        return Err(data);
    }
    Ok(append_mirror_images(&plant.action_variables(), data))
}

/// `data` followed by the mirror image of every transition, on a code grid that
/// [`symmetric_grid`] accepts (the caller knows the plant is symmetric: a built-in plant's
/// [`Plant::mirror_symmetric`], or a spec's `mirror = true`).
pub fn append_mirror_images(vars: &[ActionVariable], data: Vec<Transition>) -> Vec<Transition> {
    debug_assert!(
        symmetric_grid(vars),
        "mirror images need a symmetric code grid"
    );
    let mirrored: Vec<Transition> = data.iter().map(|t| mirror(t, vars)).collect();
    let mut out = data;
    out.extend(mirrored);
    out
}

/// The mirror image of one transition on a symmetric code grid (see [`with_mirror_images`]).
pub fn mirror(t: &Transition, vars: &[ActionVariable]) -> Transition {
    Transition {
        state: t.state.iter().map(|x| -x).collect(),
        codes: t
            .codes
            .iter()
            .zip(vars)
            .map(|(c, v)| v.max_code().saturating_sub(*c))
            .collect(),
        reward: t.reward,
        next: t.next.iter().map(|x| -x).collect(),
        terminal: t.terminal,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::options::ActionOptions;
    use crate::plant::Domain;

    #[test]
    fn mirror_images_negate_state_and_action() {
        let p = Domain::Bicycle.plant();
        let data = collect_random(p.as_ref(), 3, 1);
        let n = data.len();
        let all = with_mirror_images(p.as_ref(), data.clone()).unwrap();
        assert_eq!(all.len(), 2 * n);
        assert_eq!(all[..n], data[..]);
        let vars = p.action_variables();
        for (t, m) in data.iter().zip(&all[n..]) {
            assert_eq!(m.reward, t.reward);
            assert_eq!(m.terminal, t.terminal);
            for (a, b) in t
                .state
                .iter()
                .zip(&m.state)
                .chain(t.next.iter().zip(&m.next))
            {
                assert_eq!(*a, -*b);
            }
            for ((c, d), v) in t.codes.iter().zip(&m.codes).zip(&vars) {
                // The grid's values are symmetric to rounding (0.017803921568627454 and
                // -0.01780392156862745 on the bicycle's displacement).
                let x = v.value(*c);
                assert!(
                    (x + v.value(*d)).abs() <= 1e-12 * x.abs().max(1.0),
                    "{c} {d}"
                );
            }
        }
        // A listed set that is not symmetric about 0 has no mirror image.
        let listed = ActionOptions {
            values: Some("-50,-12,0,20,50".into()),
            ..ActionOptions::default()
        };
        let q = listed.apply(Domain::Pendulum.plant()).unwrap();
        let d = collect_random(q.as_ref(), 3, 1);
        assert_eq!(with_mirror_images(q.as_ref(), d.clone()), Err(d));
        // A symmetric one has.
        let listed = ActionOptions {
            values: Some("-50,-12,0,12,50".into()),
            ..ActionOptions::default()
        };
        let q = listed.apply(Domain::Pendulum.plant()).unwrap();
        assert!(with_mirror_images(q.as_ref(), collect_random(q.as_ref(), 3, 1)).is_ok());
    }

    #[test]
    fn same_seed_same_samples() {
        let p = Domain::Pendulum.plant();
        let a = collect_random(p.as_ref(), 20, 3);
        let b = collect_random(p.as_ref(), 20, 3);
        assert_eq!(a, b);
        assert_ne!(a, collect_random(p.as_ref(), 20, 4));
        // Random-policy pendulum episodes last about 9 steps (spec 1.9.6).
        let n = collect_random(p.as_ref(), 500, 1).len() as f64 / 500.0;
        assert!((7.0..11.0).contains(&n), "{n}");
    }
}
