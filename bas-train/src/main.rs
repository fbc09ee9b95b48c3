//! `bas-train`: train, export, inspect and run binary-action-search controllers.
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use bas_embedded::blob::Header;
use bas_embedded::{Features, Search};
use bas_train::eval::{self, evaluate};
use bas_train::export::{export, load_blob};
use bas_train::model::Model;
use bas_train::plant::options::PlantOptions;
use bas_train::plant::Domain;
use bas_train::train::{train_domain, FeatureSet, Formulation, Method, TrainConfig};
use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};

#[derive(Parser)]
#[command(
    name = "bas-train",
    version,
    about = "Train binary-action-search controllers and export them for microcontrollers"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum KernelArg {
    /// exp(-‖x-c‖/2σ²), distance not squared (as printed in the thesis)
    Thesis,
    /// exp(-‖x-c‖²/2σ²)
    Gaussian,
}

#[derive(Subcommand)]
enum Command {
    /// Collect random episodes from a plant and learn a controller.
    Train {
        /// The plant (or --data and --spec for your own).
        #[arg(long, value_enum, required_unless_present = "data")]
        domain: Option<Domain>,
        /// Logged transitions (CSV) to learn from instead of a built-in plant; needs --spec.
        #[arg(long, requires = "spec", conflicts_with_all = ["domain", "method", "formulation", "kernel", "raw_pca", "episodes", "seed"])]
        data: Option<PathBuf>,
        /// The plant spec (TOML): the columns of --data, the action grid, γ, features, learner.
        #[arg(long, requires = "data")]
        spec: Option<PathBuf>,
        /// The learner.
        #[arg(long, value_enum, default_value = "bas-lspi")]
        method: Method,
        /// V or Q formulation (default: the thesis's choice, V; Q for the double integrator).
        #[arg(long, value_enum)]
        formulation: Option<Formulation>,
        /// The RBF kernel (default: the thesis's for `--features thesis`, Gaussian for `full`).
        #[arg(long, value_enum)]
        kernel: Option<KernelArg>,
        /// PCA on raw units instead of z-scored states (the spec explains why the default is z-scored).
        #[arg(long)]
        raw_pca: bool,
        /// The feature set: the thesis's, or the project's richer map.
        #[arg(long, value_enum, default_value = "thesis")]
        features: FeatureSet,
        /// Random training episodes.
        #[arg(long, default_value_t = 1000)]
        episodes: usize,
        /// Seed of sample collection.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Where to write the model file (JSON).
        #[arg(long)]
        out: PathBuf,
        #[command(flatten)]
        plant: PlantOptions,
    },
    /// Log random episodes of a built-in plant to a CSV, with a plant spec to train from it.
    Sample {
        /// The plant.
        #[arg(long, value_enum)]
        domain: Domain,
        /// Random episodes (the same ones `train --domain` collects for this seed).
        #[arg(long, default_value_t = 1000)]
        episodes: usize,
        /// Seed of sample collection.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Where to write the transitions (CSV).
        #[arg(long)]
        out: PathBuf,
        /// Where to write the plant spec (default: --out with the extension .toml).
        #[arg(long)]
        spec_out: Option<PathBuf>,
    },
    /// Quantise a model file to the blob the microcontroller loads.
    Export {
        /// The model file.
        model: PathBuf,
        /// Where to write the blob.
        #[arg(long)]
        out: PathBuf,
        /// Also print the quantisation report as one JSON object, the last line.
        #[arg(long)]
        json: bool,
    },
    /// Show what is inside a blob.
    Inspect {
        /// The blob.
        blob: PathBuf,
    },
    /// Hardware-in-the-loop: read states on stdin (one per line), answer codes and values.
    Act {
        /// The blob.
        #[arg(long)]
        policy: PathBuf,
    },
    /// The main job on built-in defaults: train the pendulum, export, run in fixed point, plot.
    Demo {
        /// Directory for the model, the blob and the plot.
        #[arg(long, default_value = "bas-demo")]
        out: PathBuf,
        /// Training episodes.
        #[arg(long, default_value_t = 1000)]
        episodes: usize,
        /// Seed of sample collection.
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
    /// Reproduce a chapter-6 experiment: learning curves of every method, CSV and plots.
    Experiment {
        /// The plant (its figure's methods and x-axis are the thesis's).
        #[arg(value_enum)]
        domain: Domain,
        /// Independent sample sets per point.
        #[arg(long, default_value_t = 100)]
        reps: usize,
        /// Output directory.
        #[arg(long, default_value = "experiments")]
        out: PathBuf,
        /// Training-episode counts (comma-separated) instead of the default x-axis.
        #[arg(long, value_delimiter = ',')]
        points: Option<Vec<usize>>,
        /// Methods (comma-separated) instead of the figure's.
        #[arg(long, value_enum, value_delimiter = ',')]
        methods: Option<Vec<Method>>,
        /// Test episodes per learned controller.
        #[arg(long, default_value_t = 1)]
        eval_episodes: usize,
    },
    /// Benchmarks that print a table.
    Bench {
        /// Which benchmark.
        #[arg(value_enum)]
        what: BenchKind,
        /// Training episodes per controller.
        #[arg(long, default_value_t = 100)]
        episodes: usize,
        /// Seed.
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum BenchKind {
    /// Training and decision time against the number of actions, 2^4 to 2^16.
    Scaling,
}

fn experiment_cmd(
    domain: Domain,
    reps: usize,
    out: PathBuf,
    points: Option<Vec<usize>>,
    methods: Option<Vec<Method>>,
    eval_episodes: usize,
) -> Result<()> {
    use bas_train::experiment::{self, ExperimentConfig};
    if reps == 0 || eval_episodes == 0 {
        bail!("--reps and --eval-episodes must be at least 1");
    }
    let mut cfg = ExperimentConfig::thesis(domain, reps, out);
    if let Some(p) = points {
        if p.is_empty() || p.contains(&0) {
            bail!("--points: training-episode counts must be at least 1");
        }
        cfg.points = p;
    }
    if let Some(m) = methods {
        cfg.methods = m
            .into_iter()
            .map(|m| TrainConfig::thesis(domain, m))
            .collect();
    }
    cfg.eval_episodes = eval_episodes;
    println!(
        "{} controllers ({} methods x {} points x {} repetitions) on {} threads",
        cfg.methods.len() * cfg.points.len() * reps,
        cfg.methods.len(),
        cfg.points.len(),
        reps,
        rayon::current_num_threads()
    );
    let o = experiment::run(&cfg)?;
    print!("{}", experiment::table(&o.points));
    println!(
        "reference: {}: mean total reward {:.2}",
        o.reference.0, o.reference.1
    );
    for f in &o.files {
        println!("wrote {}", f.display());
    }
    println!("took {:.1} s", o.seconds);
    Ok(())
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

#[allow(clippy::too_many_arguments)] // one per command-line option
fn train_cmd(
    domain: Domain,
    method: Method,
    formulation: Option<Formulation>,
    kernel: Option<KernelArg>,
    raw_pca: bool,
    features: FeatureSet,
    episodes: usize,
    seed: u64,
    plant_options: &PlantOptions,
) -> Result<Model> {
    let plant = plant_options.build(domain);
    let mut cfg = TrainConfig::thesis(domain, method);
    if let Some(f) = formulation {
        cfg.formulation = f;
    }
    cfg.kernel = match (kernel, features) {
        (Some(KernelArg::Thesis), _) | (None, FeatureSet::Thesis) => bas_embedded::Kernel::Thesis,
        (Some(KernelArg::Gaussian), _) | (None, FeatureSet::Full) => bas_embedded::Kernel::Gaussian,
    };
    cfg.zscore = !raw_pca;
    cfg.features = features;
    let limit = cfg.learn_options().max_iterations;
    let pb = bar(limit as u64, method.name());
    let mut options = plant_options.describe(domain);
    options.extend([
        format!("formulation={:?}", cfg.formulation),
        format!("kernel={:?}", cfg.kernel),
        format!("pca={}", if cfg.zscore { "z-scored" } else { "raw" }),
        format!("features={:?}", cfg.features),
    ]);
    let model = train_domain(domain, plant.as_ref(), episodes, seed, &cfg, options, |i| {
        pb.set_position(i as u64)
    })?;
    pb.finish_and_clear();
    Ok(model)
}

fn print_train(model: &Model, out: &Path) {
    let p = &model.provenance;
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

fn train_logged_cmd(data: &Path, spec: &Path, out: &Path) -> Result<()> {
    let (model, report) = bas_train::import::train_from_files(data, spec, |_| {})?;
    model.save(out)?;
    println!("{}: {report}", data.display());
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
    Ok(())
}

fn sample_cmd(
    domain: Domain,
    episodes: usize,
    seed: u64,
    out: &Path,
    spec_out: Option<&Path>,
) -> Result<()> {
    let r = bas_train::import::sample_to_csv(domain, episodes, seed, out, spec_out)?;
    println!(
        "wrote {} ({episodes} random episodes of the {} plant, seed {seed}, {} transitions) and its plant spec {}",
        out.display(),
        domain.plant().name(),
        r.transitions,
        r.spec.display()
    );
    Ok(())
}

fn export_cmd(model_path: &Path, out: &Path, json: bool) -> Result<()> {
    let model = Model::load(model_path)?;
    let (blob, report) = export(&model)?;
    bas_train::write_atomic(out, &blob)?;
    println!(
        "wrote {} ({} bytes, {} weights, weight exponent {}, decision path {}); max weight rounding {:.2e} of the largest",
        out.display(),
        report.blob_bytes,
        report.weights,
        report.weight_exp,
        report.decision_path,
        report.max_weight_rounding,
    );
    if let (Some(same), Some(near)) = (report.agreement_closed_loop, report.within_one_code) {
        println!(
            "on {} closed-loop states fixed point and f64 choose the same codes in {:.2} %, within one step in {:.2} %; \
             {} near-ties (margin below the error bound {:.2e}), {} other disagreements",
            report.closed_loop_states,
            100.0 * same,
            100.0 * near,
            report.near_ties,
            report.margin_bound,
            report.unexplained
        );
    }
    println!(
        "on {} training states the same codes in {:.1} %, within one step in {:.1} %",
        report.training_states,
        100.0 * report.agreement_training,
        100.0 * report.within_one_code_training
    );
    if let Some(w) = report.warning() {
        eprintln!("warning: {w}");
    }
    if json {
        println!("{}", serde_json::to_string(&report)?);
    }
    Ok(())
}

fn inspect_cmd(path: &Path) -> Result<()> {
    let (policy, bytes) = load_blob(path)?;
    let h = Header::read(&bytes).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    println!(
        "{}: {} bytes, format version {}, CRC-32 ok",
        path.display(),
        bytes.len(),
        h.version
    );
    println!("state variables: {}", policy.state_len());
    for (j, d) in policy.action().dims.iter().enumerate() {
        println!(
            "action dimension {j}: [{}, {}], {} bits = {} codes, step {}",
            d.min,
            d.max,
            d.bits,
            d.codes(),
            (d.max - d.min) / f32::from(d.max_code())
        );
    }
    let search = match policy.search() {
        Search::BinaryV => "binary action search, V-value formulation",
        Search::BinaryQ => "binary action search, Q-value formulation",
        Search::Exhaustive => "exhaustive search over every action",
        _ => "other",
    };
    println!(
        "search: {search}; {} comparisons per decision",
        policy.action().levels()
    );
    match &policy.features() {
        Features::Rbf { kernel, centres } => {
            let counts: Vec<String> = centres.iter().map(|c| c.len().to_string()).collect();
            println!(
                "features: constant + {} RBF grid ({:?} kernel) over {} state coordinate(s) and {} action coordinate(s) = {} features",
                counts.join(" x "),
                kernel,
                policy.state_axes().len(),
                policy.action_axes().len(),
                policy.feature_len()
            );
        }
        Features::Poly { terms } => println!("features: {} polynomial terms", terms.len()),
    }
    for (i, a) in policy.state_axes().iter().enumerate() {
        let row: Vec<String> = a.row.iter().map(|c| format!("{c:.6}")).collect();
        println!(
            "state coordinate {i}: [{}] . s + {:.6}, saturating at ±{}",
            row.join(", "),
            a.offset,
            a.limit
        );
    }
    println!(
        "weights: {} ({} block(s)), i32 with exponent {} (w = raw * 2^-{})",
        policy.weights().len(),
        policy.search().blocks(),
        policy.weight_exp(),
        policy.weight_exp()
    );
    match eval::load_controller(&bytes) {
        Ok(c) if h.trailer_len > 0 => println!(
            "decision path: {:?}; tables ({} bytes, checked against the weights): {}",
            c.path(),
            h.trailer_len,
            c.tables()
        ),
        Ok(c) => println!("decision path: {:?}", c.path()),
        Err(e) => println!("tables: refused ({e})"),
    }
    Ok(())
}

fn act_cmd(path: &Path) -> Result<bool> {
    let (_, bytes) = load_blob(path)?;
    // The firmware's decision: the controller takes the path the blob says.
    let controller = eval::load_controller(&bytes)?;
    bas_train::act::act(
        &controller,
        std::io::stdin().lock(),
        std::io::stdout().lock(),
    )
}

fn demo_cmd(dir: &Path, episodes: usize, seed: u64) -> Result<()> {
    let model_path = dir.join("pendulum.model.json");
    let blob_path = dir.join("pendulum.bas");
    let plot_path = dir.join("pendulum-episode.svg");
    println!("1/4 training the inverted pendulum with binary action search + LSPI ({episodes} random episodes, seed {seed})");
    let model = train_cmd(
        Domain::Pendulum,
        Method::BasLspi,
        None,
        Some(KernelArg::Thesis),
        false,
        FeatureSet::Thesis,
        episodes,
        seed,
        &PlantOptions::default(),
    )?;
    model.save(&model_path)?;
    print_train(&model, &model_path);
    println!("2/4 exporting the fixed-point blob");
    export_cmd(&model_path, &blob_path, false)?;
    println!("3/4 running the fixed-point controller (bas-embedded) in closed loop, 20 test episodes of 3000 steps");
    let bytes = std::fs::read(&blob_path)
        .with_context(|| format!("cannot read {}", blob_path.display()))?;
    let controller = eval::load_controller(&bytes)?;
    let plant = Domain::Pendulum.plant();
    let ctl = eval::blob_controller(&controller);
    let report = evaluate(plant.as_ref(), &ctl, 20, 7);
    println!(
        "    mean total reward {:.1} ± {:.1} (95 %), {:.0} % of episodes balanced for 3000 steps, mean {:.0} steps (best possible 3000)",
        report.mean_return,
        report.ci95,
        100.0 * report.balanced_fraction,
        report.mean_steps
    );
    println!("4/4 plotting one episode");
    let mut rng = eval::episode_rng(7, 0);
    let (mut angles, mut forces) = (Vec::new(), Vec::new());
    let _ = eval::episode(plant.as_ref(), &ctl, &mut rng, 300, |s| {
        angles.push(s[0]);
        forces.push(ctl(s)[0]);
    });
    bas_train::plot::episode(
        &plot_path,
        "Inverted pendulum, fixed-point action search (first 30 s of a test episode)",
        0.1,
        ("angle [rad]", &angles),
        ("force [N]", &forces),
    )?;
    println!(
        "    wrote {} and {}",
        plot_path.display(),
        plot_path.with_extension("png").display()
    );
    if report.balanced_fraction < 1.0 {
        bail!(
            "not every test episode balanced ({:.0} %)",
            100.0 * report.balanced_fraction
        );
    }
    Ok(())
}

fn run() -> Result<ExitCode> {
    let cli = Cli::parse();
    match cli.command {
        Command::Train {
            data: Some(data),
            spec: Some(spec),
            out,
            ..
        } => train_logged_cmd(&data, &spec, &out)?,
        Command::Train {
            domain: Some(domain),
            method,
            formulation,
            kernel,
            raw_pca,
            features,
            episodes,
            seed,
            out,
            plant,
            ..
        } => {
            let model = train_cmd(
                domain,
                method,
                formulation,
                kernel,
                raw_pca,
                features,
                episodes,
                seed,
                &plant,
            )?;
            model.save(&out)?;
            print_train(&model, &out);
        }
        Command::Train { .. } => bail!("train: give --domain, or --data with --spec"),
        Command::Sample {
            domain,
            episodes,
            seed,
            out,
            spec_out,
        } => sample_cmd(domain, episodes, seed, &out, spec_out.as_deref())?,
        Command::Export { model, out, json } => export_cmd(&model, &out, json)?,
        Command::Inspect { blob } => inspect_cmd(&blob)?,
        Command::Act { policy } => {
            if !act_cmd(&policy)? {
                return Ok(ExitCode::from(1));
            }
        }
        Command::Experiment {
            domain,
            reps,
            out,
            points,
            methods,
            eval_episodes,
        } => experiment_cmd(domain, reps, out, points, methods, eval_episodes)?,
        Command::Bench {
            what: BenchKind::Scaling,
            episodes,
            seed,
        } => {
            print!("{}", bas_train::bench::scaling(episodes, seed)?)
        }
        Command::Demo {
            out,
            episodes,
            seed,
        } => demo_cmd(&out, episodes, seed)?,
    }
    Ok(ExitCode::SUCCESS)
}

fn main() -> ExitCode {
    match run() {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}
