//! Choosing the learner for a built-in plant: train every candidate on the same random
//! episodes and keep the controller that earns most on validation episodes of the plant.
//!
//! Which batch learner serves best depends on the plant, the feature map and the action grid
//! (BAS-FQI, stopped early, earns more with the pendulum's thesis map on an even grid;
//! BAS-LSPI with the richer map, the Gaussian kernel and uneven spacings; the README's
//! "Choosing the learner" has the figures), so `train` without `--method` measures instead of
//! guessing. The validation episodes are the plant's test episodes under their own seed
//! ([`validation_seed`]), not the ones a user tests with; a plant simulation is what makes
//! this possible, so logged data (`train --data`) keeps the spec's learner.
use anyhow::{bail, Result};

use crate::data::{collect_random, Transition};
use crate::eval::{evaluate, f64_controller, EvalReport};
use crate::learn::Learned;
use crate::model::Model;
use crate::plant::{Domain, Plant};
use crate::train::{train_domain, train_on, Method, TrainConfig};

/// The learners `train` chooses between, in order of preference on a tie.
pub const CANDIDATES: [Method; 2] = [Method::BasLspi, Method::BasFqi];

/// Validation episodes per candidate (each the plant's test horizon long).
pub const VALIDATION_EPISODES: usize = 10;

/// The seed of the validation episodes for training seed `seed`: 2^32 + seed, apart from the
/// small seeds test runs use, and different for every training seed.
pub fn validation_seed(seed: u64) -> u64 {
    seed.wrapping_add(1 << 32)
}

/// How `model`'s f64 controller does on the validation episodes of `plant` for training seed
/// `seed` (what every choice by validation compares: the learner here, the feature map in
/// [`train_on`]).
pub fn validate(plant: &dyn Plant, model: &Model, seed: u64) -> Result<EvalReport> {
    let policy = model.compile()?;
    let controller = f64_controller(&policy, &model.actions);
    Ok(evaluate(
        plant,
        &controller,
        VALIDATION_EPISODES,
        validation_seed(seed),
    ))
}

/// The provenance option recording a choice by validation: `what`, and each candidate's
/// `label:mean return`.
pub fn chosen_option(what: &str, seed: u64, figures: &[String]) -> String {
    format!(
        "{what}=chosen by validation ({VALIDATION_EPISODES} episodes, seed {}; {})",
        validation_seed(seed),
        figures.join(", ")
    )
}

/// Of `candidates` (label, model), the one whose f64 controller earns most on the
/// validation episodes of `plant` for training seed `seed`, the first of equals, with the
/// choice of `what` and every candidate's figure in its provenance, and every candidate's
/// validation report in order: the one way the trainer chooses among its own fits (learners,
/// feature maps, weighting rounds, iterates).
pub fn choose(
    plant: &dyn Plant,
    seed: u64,
    what: &str,
    candidates: Vec<(String, Model)>,
) -> Result<(Model, Vec<EvalReport>)> {
    let mut best: Option<(f64, Model)> = None;
    let mut figures = Vec::with_capacity(candidates.len());
    let mut reports = Vec::with_capacity(candidates.len());
    for (label, model) in candidates {
        let report = validate(plant, &model, seed)?;
        let validation = report.mean_return;
        figures.push(format!("{label}:{validation:.4}"));
        reports.push(report);
        if best.as_ref().is_none_or(|(v, _)| validation > *v) {
            best = Some((validation, model));
        }
    }
    let Some((_, mut model)) = best else {
        bail!("no {what} to choose from");
    };
    model
        .provenance
        .options
        .push(chosen_option(what, seed, &figures));
    Ok((model, reports))
}

/// Where policy iteration stopped at its limit without settling (`learned.recent` holds its
/// last iterates; see [`Learned::recent`]): `model` with the weights of the iterate whose
/// controller earns most on the validation episodes ([`choose`], the latest first, so that
/// of equals the limit's own is kept). Where it converged, `model` as it is.
pub fn best_iterate(
    plant: &dyn Plant,
    model: Model,
    learned: &Learned,
    seed: u64,
) -> Result<Model> {
    if learned.recent.len() < 2 {
        return Ok(model);
    }
    let candidates = (0..learned.recent.len())
        .rev()
        .map(|k| {
            let mut m = model.clone();
            m.weights.clone_from(&learned.recent[k]);
            let iteration = learned.iterations + 1 + k - learned.recent.len();
            (iteration.to_string(), m)
        })
        .collect();
    choose(plant, seed, "iterate", candidates).map(|(model, _)| model)
}

/// One candidate's controller and how it did on the validation episodes.
#[derive(Clone, Debug)]
pub struct Candidate {
    /// The learner.
    pub method: Method,
    /// Its validation episodes (the f64 controller of its model).
    pub validation: EvalReport,
}

