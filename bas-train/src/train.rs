//! From a plant (or logged transitions) to a trained [`Model`].
use anyhow::{bail, Result};
use bas_embedded::action::Schedule;
use bas_embedded::{Kernel, Search};
use serde::{Deserialize, Serialize};

use crate::data::{collect_random, collect_random_discrete, with_mirror_images, Transition};
use crate::learn::{self, LearnOptions, Learned};
use crate::model::{grid, FeatureSpec, Model, Projection, Provenance, MODEL_FORMAT};
use crate::plant::{ActionVariable, Domain, Plant};
use crate::select::choose;
use crate::tree;

/// The learner.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// Action search with LSPI on the transformed samples.
    BasLspi,
    /// Action search with fitted (V or Q) iteration, linear least squares.
    BasFqi,
    /// Baseline: one combined Q(s, a) approximator, LSPI, maximised over every action.
    ExhaustiveLspi,
    /// Baseline: a 3-action LSPI controller (−50, 0, +50 N on the pendulum).
    CoarseLspi,
    /// Online LSPI in the tree: drives the plant itself for `--steps` steps, exploring at
    /// each level, improving the policy every few transitions.
    OnlineLspi,
}

impl Method {
    /// The method's default stopping rule and regularisation for a tree of `comparisons`
    /// levels a decision: FQI's, the baselines' plain LSPI, or LSPI with the ridge chosen
    /// from the data.
    pub fn learn_options(self, comparisons: u32) -> LearnOptions {
        match self {
            Method::BasFqi => LearnOptions::fqi(comparisons),
            Method::ExhaustiveLspi | Method::CoarseLspi => LearnOptions::baseline(),
            Method::BasLspi | Method::OnlineLspi => LearnOptions::lspi(),
        }
    }

    /// Command-line name.
    pub fn name(self) -> &'static str {
        match self {
            Method::BasLspi => "bas-lspi",
            Method::BasFqi => "bas-fqi",
            Method::ExhaustiveLspi => "exhaustive-lspi",
            Method::CoarseLspi => "coarse-lspi",
            Method::OnlineLspi => "online-lspi",
        }
    }
}

/// Which formulation of the transformed MDP.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, Serialize, Deserialize)]
pub enum Formulation {
    /// V values over the tree's nodes (chapter 5).
    V,
    /// Q values of the binary choice (appendix A).
    Q,
}

impl Formulation {
    /// The search a policy of this formulation decides by.
    pub fn search(self) -> Search {
        match self {
            Formulation::V => Search::BinaryV,
            Formulation::Q => Search::BinaryQ,
        }
    }
}

/// Everything a training run needs besides the data.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainConfig {
    /// The learner.
    pub method: Method,
    /// The formulation.
    pub formulation: Formulation,
    /// The RBF kernel (RBF feature maps only).
    pub kernel: Kernel,
    /// z-score the state before PCA (the spec's default).
    pub zscore: bool,
    /// Stopping rule; `None` takes the learner's defaults.
    pub learn: Option<LearnOptions>,
    /// The feature set.
    pub features: FeatureSet,
}

/// Which representation to learn with.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FeatureSet {
    /// The thesis's feature set per domain.
    Thesis,
    /// The project's representation: for the pendulum a richer map, a 7 × 8 grid of narrow
    /// Gaussians (σ = 0.35) over (pc/n_pc, u/n_u), 57 features (see [`full_features`]); the
    /// double integrator five more monomials, its samples near the controller's own states
    /// counted twice ([`crate::visits`]); the bicycle the thesis's map on two projections
    /// (see [`full_feature_candidates`]: several maps are chosen between by validation on
    /// the plant). On every plant symmetric under x ↦ −x (all three), each transition is
    /// learned with its mirror image too ([`TrainConfig::mirrors`]).
    #[value(
        help = "The project's representation: for the pendulum a 7 × 8 grid of narrow \
        Gaussians (σ = 0.35) over (pc/n_pc, u/n_u), 57 features, at three action widths; the \
        double integrator five more monomials, the samples near the controller's own states \
        counted twice; the bicycle the thesis's map on two projections \
        (several maps are trained and the one that earns most on the plant's validation \
        episodes kept). On every plant symmetric under x ↦ −x (all three), each transition is \
        learned with its mirror image too"
    )]
    Full,
}

