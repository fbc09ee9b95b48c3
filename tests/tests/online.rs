//! Online LSPI in the tree: a controller learned by driving the plant itself balances, in
//! fixed point, and the same seed gives the same bits.
use bas_train::eval::{blob_controller, evaluate, load_controller};
use bas_train::export::export;
use bas_train::model::FeatureSpec;
use bas_train::online::{train_online, OnlineOptions};
use bas_train::plant::Domain;
use bas_train::train::{FeatureSet, Method, TrainConfig};

fn learn(domain: Domain, steps: usize, seed: u64) -> bas_train::model::Model {
    learn_with(
        TrainConfig::thesis(domain, Method::OnlineLspi),
        domain,
        steps,
        seed,
    )
}

fn learn_with(
    cfg: TrainConfig,
    domain: Domain,
    steps: usize,
    seed: u64,
) -> bas_train::model::Model {
    let plant = domain.plant();
    let (model, _) = train_online(
        domain,
        plant.as_ref(),
        seed,
        &cfg,
        OnlineOptions::for_steps(steps),
        |_| {},
    )
    .unwrap();
    model
}

/// The pendulum within 6,000 interaction steps (the README's figure is for 10,000: 2,821–2,856
/// over seeds 1–5): every test episode balanced, and at least the batch learner's bar from
/// 1,000 random episodes (2,600).
#[test]
fn online_lspi_balances_the_pendulum() {
    let model = learn(Domain::Pendulum, 6000, 1);
    assert_eq!(model.provenance.method, "online-lspi");
    assert_eq!(model.provenance.transitions, 6000);
    let (blob, _) = export(&model).unwrap();
    let controller = load_controller(&blob).unwrap();
    let plant = Domain::Pendulum.plant();
    let report = evaluate(plant.as_ref(), &blob_controller(&controller), 10, 7);
    assert_eq!(report.balanced_fraction, 1.0, "{report:?}");
    assert!(report.mean_return >= 2600.0, "{report:?}");
}

/// The project's pendulum map online (online-lspi's default): the learner explores with the
/// thesis's map and fits the project's, the widest action width, by BAS-FQI to every
/// transition at the end. Within 6,000 steps that controller balances every test episode
/// and earns at least 2,900 (at 10,000 steps seeds 1–5 earn 2,943–2,945 in fixed point,
/// the optimum 2,948), and more than the thesis map's online controller of the same run
/// (2,835 on average at 10,000 steps). The project's map by the online learner's own LSTD
/// instead chattered at 2,185–2,242.
#[test]
fn online_lspi_fits_the_project_map_to_what_it_gathered() {
    let mut cfg = TrainConfig::thesis(Domain::Pendulum, Method::OnlineLspi);
    cfg.features = FeatureSet::Full;
    cfg.kernel = bas_embedded::Kernel::Gaussian;
    let model = learn_with(cfg.clone(), Domain::Pendulum, 6000, 1);
    match &model.features {
        FeatureSpec::Rbf {
            state_centres,
            action_norm,
            ..
        } => {
            assert_eq!(state_centres[0].len(), 7, "{:?}", model.features);
            assert_eq!(action_norm, &vec![62.5]);
        }
        other => panic!("not the project's map: {other:?}"),
    }
    assert!(
        model
            .provenance
            .options
            .iter()
            .any(|o| o.starts_with("map=the project's")),
        "{:?}",
        model.provenance.options
    );
    let plant = Domain::Pendulum.plant();
    let test = |m: &bas_train::model::Model| {
        let (blob, _) = export(m).unwrap();
        let controller = load_controller(&blob).unwrap();
        let report = evaluate(plant.as_ref(), &blob_controller(&controller), 10, 7);
        report
    };
    let project = test(&model);
    assert_eq!(project.balanced_fraction, 1.0, "{project:?}");
    assert!(project.mean_return >= 2900.0, "{project:?}");
    cfg.features = FeatureSet::Thesis;
    cfg.kernel = bas_embedded::Kernel::Thesis;
    let thesis = test(&learn_with(cfg, Domain::Pendulum, 6000, 1));
    assert!(
        project.mean_return > thesis.mean_return,
        "{project:?} against {thesis:?}"
    );
}

/// The bicycle within 10,000 steps: both action variables searched online, every test
/// episode of 30,000 steps balanced (seeds 1–10 all do; one here).
#[test]
fn online_lspi_balances_the_bicycle() {
    let model = learn(Domain::Bicycle, 10_000, 3);
    let (blob, _) = export(&model).unwrap();
    let controller = load_controller(&blob).unwrap();
    let plant = Domain::Bicycle.plant();
    let report = evaluate(plant.as_ref(), &blob_controller(&controller), 2, 7);
    assert_eq!(report.balanced_fraction, 1.0, "{report:?}");
}

/// Exploration and the plant's noise come from one seeded stream: the same seed gives the
/// same weights bit for bit, another seed others; the Q form (the double integrator's) too.
#[test]
fn online_lspi_is_deterministic_in_its_seed() {
    for domain in [Domain::Pendulum, Domain::DoubleIntegrator] {
        let a = learn(domain, 1500, 4);
        let b = learn(domain, 1500, 4);
        let c = learn(domain, 1500, 5);
        let bits = |m: &bas_train::model::Model| -> Vec<u64> {
            m.weights.iter().map(|w| w.to_bits()).collect()
        };
        assert_eq!(bits(&a), bits(&b), "{domain:?}");
        assert_ne!(bits(&a), bits(&c), "{domain:?}");
        assert!(a.weights.iter().all(|w| w.is_finite()), "{domain:?}");
    }
}

/// `experiment --online`'s run: online LSPI (its own controller and its default model, the
/// project's map) and batch LSPI and FQI at the same interaction budgets, the batch
/// learners' random transitions cut at exactly the budget, the summary's x column in steps,
/// one row per curve.
#[test]
fn the_online_experiment_compares_at_equal_interaction_steps() {
    use bas_train::study::experiment::{run, ExperimentConfig};
    let out = std::env::temp_dir().join(format!("bas-online-exp-{}", std::process::id()));
    let mut cfg = ExperimentConfig::online(Domain::Pendulum, 2, out.clone());
    cfg.points = vec![1500, 3000];
    let o = run(&cfg).unwrap();
    assert_eq!(o.runs.len(), 4 * 2 * 2);
    assert!(o.runs.iter().all(|r| r.failed.is_none()), "{:?}", o.runs);
    let (data, episodes) =
        bas_train::data::collect_random_steps(Domain::Pendulum.plant().as_ref(), 1500, 1);
    assert_eq!(data.len(), 1500);
    assert!(
        episodes > 100,
        "random pendulum episodes are short: {episodes}"
    );
    let summary = std::fs::read_to_string(out.join("online-pendulum-summary.csv")).unwrap();
    assert!(summary.starts_with("method,steps,reps"), "{summary}");
    for row in [
        "online-lspi,3000,2",
        "online-lspi+full,3000,2",
        "bas-lspi,1500,2",
        "bas-fqi+full,1500,2",
    ] {
        assert!(summary.contains(row), "{row} not in {summary}");
    }
    // The project's map, fitted to the online transitions, beats the thesis map's own
    // online controller on average (measured at 10,000 steps: 2,944 against 2,825).
    let mean = |m: &str| {
        o.points
            .iter()
            .find(|p| p.method == m && p.episodes == 3000)
            .map(|p| p.mean_fixed)
            .unwrap()
    };
    assert!(
        mean("online-lspi+full") > mean("online-lspi"),
        "{:?}",
        o.points
    );
    let _ = std::fs::remove_dir_all(&out);
}
