//! `bas-train train`: learn a controller from random episodes of a built-in plant
//! (`--domain`), or from logged transitions and their plant spec (`--data`, `--spec`).
use std::path::{Path, PathBuf};

use anyhow::{bail, Result};
use bas_train::model::Model;
use bas_train::online::OnlineOptions;
use bas_train::plant::options::{ActionOptions, PlantOptions};
use bas_train::plant::Domain;
use bas_train::select::{train_chosen, validation_seed, CANDIDATES, VALIDATION_EPISODES};
use bas_train::train::{FeatureSet, Formulation, Method, TrainConfig};
use indicatif::{ProgressBar, ProgressStyle};

use super::Collection;

#[derive(clap::Args)]
#[command(mut_arg("episodes", |a| a.help("Random training episodes")))]
pub struct TrainArgs {
    /// The plant (or --data and --spec for your own).
    #[arg(long, value_enum, required_unless_present = "data")]
    domain: Option<Domain>,
    /// Logged transitions (CSV) to learn from instead of a built-in plant; needs --spec.
    /// Several logs of the plant (random and exploring ones) learn together: `--data a.csv
    /// b.csv` or `--data a.csv --data b.csv`.
    #[arg(long, num_args = 1.., requires = "spec", conflicts_with_all = ["domain", "method", "formulation", "kernel", "raw_pca", "episodes", "seed", "levels", "schedule"])]
    data: Vec<PathBuf>,
    /// The plant spec (TOML): the columns of --data, the action grid, γ, features, learner.
    #[arg(long, requires = "data")]
    spec: Option<PathBuf>,
    #[command(flatten)]
    learner: Learner,
    #[command(flatten)]
    collection: Collection,
    /// The interaction budget of `--method online-lspi`: plant steps over every episode
    /// (an episode ends at a fall or at the test horizon; `--episodes` caps their number).
    #[arg(long, conflicts_with = "data")]
    steps: Option<usize>,
    /// Where to write the model file (JSON).
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    plant: PlantOptions,
    #[command(flatten)]
    actions: ActionOptions,
}

/// The learner and its features (`train --domain`; `demo` fixes them).
#[derive(clap::Args)]
pub(super) struct Learner {
    /// The learner [default: bas-lspi and bas-fqi both trained on the same episodes, and the
    /// one whose controller earns more on 10 validation episodes of the plant kept]
    #[arg(long, value_enum)]
    pub(super) method: Option<Method>,
    /// V or Q formulation (default: the thesis's choice, V; Q for the double integrator).
    #[arg(long, value_enum)]
    pub(super) formulation: Option<Formulation>,
    /// The RBF kernel (default: the thesis's, and Gaussian for the pendulum's `--features full`).
    #[arg(long, value_enum)]
    pub(super) kernel: Option<KernelArg>,
    /// PCA on raw units instead of z-scored states (the spec explains why the default is z-scored).
    #[arg(long)]
    pub(super) raw_pca: bool,
    /// The feature set: the thesis's, or the project's richer map [default: thesis; full for
    /// online-lspi, which explores with the thesis's map and fits the project's at the end]
    #[arg(long, value_enum)]
    pub(super) features: Option<FeatureSet>,
}

impl Learner {
    /// The kernel asked for, or the map's own ([`FeatureSet::kernel`]).
    fn kernel(&self, domain: Domain) -> bas_embedded::Kernel {
        match self.kernel {
            Some(KernelArg::Gaussian) => bas_embedded::Kernel::Gaussian,
            Some(KernelArg::Thesis) => bas_embedded::Kernel::Thesis,
            None => self.features().kernel(domain),
        }
    }