impl FeatureSet {
    /// The kernel this set's map takes on `domain` when none is asked for: Gaussian for the
    /// pendulum's `full` map, the thesis's wherever the thesis's map is used (`thesis`, and
    /// `full` on the bicycle and the double integrator, whose maps are the thesis's RBF grid
    /// and polynomial ones). A Gaussian bicycle decides by its factor tables, slower and
    /// larger than the thesis kernel's general search and beyond the firmware budgets (the
    /// README has the figures).
    pub fn kernel(self, domain: Domain) -> Kernel {
        match (self, domain) {
            (FeatureSet::Full, Domain::Pendulum) => Kernel::Gaussian,
            _ => Kernel::Thesis,
        }
    }
}

impl TrainConfig {
    /// Whether this configuration learns from its transitions' mirror images too: the
    /// project's map (`--features full`) does, on a symmetric plant, for every learner but
    /// the coarse baseline (whose three actions are not the plant's code grid).
    pub fn mirrors(&self) -> bool {
        self.features == FeatureSet::Full && self.method != Method::CoarseLspi
    }

    /// Whether a fit that stops at its iteration limit keeps the best of its last iterates by
    /// validation ([`crate::select::best_iterate`]): the project's map (`--features full`,
    /// whose other choices are by validation too) under LSPI, whose policy iteration can
    /// cycle (FQI's value iteration creeps instead; its last iterate is kept).
    pub fn chooses_iterate(&self) -> bool {
        self.features == FeatureSet::Full
            && matches!(self.method, Method::BasLspi | Method::ExhaustiveLspi)
    }

    /// The stopping rule in force for a tree of `comparisons` levels a decision: the
    /// configured one or the learner's default.
    pub fn learn_options(&self, comparisons: u32) -> LearnOptions {
        self.learn
            .unwrap_or_else(|| self.method.learn_options(comparisons))
    }

    /// The thesis's choices for a domain with the map `features` and the kernel that map
    /// takes there ([`FeatureSet::kernel`]), as `train --features` has them.
    pub fn with_features(domain: Domain, method: Method, features: FeatureSet) -> TrainConfig {
        TrainConfig {
            features,
            kernel: features.kernel(domain),
            ..TrainConfig::thesis(domain, method)
        }
    }

    /// The thesis's choices for a domain.
    pub fn thesis(domain: Domain, method: Method) -> TrainConfig {
        TrainConfig {
            method,
            formulation: match domain {
                Domain::DoubleIntegrator => Formulation::Q,
                _ => Formulation::V,
            },
            kernel: Kernel::Thesis,
            zscore: true,
            learn: None,
            features: FeatureSet::Thesis,
        }
    }
}

/// The map of [`FeatureSet::Full`], fitted to the training states; for the pendulum its first
/// candidate (n_u = 50; [`full_feature_candidates`] has them all): the thesis's first principal
/// component, but a finer grid of narrower Gaussians (σ = 0.35 in units of n_pc and n_u, where
/// the thesis has σ = 1 with a coarse grid), over the thesis's range of the component
/// (n_pc = 1.5).
///
/// Measured while choosing it (pendulum, 1,000 episodes, BAS-LSPI, fixed point, 20 test
/// episodes, seed 7, before the mirror images): this map earns 2,857–2,943 over seeds 1–5
/// (mean 2,909) and 2,878 over seeds 1–10 (one seed 2,671). A narrower range, n_pc = 1.25,
/// earned more (2,926 over seeds 1–5, 2,919 over 1–10, chatter 6.9 N a step against 8.1), but
/// its closed loop stays so close to upright that fixed point chose f64's code on only
/// 99.89–99.93 % of the export's states (the bar is 99.9 %; 99.90–99.97 % with the Gaussian
/// computed exactly, so the node tables' 24-bit entries are the rest); n_pc = 1.15 and 1.35
/// gave 2,918 and 2,910, 1.0 and 0.75 2,887 and 2,820 (seeds 1–5), 2.0 2,470. Grids over
/// *both* principal components (5 × 5 × 6, either kernel, several widths) never balanced
/// (≤ 100 steps), σ = 0.45 or 0.3 instead of 0.35 lose 100–300, 8 × 8 centres (σ = 0.3) 140,
/// and centres closer together near the middle (state or action) gained nothing beyond the
/// seeds' spread.
pub fn full_features(
    domain: Domain,
    data: &[Transition],
    cfg: &TrainConfig,
) -> Result<FeatureSpec> {
    match domain {
        Domain::Pendulum => pendulum_full(data, cfg),
        // The thesis's map already balances every test episode; a 5 × 4 × 4 Gaussian grid
        // (σ = 0.5) lost one seed in three, so the bicycle keeps it.
        Domain::Bicycle => thesis_features(domain, data, cfg),
        Domain::DoubleIntegrator => Ok(double_integrator_full(thesis_features(domain, data, cfg)?)),
    }
}

