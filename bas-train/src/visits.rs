//! Samples weighted towards the states the controller visits: fit, run the controller on the
//! plant's validation episodes, count every transition that starts near a visited state
//! twice, fit again; each round adds the new controller's states to the ones before, and the
//! round whose controller earns most on the validation episodes is kept (the unweighted first
//! fit among them), as the feature map and the learner are chosen.
//!
//! A least-squares fit spends its accuracy where its samples are. Random episodes of the
//! double integrator (~5 steps from U[−1, 1]²) mostly end at the walls, so the squares are
//! dominated by doomed states whose −50 cliffs bend the low-degree value; the states a good
//! controller passes through from the task's start get little weight. Doubling the
//! transitions near the controller's own path (the start states are part of the task; no
//! other controller is consulted) moves the fit's accuracy there. The path moves with the
//! controller, so the weighting is iterated, over the union of every round's states, which
//! keeps the rounds from oscillating; a round can still do worse than one before it (a
//! controller already near the optimum, whose doubled states pull the fit elsewhere), which
//! the choice by validation catches. It needs the plant (its validation episodes), so it is
//! a built-in plant's recipe; logged data (`train --data`) learns as its spec says. The
//! README's double-integrator section has the figures.
use std::collections::HashSet;

use anyhow::Result;

use crate::data::Transition;
use crate::eval::{episode, episode_rng, f64_controller};
use crate::model::Model;
use crate::plant::{Domain, Plant};
use crate::select::{validation_seed, VALIDATION_EPISODES};
use crate::train::{FeatureSet, Method, TrainConfig};

/// How the samples are weighted towards the controller's states.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VisitWeighting {
    /// Fits after the first, each with the states of every controller before it; the best of
    /// all the fits by validation is kept.
    pub rounds: usize,
    /// A transition counts twice when its state is within this Euclidean distance (in the
    /// plant's units) of a visited state or, when the mirror images are learned too, of a
    /// visited state's mirror image.
    pub radius: f64,
}

/// The weighting a configuration learns with, if any: the project's double-integrator map
/// (`--features full`) under the tree learners. Measured with BAS-LSPI (fixed point, 1,000
/// episodes, seeds 1–10): −3.58 without; the last of one, two, three rounds −3.49, −3.4545,
/// −3.452; the best of three by validation −3.444 (a fourth round changed no choice); radii
/// 0.3, 0.4 and 0.5 did less, and each round's own path alone oscillates from the third round.
pub fn recipe(domain: Domain, cfg: &TrainConfig) -> Option<VisitWeighting> {
    let tree = matches!(cfg.method, Method::BasLspi | Method::BasFqi);
    (domain == Domain::DoubleIntegrator && cfg.features == FeatureSet::Full && tree).then_some(
        VisitWeighting {
            rounds: 3,
            radius: 0.35,
        },
    )
}

/// The distinct states `model`'s f64 controller acts on in the plant's validation episodes
/// for training seed `seed` (the episodes the learner and the feature map are chosen on).
pub fn visited_states(plant: &dyn Plant, model: &Model, seed: u64) -> Result<Vec<Vec<f64>>> {
    let policy = model.compile()?;
    let controller = f64_controller(&policy, &model.actions);
    let mut seen = HashSet::new();
    let mut states = Vec::new();
    for i in 0..VALIDATION_EPISODES {
        let mut rng = episode_rng(validation_seed(seed), i);
        episode(plant, &controller, &mut rng, plant.test_horizon(), |s| {
            if seen.insert(s.iter().map(|x| x.to_bits()).collect::<Vec<u64>>()) {
                states.push(s.to_vec());
            }
        });
    }
    Ok(states)
}

/// `data` with every transition whose state lies within `radius` of one of `visited` (or of
/// its mirror image −x, with `mirrored`) twice, the copy right after it.
pub fn doubled_near(
    data: &[Transition],
    visited: &[Vec<f64>],
    radius: f64,
    mirrored: bool,
) -> Vec<Transition> {
    let r2 = radius * radius;
    let near = |x: &[f64]| {
        visited.iter().any(|v| {
            let d2 = |sign: f64| -> f64 {
                x.iter()
                    .zip(v)
                    .map(|(a, b)| (a - sign * b) * (a - sign * b))
                    .sum()
            };
            d2(1.0) < r2 || (mirrored && d2(-1.0) < r2)
        })
    };
    let mut out = Vec::with_capacity(data.len() * 2);
    for t in data {
        out.push(t.clone());
        if near(&t.state) {
            out.push(t.clone());
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn t(p: f64, v: f64) -> Transition {
        Transition {
            state: vec![p, v],
            codes: vec![0],
            reward: -1.0,
            next: vec![p, v],
            terminal: false,
        }
    }

    /// Near a visited state (or its mirror image, when asked) a transition counts twice, the
    /// copy next to it; elsewhere once, in the same order.
    #[test]
    fn transitions_near_the_path_count_twice() {
        let data = [t(0.9, 0.0), t(0.0, 0.0), t(-0.9, 0.1), t(0.5, 0.5)];
        let visited = [vec![1.0, 0.0]];
        let states = |d: Vec<Transition>| d.into_iter().map(|t| t.state).collect::<Vec<_>>();
        assert_eq!(
            states(doubled_near(&data, &visited, 0.35, false)),
            [
                vec![0.9, 0.0],
                vec![0.9, 0.0],
                vec![0.0, 0.0],
                vec![-0.9, 0.1],
                vec![0.5, 0.5]
            ]
        );
        assert_eq!(
            states(doubled_near(&data, &visited, 0.35, true)),
            [
                vec![0.9, 0.0],
                vec![0.9, 0.0],
                vec![0.0, 0.0],
                vec![-0.9, 0.1],
                vec![-0.9, 0.1],
                vec![0.5, 0.5]
            ]
        );
        assert_eq!(doubled_near(&data, &[], 0.35, true).len(), data.len());
    }

    /// Only the double integrator's project map under a tree learner is weighted.
    #[test]
    fn the_recipe_is_the_double_integrators() {
        let full = |d, m| recipe(d, &TrainConfig::with_features(d, m, FeatureSet::Full));
        assert!(full(Domain::DoubleIntegrator, Method::BasLspi).is_some());
        assert!(full(Domain::DoubleIntegrator, Method::BasFqi).is_some());
        assert!(full(Domain::DoubleIntegrator, Method::ExhaustiveLspi).is_none());
        assert!(full(Domain::Pendulum, Method::BasLspi).is_none());
        let thesis = TrainConfig::thesis(Domain::DoubleIntegrator, Method::BasLspi);
        assert!(recipe(Domain::DoubleIntegrator, &thesis).is_none());
    }
}
