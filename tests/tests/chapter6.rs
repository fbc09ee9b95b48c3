//! The bars of chapter 6, on the fixed-point controller (bas-embedded), with the thesis's
//! protocol per domain. Each test trains a handful of controllers; the full curves with 100
//! repetitions come from `bas-train experiment`.
use bas_train::eval::{blob_controller, evaluate, load_controller, EvalReport};
use bas_train::plant::Domain;
use bas_train::train::{train_domain, FeatureSet, Method, TrainConfig};

fn fixed_eval(
    domain: Domain,
    cfg: &TrainConfig,
    episodes: usize,
    seed: u64,
    tests: usize,
) -> EvalReport {
    let plant = domain.plant();
    let model = train_domain(domain, plant.as_ref(), episodes, seed, cfg, vec![], |_| {}).unwrap();
    fixed_eval_model(domain, &model, tests)
}

/// `model`'s exported blob, run as the firmware runs it (tables for a Gaussian blob), on
/// `tests` test episodes of `domain`.
fn fixed_eval_model(domain: Domain, model: &bas_train::model::Model, tests: usize) -> EvalReport {
    let (blob, _) = bas_train::export::export(model).unwrap();
    let controller = load_controller(&blob).unwrap();
    let ctl = blob_controller(&controller);
    evaluate(domain.plant().as_ref(), &ctl, tests, 7)
}

/// BAS-LSPI with the project's representation (`--features full`) on `domain`.
fn full_map(domain: Domain) -> TrainConfig {
    let mut cfg = TrainConfig::thesis(domain, Method::BasLspi);
    cfg.features = FeatureSet::Full;
    cfg
}

fn mean(xs: &[f64]) -> f64 {
    xs.iter().sum::<f64>() / xs.len() as f64
}

#[test]
fn pendulum_action_search_beats_both_baselines() {
    let seeds = 1..=3;
    let score = |m: Method| -> f64 {
        let cfg = TrainConfig::thesis(Domain::Pendulum, m);
        mean(
            &seeds
                .clone()
                .map(|s| fixed_eval(Domain::Pendulum, &cfg, 1000, s, 5).mean_return)
                .collect::<Vec<_>>(),
        )
    };
    let (bas, fqi, exh, coarse) = (
        score(Method::BasLspi),
        score(Method::BasFqi),
        score(Method::ExhaustiveLspi),
        score(Method::CoarseLspi),
    );
    // Bars of the issue: BAS-LSPI ≥ 2,700 and BAS-FQI ≥ 2,600, BAS-LSPI above both baselines.
    assert!(bas >= 2700.0, "BAS-LSPI {bas}");
    assert!(fqi >= 2600.0, "BAS-FQI {fqi}");
    assert!(
        bas > exh && bas > coarse,
        "BAS-LSPI {bas}, exhaustive {exh}, coarse {coarse}"
    );
}

/// `--features full`: three action widths, each learned from the transitions and their
/// mirror images, the best kept by validation. Measured 2,943 over seeds 1–5 (20 test
/// episodes; each width alone 2,889–2,919, the linear feedback 2,948).
#[test]
fn pendulum_full_features_beat_2930() {
    let mut cfg = full_map(Domain::Pendulum);
    cfg.kernel = bas_embedded::Kernel::Gaussian;
    let r: Vec<f64> = (1..=5)
        .map(|s| fixed_eval(Domain::Pendulum, &cfg, 1000, s, 10).mean_return)
        .collect();
    assert!(mean(&r) >= 2930.0, "{r:?}");
}

#[test]
fn double_integrator_reaches_the_bar_from_one_zero() {
    let cfg = TrainConfig::thesis(Domain::DoubleIntegrator, Method::BasLspi);
    // Deterministic plant, test from (1, 0) for 200 steps: one test episode per controller.
    let r: Vec<f64> = (1..=10)
        .map(|s| fixed_eval(Domain::DoubleIntegrator, &cfg, 1000, s, 1).mean_return)
        .collect();
    assert!(mean(&r) >= -4.5, "BAS-LSPI mean {} over {r:?}", mean(&r));
    // The coarse baseline's features (1, p, v, pv) cannot represent the cost-to-go: it does
    // nothing (-200), as the spec predicts.
    let coarse = TrainConfig::thesis(Domain::DoubleIntegrator, Method::CoarseLspi);
    let c = fixed_eval(Domain::DoubleIntegrator, &coarse, 1000, 1, 1).mean_return;
    assert!(c <= -150.0, "coarse {c}");
}

/// `--features full` on the double integrator: the thesis's features and five of higher
/// degree in the action, learned from every transition and its mirror image, the samples
/// near the controllers' own validation states counted twice over three rounds, the round
/// whose controller does best on the validation episodes kept. Measured −3.444 over seeds
/// 1–10 (always the last round: −3.452; the map without the weighting −3.58, the thesis's
/// way −4.10; the discounted LQR earns −3.37). The bar sits between the weighted map and the
/// unweighted one, with room for a near-tie decided the other way on another machine.
#[test]
fn double_integrator_full_map_beats_the_thesis_map() {
    let cfg = full_map(Domain::DoubleIntegrator);
    let plant = Domain::DoubleIntegrator.plant();
    let r: Vec<f64> = (1..=10)
        .map(|s| {
            let model = train_domain(
                Domain::DoubleIntegrator,
                plant.as_ref(),
                1000,
                s,
                &cfg,
                vec![],
                |_| {},
            )
            .unwrap();
            // The kept round is the best of the recorded ones, and its record is the model's.
            let choice = model
                .provenance
                .options
                .iter()
                .find_map(|o| o.strip_prefix("visits round=chosen by validation"))
                .expect("the weighting records its choice");
            let rounds: Vec<f64> = choice
                .trim_end_matches(')')
                .split("; ")
                .nth(1)
                .unwrap()
                .split(", ")
                .map(|f| f.rsplit(':').next().unwrap().parse().unwrap())
                .collect();
            assert_eq!(rounds.len(), 4, "{choice}");
            let own = bas_train::select::validate(plant.as_ref(), &model, s)
                .unwrap()
                .mean_return;
            let best = rounds.iter().cloned().fold(f64::MIN, f64::max);
            assert!((own - best).abs() < 1e-4, "seed {s}: kept {own}, {choice}");
            fixed_eval_model(Domain::DoubleIntegrator, &model, 1).mean_return
        })
        .collect();
    assert!(mean(&r) >= -3.47, "mean {} over {r:?}", mean(&r));
}

#[test]
fn bicycle_balances_after_50_episodes() {
    let cfg = TrainConfig::thesis(Domain::Bicycle, Method::BasLspi);
    let balanced: Vec<f64> = (1..=6)
        .map(|s| fixed_eval(Domain::Bicycle, &cfg, 50, s, 2).balanced_fraction)
        .collect();
    assert!(mean(&balanced) >= 0.97, "balanced fractions {balanced:?}");
}

/// `--features full` on the bicycle from only 20 random episodes: the thesis's map on two
/// projections, learned from the transitions and their mirror images, the better kept by
/// validation. Every controller of seeds 1–10 balances (the thesis's way: 7 of 10).
#[test]
fn bicycle_full_map_balances_after_20_episodes() {
    let cfg = full_map(Domain::Bicycle);
    let balanced: Vec<f64> = (1..=10)
        .map(|s| fixed_eval(Domain::Bicycle, &cfg, 20, s, 2).balanced_fraction)
        .collect();
    assert!(
        balanced.iter().all(|&b| b == 1.0),
        "balanced fractions {balanced:?}"
    );
}