/// The maps `--features full` trains for a built-in plant, each with a label, the best kept
/// by validation ([`train_on`]): for the pendulum one per action width of
/// [`PENDULUM_ACTION_WIDTHS`]; for the bicycle the thesis's map on its first principal
/// component and on [`BICYCLE_EQUAL_DIRECTION`]; for the double integrator
/// [`full_features`] alone.
pub fn full_feature_candidates(
    domain: Domain,
    data: &[Transition],
    cfg: &TrainConfig,
) -> Result<Vec<(String, FeatureSpec)>> {
    match domain {
        Domain::Pendulum => {
            let map = pendulum_full(data, cfg)?;
            Ok(PENDULUM_ACTION_WIDTHS
                .iter()
                .map(|&n_u| {
                    let mut m = map.clone();
                    if let FeatureSpec::Rbf { action_norm, .. } = &mut m {
                        *action_norm = vec![n_u];
                    }
                    (format!("n_u={n_u}"), m)
                })
                .collect())
        }
        Domain::Bicycle => {
            let pca = thesis_features(domain, data, cfg)?;
            let mut equal = pca.clone();
            if let FeatureSpec::Rbf { projection, .. } = &mut equal {
                projection.components = vec![BICYCLE_EQUAL_DIRECTION.to_vec()];
            }
            Ok(vec![
                ("projection=pca".to_string(), pca),
                ("projection=equal".to_string(), equal),
            ])
        }
        Domain::DoubleIntegrator => Ok(vec![(
            "polynomial".to_string(),
            full_features(domain, data, cfg)?,
        )]),
    }
}

/// The project's map where no validation episodes choose among [`full_feature_candidates`]
/// (online learning, whose budget has no steps to spare, and logged data, with no plant to
/// run): [`full_features`], the pendulum's with the widest of [`PENDULUM_ACTION_WIDTHS`], the
/// one BAS-FQI did best with on every seed of the online measurements (online/project_map.rs
/// has them).
pub fn full_features_without_validation(
    domain: Domain,
    data: &[Transition],
    cfg: &TrainConfig,
) -> Result<FeatureSpec> {
    let mut map = full_features(domain, data, cfg)?;
    if let (Domain::Pendulum, FeatureSpec::Rbf { action_norm, .. }) = (domain, &mut map) {
        *action_norm = vec![PENDULUM_ACTION_WIDTHS[PENDULUM_ACTION_WIDTHS.len() - 1]];
    }
    Ok(map)
}

/// The second projection of the bicycle's `--features full` candidates: equal weights on the
/// z-scored (θ, θ̇, ω, ω̇), the handlebar's against the tilt's. It is the direction the first
/// principal component of random episodes' states settles on with enough of them (within
/// ±0.05 from 50 episodes); from 20 it wanders (seed 1: the tilt's sign flipped; seed 2:
/// 0.33 on θ), and so does the controller.
///
/// Measured while choosing it (BAS-LSPI, 20 episodes, mirror images learned too, 5 test
/// episodes of 30,000 steps, seeds 1–10): the principal component alone balances 9 seeds
/// (seed 2 falls), this direction alone 8 (seeds 5 and 9 fall); kept by validation, 10.
pub const BICYCLE_EQUAL_DIRECTION: [f64; 4] = [0.5, 0.5, -0.5, -0.5];