/// Train each of `methods` (with `cfg`'s features and formulation; [`CANDIDATES`] when the
/// user named none) on `episodes` random episodes of `plant` collected under `seed`, validate
/// each, and return the model of the best (highest mean return; on a tie the earlier) with
/// every candidate's figures; the chosen model's provenance records the choice. With one
/// method there is nothing to choose: its model, no validation, no candidates.
pub fn train_chosen(
    domain: Domain,
    plant: &dyn Plant,
    (episodes, seed): (usize, u64),
    cfg: &TrainConfig,
    methods: &[Method],
    options: Vec<String>,
    mut progress: impl FnMut(usize),
) -> Result<(Model, Vec<Candidate>)> {
    if let [method] = methods {
        let cfg = TrainConfig {
            method: *method,
            ..cfg.clone()
        };
        let model = train_domain(domain, plant, episodes, seed, &cfg, options, progress)?;
        return Ok((model, Vec::new()));
    }
    if episodes == 0 {
        bail!("--episodes must be at least 1");
    }
    let data: Vec<Transition> = collect_random(plant, episodes, seed);
    let mut trained = Vec::with_capacity(methods.len());
    let mut done = 0usize;
    for &method in methods {
        let cfg = TrainConfig {
            method,
            ..cfg.clone()
        };
        let mut last = 0usize;
        let model = train_on(
            domain,
            plant,
            data.clone(),
            (episodes, seed),
            &cfg,
            options.clone(),
            |i| {
                last = i;
                progress(done + i)
            },
        )?;
        done += last;
        trained.push((method.name().to_string(), model));
    }
    let (model, reports) = choose(plant, seed, "learner", trained)?;
    let candidates = methods
        .iter()
        .zip(reports)
        .map(|(&method, validation)| Candidate { method, validation })
        .collect();
    Ok((model, candidates))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Of a cycle's iterates the one whose controller does best on validation is kept, with
    /// every iterate's figure recorded; a converged fit is left as it is.
    #[test]
    fn keeps_the_best_of_the_last_iterates() {
        let domain = Domain::DoubleIntegrator;
        let plant = domain.plant();
        let cfg = TrainConfig::thesis(domain, Method::BasLspi);
        let model =
            crate::train::train_domain(domain, plant.as_ref(), 200, 1, &cfg, vec![], |_| {})
                .unwrap();
        let good = model.weights.clone();
        // Zero weights decide nothing in particular; negated ones push away from the goal.
        let zero = vec![0.0; good.len()];
        let away: Vec<f64> = good.iter().map(|w| -w).collect();
        let learned = |recent: Vec<Vec<f64>>| Learned {
            weights: recent.last().cloned().unwrap_or_default(),
            iterations: 30,
            converged: false,
            ridge_used: 0.0,
            recent,
        };
        let of = |w: &Vec<f64>| {
            let mut m = model.clone();
            m.weights.clone_from(w);
            validate(plant.as_ref(), &m, 1).unwrap().mean_return
        };
        assert!(of(&good) > of(&zero) && of(&good) > of(&away));
        let cycle = learned(vec![away.clone(), good.clone(), zero.clone()]);
        let chosen = best_iterate(plant.as_ref(), model.clone(), &cycle, 1).unwrap();
        assert_eq!(chosen.weights, good);
        let last = chosen.provenance.options.last().unwrap();
        assert!(last.starts_with("iterate=chosen by validation"), "{last}");
        assert!(
            last.contains("28:") && last.contains("29:") && last.contains("30:"),
            "{last}"
        );
        // One iterate (or a converged fit): nothing to choose, nothing recorded.
        let one = best_iterate(plant.as_ref(), model.clone(), &learned(vec![zero]), 1).unwrap();
        assert_eq!(one, model);
    }

    /// The chosen model is the candidate with the higher validation return, trained exactly
    /// as naming that learner would train it (same bits), and the provenance says so.
    #[test]
    fn keeps_the_better_candidate_bit_for_bit() {
        let domain = Domain::Pendulum;
        let plant = domain.plant();
        let cfg = TrainConfig::thesis(domain, Method::BasLspi);
        let (model, cands) = train_chosen(
            domain,
            plant.as_ref(),
            (30, 3),
            &cfg,
            &CANDIDATES,
            Vec::new(),
            |_| {},
        )
        .unwrap();
        assert_eq!(cands.len(), 2);
        let best = cands
            .iter()
            .fold(&cands[0], |b, c| {
                if c.validation.mean_return > b.validation.mean_return {
                    c
                } else {
                    b
                }
            })
            .method;
        assert_eq!(model.provenance.method, best.name());
        let named = crate::train::train_domain(
            domain,
            plant.as_ref(),
            30,
            3,
            &TrainConfig {
                method: best,
                ..cfg.clone()
            },
            Vec::new(),
            |_| {},
        )
        .unwrap();
        assert_eq!(model.weights, named.weights);
        let last = model.provenance.options.last().unwrap();
        assert!(
            last.starts_with("learner=chosen by validation (10 episodes, seed 4294967299;"),
            "{last}"
        );
    }
}