    /// The feature set asked for, or the learner's default: the project's map for
    /// online-lspi (the thesis has no online experiment; measured, its map's online
    /// controllers stay near 2,835 on the pendulum where the project's reach 2,94x, the
    /// README has the figures), the thesis's for the thesis's learners.
    fn features(&self) -> FeatureSet {
        self.features.unwrap_or(match self.method {
            Some(Method::OnlineLspi) => FeatureSet::Full,
            _ => FeatureSet::Thesis,
        })
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub(super) enum KernelArg {
    /// exp(-‖x-c‖/2σ²), distance not squared (as printed in the thesis)
    Thesis,
    /// exp(-‖x-c‖²/2σ²)
    Gaussian,
}

pub fn run(args: TrainArgs) -> Result<()> {
    match args {
        TrainArgs {
            data,
            spec: Some(spec),
            out,
            ..
        } if !data.is_empty() => train_logged(&data, &spec, &out),
        TrainArgs {
            domain: Some(domain),
            learner,
            collection,
            steps,
            out,
            plant,
            actions,
            ..
        } => {
            let model = match (learner.method, steps) {
                (Some(Method::OnlineLspi), Some(steps)) => {
                    train_online(domain, &learner, &collection, &plant, &actions, steps)?
                }
                (Some(Method::OnlineLspi), None) => {
                    bail!("--method online-lspi needs its interaction budget, --steps N")
                }
                (m, Some(_)) => bail!(
                    "--steps is the interaction budget of --method online-lspi; {} learns from --episodes random episodes",
                    m.map_or("train without --method", Method::name)
                ),
                (_, None) => train_model(domain, &learner, &collection, &plant, &actions)?,
            };
            model.save(&out)?;
            print_train(&model, &out);
            Ok(())
        }
        TrainArgs { .. } => bail!("train: give --domain, or --data with --spec"),
    }
}

fn bar(len: u64, what: &str) -> ProgressBar {
    let pb = ProgressBar::new(len);
    pb.set_style(
        ProgressStyle::with_template("{msg:>12} [{bar:30}] {pos}/{len} {elapsed}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    pb.set_message(what.to_string());
    pb
}

/// Collect the random episodes of `domain` and learn a controller, with a progress bar.
pub(super) fn train_model(
    domain: Domain,
    learner: &Learner,
    collection: &Collection,
    plant_options: &PlantOptions,
    actions: &ActionOptions,
) -> Result<Model> {
    let plant = actions.apply(plant_options.build(domain))?;
    let cfg = config(domain, learner);
    let comparisons = bas_train::plant::comparisons(&plant.action_variables());
    let methods = match learner.method {
        Some(m) => vec![m],
        None => CANDIDATES.to_vec(),
    };
    let limit: usize = methods
        .iter()
        .map(|m| {
            TrainConfig {
                method: *m,
                ..cfg.clone()
            }
            .learn_options(comparisons)
            .max_iterations
        })
        .sum();
    let names: Vec<&str> = methods.iter().map(|m| m.name()).collect();
    let pb = bar(limit as u64, &names.join("+"));
    let mut options = plant_options.describe(domain);
    options.extend([
        format!("formulation={:?}", cfg.formulation),
        format!("kernel={:?}", cfg.kernel),
        format!("pca={}", if cfg.zscore { "z-scored" } else { "raw" }),
        format!("features={:?}", cfg.features),
    ]);
    let (model, candidates) = train_chosen(
        domain,
        plant.as_ref(),
        (collection.episodes, collection.seed),
        &cfg,
        &methods,
        options,
        |i| pb.set_position(i as u64),
    )?;
    pb.finish_and_clear();
    if !candidates.is_empty() {
        let figures: Vec<String> = candidates
            .iter()
            .map(|c| {
                format!(
                    "{} {:.1} ({:.0} % balanced)",
                    c.method.name(),
                    c.validation.mean_return,
                    100.0 * c.validation.balanced_fraction
                )
            })
            .collect();
        println!(
            "chose {} by validation on {VALIDATION_EPISODES} episodes of the plant (seed {}): {}",
            model.provenance.method,
            validation_seed(collection.seed),
            figures.join(", ")
        );
    }
    Ok(model)
}

/// The configuration `--domain` and the learner's options ask for (without `--method`, the
/// first candidate's; [`train_chosen`] sets each candidate's own).
fn config(domain: Domain, learner: &Learner) -> TrainConfig {
    let mut cfg = TrainConfig::thesis(domain, learner.method.unwrap_or(CANDIDATES[0]));
    if let Some(f) = learner.formulation {
        cfg.formulation = f;
    }
    cfg.kernel = learner.kernel(domain);
    cfg.zscore = !learner.raw_pca;
    cfg.features = learner.features();
    cfg
}

/// Learn online for `steps` plant steps, with a progress bar.
fn train_online(
    domain: Domain,
    learner: &Learner,
    collection: &Collection,
    plant_options: &PlantOptions,
    actions: &ActionOptions,
    steps: usize,
) -> Result<Model> {
    let plant = actions.apply(plant_options.build(domain))?;
    let cfg = config(domain, learner);
    let mut opts = OnlineOptions::for_steps(steps);
    opts.episodes = Some(collection.episodes);
    let pb = bar(steps as u64, cfg.method.name());
    let (mut model, _) = bas_train::online::train_online(
        domain,
        plant.as_ref(),
        collection.seed,
        &cfg,
        opts,
        |i| pb.set_position(i as u64),
    )?;
    pb.finish_and_clear();
    model
        .provenance
        .options
        .extend(plant_options.describe(domain));
    model.provenance.options.extend([
        format!("formulation={:?}", cfg.formulation),
        format!("kernel={:?}", cfg.kernel),
        format!("features={:?}", cfg.features),
    ]);
    Ok(model)
}

pub(super) fn print_train(model: &Model, out: &Path) {
    let p = &model.provenance;
    if p.method == Method::OnlineLspi.name() {
        println!(
            "trained {} on {}: {} episodes, {} transitions (interaction steps), {} tree samples, {} policy improvements, {} weights -> {}",
            p.method, p.source, p.episodes, p.transitions, p.samples, p.iterations, model.weights.len(), out.display()
        );
        if let Some(map) = p.options.iter().find_map(|o| o.strip_prefix("map=")) {
            println!("  model: {map}");
        }
        return;
    }
    println!(
        "trained {} on {}: {} episodes, {} transitions, {} tree samples, {} iterations ({}), {} weights -> {}",
        p.method,
        p.source,
        p.episodes,
        p.transitions,
        p.samples,
        p.iterations,
        if p.converged { "converged" } else { "iteration limit" },
        model.weights.len(),
        out.display()
    );
}

fn train_logged(data: &[PathBuf], spec: &Path, out: &Path) -> Result<()> {
    let (model, reports, check) = bas_train::import::train_from_files(data, spec, |_| {})?;
    model.save(out)?;
    for (path, report) in data.iter().zip(&reports) {
        println!("{}: {report}", path.display());
    }
    let p = &model.provenance;
    println!(
        "trained {} on {}: {} transitions, {} tree samples, {} iterations ({}), {} weights -> {}",
        p.method,
        p.source,
        p.transitions,
        p.samples,
        p.iterations,
        if p.converged {
            "converged"
        } else {
            "iteration limit"
        },
        model.weights.len(),
        out.display()
    );
    // What the spec's `mirror` and `fit` did, as the provenance records it.
    let how: Vec<&str> = p
        .options
        .iter()
        .filter(|o| o.starts_with("mirror=") || o.starts_with("fit="))
        .map(String::as_str)
        .collect();
    if !how.is_empty() {
        println!("  {}", how.join("; "));
    }
    // Last, where it is seen: whether the controller holds a model of the logs.
    match check {
        Ok(check) => println!("{check}"),
        Err(e) => println!("no pre-flight check: {e:#}"),
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn learner(kernel: Option<KernelArg>, features: FeatureSet) -> Learner {
        Learner {
            method: None,
            formulation: None,
            kernel,
            raw_pca: false,
            features: Some(features),
        }
    }

    /// Without `--features`, the thesis's learners take the thesis's map and online-lspi the
    /// project's, with the kernel that map takes.
    #[test]
    fn the_default_features_are_the_learners_own() {
        let mut l = learner(None, FeatureSet::Thesis);
        l.features = None;
        assert_eq!(l.features(), FeatureSet::Thesis);
        l.method = Some(Method::BasFqi);
        assert_eq!(l.features(), FeatureSet::Thesis);
        l.method = Some(Method::OnlineLspi);
        assert_eq!(l.features(), FeatureSet::Full);
        assert_eq!(l.kernel(Domain::Pendulum), bas_embedded::Kernel::Gaussian);
        l.features = Some(FeatureSet::Thesis);
        assert_eq!(l.features(), FeatureSet::Thesis);
    }

    #[test]
    fn the_default_kernel_is_the_maps_own() {
        use bas_embedded::Kernel::{Gaussian, Thesis};
        let full = learner(None, FeatureSet::Full);
        assert_eq!(full.kernel(Domain::Pendulum), Gaussian);
        // The bicycle keeps the thesis's map under `full`; the double integrator's is
        // polynomial (the kernel is not used).
        assert_eq!(full.kernel(Domain::Bicycle), Thesis);
        assert_eq!(full.kernel(Domain::DoubleIntegrator), Thesis);
        assert_eq!(
            learner(None, FeatureSet::Thesis).kernel(Domain::Pendulum),
            Thesis
        );
        let asked = learner(Some(KernelArg::Gaussian), FeatureSet::Thesis);
        assert_eq!(asked.kernel(Domain::Bicycle), Gaussian);
        let asked = learner(Some(KernelArg::Thesis), FeatureSet::Full);
        assert_eq!(asked.kernel(Domain::Pendulum), Thesis);
    }
}