/// The action widths n_u (N) of the pendulum's `--features full` candidates: the force in
/// units of n_u has the grid's 8 centres in [−1, 1], so a larger n_u puts them wider apart
/// (the outer ones beyond ±50 N) and makes every Gaussian wider in force.
///
/// Measured while choosing them (BAS-LSPI, 1,000 episodes, fixed point, 20 test episodes,
/// seed 7; seeds 1–10): each width alone ends either near the linear feedback (2,930–2,948,
/// chatter 4–6 N a step) or on a chattering controller (2,670–2,900, 9–24 N), on different
/// seeds: n_u = 50 on seeds 2 and 10, 56 on 5 and 10, 62.5 on 5 and 9 (means 2,919, 2,903,
/// 2,889; 75: 2,755). Kept by validation, the three earn 2,943 (2,930–2,948), chatter 4.9.
pub const PENDULUM_ACTION_WIDTHS: [f64; 3] = [50.0, 56.0, 62.5];

/// The pendulum's richer map, with the first of [`PENDULUM_ACTION_WIDTHS`].
fn pendulum_full(data: &[Transition], cfg: &TrainConfig) -> Result<FeatureSpec> {
    let states: Vec<Vec<f64>> = data.iter().map(|t| t.state.clone()).collect();
    let projection = Projection::pca(&states, 1, cfg.zscore)?;
    Ok(FeatureSpec::Rbf {
        state_norm: vec![1.5],
        state_centres: vec![grid(7)],
        projection,
        action_norm: vec![PENDULUM_ACTION_WIDTHS[0]],
        action_centres: vec![grid(8)],
        sigma: PENDULUM_FULL_SIGMA,
        kernel: cfg.kernel,
        limit: FeatureSpec::rbf_limit(PENDULUM_FULL_SIGMA, cfg.kernel),
    })
}

/// The width of the pendulum's `--features full` Gaussians, in units of n_pc and n_u.
const PENDULUM_FULL_SIGMA: f64 = 0.35;

/// The width of the thesis's pendulum grid (5 × 6 centres, spaced 0.5 and 0.4) with the
/// Gaussian kernel, in units of n_pc and n_u. The thesis's σ = 1 belongs to its own kernel,
/// exp(-r/2), whose value falls off linearly in the distance; the Gaussian of σ = 1 over
/// centres half a unit apart is almost a quadratic, an ill-conditioned basis: its fits had
/// weights of ±600 (Σ|w| ≈ 7,500) for values below 50, so fixed point chose f64's code on
/// only 98.7-99.7 % of closed-loop states, and one test episode in twenty fell.
///
/// Measured while choosing it (pendulum, 1,000 episodes, the controller chosen by
/// validation, fixed point, 20 test episodes, seed 7; seeds 1-10): σ = 1 mean 2,425 over
/// seeds 1-5 with falls; 0.22 falls on four seeds of five; 0.28, 0.3, 0.35, 0.42 all balance
/// every episode, 0.3 with a mean of 2,805 over seeds 1-10 (2,578-2,887) and Σ|w| 69-197,
/// fixed point agreeing with f64 on 99.99 % or more of the export's closed-loop states.
/// (The bicycle's 3 × 3 × 3 Gaussian grid keeps σ = 1: 0.6 balanced fewer seeds from
/// 20 episodes.)
pub const PENDULUM_GAUSSIAN_SIGMA: f64 = 0.3;

/// The double integrator's map of [`FeatureSet::Full`]: the thesis's twelve monomials of
/// (p, v, a) and five more of higher degree in the search point a: a³, a⁴, p·v·a², p·a³,
/// v·a³. What the tree's Q form learns at a node is the best value of a subtree, a quadratic
/// clipped to the subtree's interval of actions, which a quadratic in a fits poorly.
///
/// Measured while choosing them (BAS-LSPI, 1,000 episodes, the mirror images learned too,
/// from (1, 0) for 200 steps, fixed point): the thesis's twelve −3.75 over seeds 1–10 and
/// −3.69 over seeds 11–20; with the five −3.58 and −3.51 (the discounted LQR −3.37); a³ alone
/// −3.68, a³ and a⁴ −3.62 and −3.58. Terms of the state alone hurt (p² and v²: seven seeds of
/// ten left the region), so did every monomial of degree ≤ 4 with a in it (24 a block: most
/// seeds left it), and a⁵ is beyond the firmware's degree 4.
fn double_integrator_full(mut thesis: FeatureSpec) -> FeatureSpec {
    if let FeatureSpec::Poly { terms, .. } = &mut thesis {
        terms.extend([
            vec![0, 0, 3],
            vec![0, 0, 4],
            vec![1, 1, 2],
            vec![1, 0, 3],
            vec![0, 1, 3],
        ]);
    }
    thesis
}

/// The thesis's feature map for a built-in domain, fitted to the training states.
pub fn thesis_features(
    domain: Domain,
    data: &[Transition],
    cfg: &TrainConfig,
) -> Result<FeatureSpec> {
    let states: Vec<Vec<f64>> = data.iter().map(|t| t.state.clone()).collect();
    Ok(match domain {
        Domain::Pendulum => FeatureSpec::thesis_rbf(
            Projection::pca(&states, 1, cfg.zscore)?,
            1.5,
            vec![50.0],
            grid(5),
            vec![grid(6)],
            cfg.kernel,
            match cfg.kernel {
                Kernel::Thesis => 1.0,
                Kernel::Gaussian => PENDULUM_GAUSSIAN_SIGMA,
            },
        ),
        Domain::Bicycle => FeatureSpec::thesis_rbf(
            Projection::pca(&states, 1, cfg.zscore)?,
            2.0 / 3.0,
            vec![2.0, 0.02],
            grid(3),
            vec![grid(3), grid(3)],
            cfg.kernel,
            1.0,
        ),
        Domain::DoubleIntegrator => FeatureSpec::Poly {
            projection: Projection::identity(vec![0.0, 0.0], vec![1.0, 1.0]),
            state_norm: vec![1.0, 1.0],
            action_norm: vec![1.0],
            // (1, p, v, a, p²a, v²a, a², pv, pa, va, a²p, a²v): exponents of (p, v, a).
            terms: vec![
                vec![0, 0, 0],
                vec![1, 0, 0],
                vec![0, 1, 0],
                vec![0, 0, 1],
                vec![2, 0, 1],
                vec![0, 2, 1],
                vec![0, 0, 2],
                vec![1, 1, 0],
                vec![1, 0, 1],
                vec![0, 1, 1],
                vec![1, 0, 2],
                vec![0, 1, 2],
            ],
            limit: 1.25,
        },
    })
}

/// Learn weights for `skeleton` (a model whose weights are ignored) from `data`.
pub fn fit(
    mut skeleton: Model,
    data: &[Transition],
    cfg: &TrainConfig,
    progress: impl FnMut(usize),
) -> Result<(Model, Learned, usize)> {
    if data.is_empty() {
        bail!("no transitions to learn from");
    }
    skeleton.search = cfg.formulation.search();
    skeleton.weights.clear();
    let policy = skeleton.compile()?;
    let opts = cfg.learn_options(policy.action().comparisons());
    let (learned, samples) = match cfg.formulation {
        Formulation::V => {
            let s = tree::v_samples(&policy, data, skeleton.gamma)?;
            let n = s.phi.nrows();
            let l = match cfg.method {
                Method::BasLspi
                | Method::ExhaustiveLspi
                | Method::CoarseLspi
                | Method::OnlineLspi => learn::lspi_v(&s, opts, progress),
                Method::BasFqi => learn::fqi_v(&s, opts, progress),
            };
            (l, n)
        }
        Formulation::Q => {
            let s = tree::q_samples(&policy, data, skeleton.gamma)?;
            let n = s.phi.nrows();
            let l = match cfg.method {
                Method::BasLspi
                | Method::ExhaustiveLspi
                | Method::CoarseLspi
                | Method::OnlineLspi => learn::lspi_q(&s, opts, progress),
                Method::BasFqi => learn::fqi_q(&s, opts, progress),
            };
            (l, n)
        }
    };
    skeleton.weights = learned.weights.clone();
    skeleton.compile()?;
    Ok((skeleton, learned, samples))
}

/// A model skeleton for a plant: names, actions, γ, features; weights empty.
pub fn skeleton(
    state_names: Vec<String>,
    actions: Vec<ActionVariable>,
    schedule: Schedule,
    gamma: f64,
    features: FeatureSpec,
    provenance: Provenance,
) -> Model {
    Model {
        format: MODEL_FORMAT.to_string(),
        state_names,
        actions,
        schedule,
        gamma,
        search: Search::BinaryV,
        features,
        weights: Vec::new(),
        provenance,
        calibration_states: Vec::new(),
    }
}

/// Every k-th training state, at most 500 of them (deterministic).
pub fn calibration_sample(data: &[Transition]) -> Vec<Vec<f64>> {
    let k = data.len().div_ceil(500).max(1);
    data.iter().step_by(k).map(|t| t.state.clone()).collect()
}

/// Collect random episodes from a built-in plant and train on them.
pub fn train_domain(
    domain: Domain,
    plant: &dyn Plant,
    episodes: usize,
    seed: u64,
    cfg: &TrainConfig,
    options: Vec<String>,
    progress: impl FnMut(usize),
) -> Result<Model> {
    if episodes == 0 {
        bail!("--episodes must be at least 1");
    }
    if cfg.method == Method::OnlineLspi {
        bail!("online-lspi collects its own samples: it takes an interaction budget (train --steps), not random episodes");
    }
    let coarse = if cfg.method == Method::CoarseLspi {
        Some(crate::baseline::coarse_actions(domain)?)
    } else {
        None
    };
    let data = match &coarse {
        Some(actions) => collect_random_discrete(plant, actions, episodes, seed),
        None => collect_random(plant, episodes, seed),
    };
    train_on(
        domain,
        plant,
        data,
        (episodes, seed),
        cfg,
        options,
        progress,
    )
}

/// Train on random transitions `data` of a built-in plant: `source` is how many episodes
/// they are and the seed they came from (the coarse baseline's must come from
/// [`collect_random_discrete`]).
pub fn train_on(
    domain: Domain,
    plant: &dyn Plant,
    data: Vec<Transition>,
    (episodes, seed): (usize, u64),
    cfg: &TrainConfig,
    options: Vec<String>,
    progress: impl FnMut(usize),
) -> Result<Model> {
    let Some(w) = crate::visits::recipe(domain, cfg) else {
        return fit_transitions(
            domain,
            plant,
            data,
            (episodes, seed),
            cfg,
            options,
            progress,
        );
    };
    // The samples weighted towards the controller's own states (see `visits`); every
    // round's controller is a candidate, the unweighted first fit too, and the one that
    // earns most on the validation episodes is kept, as the feature map and the learner are.
    let mut progress = progress;
    let at = (episodes, seed);
    let mut model = fit_transitions(
        domain,
        plant,
        data.clone(),
        at,
        cfg,
        options.clone(),
        &mut progress,
    )?;
    // Mirror images of the visited states where the transitions' mirror images are learned.
    let mirrored = cfg.mirrors() && crate::data::has_mirror_images(plant);
    let mut visited = Vec::new();
    let mut rounds = vec![("round 0".to_string(), model.clone())];
    for round in 1..=w.rounds {
        visited.extend(crate::visits::visited_states(plant, &model, seed)?);
        let doubled = crate::visits::doubled_near(&data, &visited, w.radius, mirrored);
        let mut opts = options.clone();
        opts.push(format!(
            "visits=round {round} of {}: {} transitions within {} of the controllers' validation states counted twice",
            w.rounds,
            doubled.len() - data.len(),
            w.radius
        ));
        model = fit_transitions(domain, plant, doubled, at, cfg, opts, &mut progress)?;
        model.provenance.transitions = data.len();
        rounds.push((format!("round {round}"), model.clone()));
    }
    choose(plant, seed, "visits round", rounds).map(|(model, _)| model)
}

/// [`train_on`] without the weighting: one fit of `data`.
fn fit_transitions(
    domain: Domain,
    plant: &dyn Plant,
    data: Vec<Transition>,
    (episodes, seed): (usize, u64),
    cfg: &TrainConfig,
    mut options: Vec<String>,
    progress: impl FnMut(usize),
) -> Result<Model> {
    let coarse = if cfg.method == Method::CoarseLspi {
        Some(crate::baseline::coarse_actions(domain)?)
    } else {
        None
    };
    let transitions = data.len();
    // The mirror images where the plant and its action grid are symmetric, and the
    // provenance option that says which.
    let data = if cfg.mirrors() {
        match with_mirror_images(plant, data) {
            Ok(all) => {
                options.push(format!("mirror=on ({transitions} mirror images)"));
                all
            }
            Err(data) => {
                options.push(
                    "mirror=off (the plant or its action grid is not symmetric about 0)"
                        .to_string(),
                );
                data
            }
        }
    } else {
        data
    };
    let maps = match cfg.method {
        Method::CoarseLspi => vec![(String::new(), crate::baseline::coarse_features(domain)?)],
        _ if cfg.features == FeatureSet::Full => full_feature_candidates(domain, &data, cfg)?,
        _ => vec![(String::new(), thesis_features(domain, &data, cfg)?)],
    };
    let mut actions = plant.action_variables();
    if let Some(c) = &coarse {
        actions = actions
            .iter()
            .map(|v| crate::baseline::coarse_action_variable(v, c.len()))
            .collect();
    }
    let lspi = cfg.learn_options(crate::plant::comparisons(&actions));
    let mut progress = progress;
    let mut fit_map = |features: FeatureSpec| -> Result<Model> {
        let provenance = Provenance {
            method: cfg.method.name().to_string(),
            source: plant.name().to_string(),
            episodes,
            seed,
            transitions,
            samples: 0,
            iterations: 0,
            converged: false,
            options: options.clone(),
            tool: concat!("bas-train ", env!("CARGO_PKG_VERSION")).to_string(),
        };
        let sk = skeleton(
            plant.state_names(),
            actions.clone(),
            plant.schedule(),
            plant.gamma(),
            features,
            provenance,
        );
        let (mut model, learned, samples) = match (cfg.method, &coarse) {
            (Method::ExhaustiveLspi, _) => {
                crate::baseline::fit_exhaustive(sk, &data, lspi, &mut progress)?
            }
            (Method::CoarseLspi, Some(c)) => {
                crate::baseline::fit_coarse(sk, &data, c.len(), lspi, &mut progress)?
            }
            _ => fit(sk, &data, cfg, &mut progress)?,
        };
        record_outcome(&mut model, &data, &learned, samples);
        if cfg.chooses_iterate() {
            model = crate::select::best_iterate(plant, model, &learned, seed)?;
        }
        Ok(model)
    };
    if let [(_, map)] = maps.as_slice() {
        return fit_map(map.clone());
    }
    // Several maps (the pendulum's action widths, the bicycle's projections): the one whose
    // controller earns most on the plant's validation episodes, as the learner is chosen.
    let candidates = maps
        .into_iter()
        .map(|(label, map)| Ok((label, fit_map(map)?)))
        .collect::<Result<Vec<_>>>()?;
    choose(plant, seed, "feature map", candidates).map(|(model, _)| model)
}

/// Write what learning did into the model: calibration states, sample and iteration
/// counts, convergence, and any ridge that had to be added.
pub fn record_outcome(model: &mut Model, data: &[Transition], learned: &Learned, samples: usize) {
    model.calibration_states = calibration_sample(data);
    model.provenance.samples = samples;
    model.provenance.iterations = learned.iterations;
    model.provenance.converged = learned.converged;
    if learned.ridge_used > 0.0 {
        model
            .provenance
            .options
            .push(format!("ridge={:e}", learned.ridge_used));
    }
}
