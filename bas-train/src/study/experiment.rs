//! The experiments of the thesis's chapter 6: learning curves of every method against the
//! number of training episodes, independent sample sets per point, 95 % intervals, each
//! learned controller evaluated as the microcontroller runs it (bas-embedded's fixed point)
//! and in f64.
use crate::plant::options::ActionOptions;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use anyhow::{anyhow, Context, Result};
use bas_embedded::AnyPolicy;
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use serde::Serialize;

use crate::data::collect_random_steps;
use crate::eval::{blob_controller, evaluate, f64_controller, load_controller, mean_ci95};
use crate::online::{train_online, OnlineOptions};
use crate::plant::{Domain, Plant};
use crate::study::plot::{learning_curves, Curve};
use crate::study::reference::{evaluate_reference, reference};
use crate::train::{train_domain, train_on, FeatureSet, Method, TrainConfig};

/// A curve's name in the CSVs: the method's, with `+full` for the project's map.
pub fn curve_key(tc: &TrainConfig) -> String {
    match tc.features {
        FeatureSet::Thesis => tc.method.name().to_string(),
        FeatureSet::Full => format!("{}+full", tc.method.name()),
    }
}

/// What to run.
#[derive(Clone, Debug)]
pub struct ExperimentConfig {
    /// The plant.
    pub domain: Domain,
    /// Independent sample sets per point.
    pub reps: usize,
    /// The x-axis: training-episode counts, or interaction steps (see [`Axis`]).
    pub points: Vec<usize>,
    /// What the x-axis counts.
    pub axis: Axis,
    /// The methods (each with its training configuration).
    pub methods: Vec<TrainConfig>,
    /// Test episodes per learned controller.
    pub eval_episodes: usize,
    /// Output directory.
    pub out: PathBuf,
    /// The plant's action grid (`--levels`, `--schedule`); the default is the thesis's.
    pub actions: ActionOptions,
}

/// What an experiment's x-axis counts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Axis {
    /// Random training episodes (the thesis's figures).
    Episodes,
    /// Interaction steps with the plant: online LSPI's budget, and for a batch learner the
    /// random episodes that make up that many transitions.
    Steps,
}

impl Axis {
    /// The column name and the plot's x label.
    fn names(self) -> (&'static str, &'static str) {
        match self {
            Axis::Episodes => ("episodes", "training episodes"),
            Axis::Steps => ("steps", "interaction steps"),
        }
    }
}

impl ExperimentConfig {
    /// Online LSPI beside batch learning from random episodes, against interaction steps:
    /// online LSPI's own controller (the thesis's map) and its default model (the project's
    /// map fitted to what it gathered), batch LSPI with the thesis's map and batch FQI with
    /// the project's (what does the work in the default model).
    pub fn online(domain: Domain, reps: usize, out: PathBuf) -> ExperimentConfig {
        ExperimentConfig {
            domain,
            reps,
            points: vec![1000, 2000, 4000, 6000, 10_000],
            axis: Axis::Steps,
            methods: vec![
                TrainConfig::thesis(domain, Method::OnlineLspi),
                TrainConfig::with_features(domain, Method::OnlineLspi, FeatureSet::Full),
                TrainConfig::thesis(domain, Method::BasLspi),
                TrainConfig::with_features(domain, Method::BasFqi, FeatureSet::Full),
            ],
            eval_episodes: 1,
            out,
            actions: ActionOptions::default(),
        }
    }

    /// The thesis's figure for a domain: its methods, and training-episode counts.
    pub fn thesis(domain: Domain, reps: usize, out: PathBuf) -> ExperimentConfig {
        let (methods, points): (Vec<Method>, Vec<usize>) = match domain {
            Domain::Pendulum => (
                vec![
                    Method::BasFqi,
                    Method::BasLspi,
                    Method::CoarseLspi,
                    Method::ExhaustiveLspi,
                ],
                vec![50, 100, 200, 400, 700, 1000],
            ),
            // The same order (and so colours) as the pendulum's figure.
            Domain::DoubleIntegrator => (
                vec![
                    Method::BasFqi,
                    Method::BasLspi,
                    Method::CoarseLspi,
                    Method::ExhaustiveLspi,
                ],
                vec![50, 100, 200, 500, 1000],
            ),
            Domain::Bicycle => (
                vec![Method::BasFqi, Method::BasLspi],
                vec![5, 10, 20, 30, 50, 100],
            ),
        };
        ExperimentConfig {
            domain,
            reps,
            points,
            axis: Axis::Episodes,
            methods: methods
                .into_iter()
                .map(|m| TrainConfig::thesis(domain, m))
                .collect(),
            eval_episodes: 1,
            out,
            actions: ActionOptions::default(),
        }
    }
}

/// One trained-and-tested controller.
#[derive(Clone, Debug, Serialize)]
pub struct Run {
    /// Method name.
    pub method: String,
    /// Training episodes (interaction steps on [`Axis::Steps`]).
    pub episodes: usize,
    /// Repetition index (its seed is derived from it).
    pub rep: usize,
    /// Sample-collection seed.
    pub seed: u64,
    /// Mean total reward of the fixed-point controller.
    pub return_fixed: f64,
    /// Mean total reward of the same controller in f64.
    pub return_f64: f64,
    /// Fraction of test episodes that reached the step limit (fixed point).
    pub balanced_fixed: f64,
    /// Training time in seconds.
    pub train_seconds: f64,
    /// Why no controller came out of this run (learning or export failed), if so.
    pub failed: Option<String>,
}

/// Mean and interval of one method at one point.
#[derive(Clone, Debug, Serialize)]
pub struct Point {
    /// Method name.
    pub method: String,
    /// Training episodes (interaction steps on [`Axis::Steps`]).
    pub episodes: usize,
    /// Repetitions.
    pub reps: usize,
    /// Mean total reward, fixed point.
    pub mean_fixed: f64,
    /// 95 % half-width, fixed point.
    pub ci95_fixed: f64,
    /// Mean total reward, f64.
    pub mean_f64: f64,
    /// 95 % half-width, f64.
    pub ci95_f64: f64,
    /// Mean fraction of test episodes at the step limit (fixed point).
    pub balanced_fixed: f64,
    /// Mean training time.
    pub train_seconds: f64,
    /// Runs that gave no controller (left out of the means, counted here).
    pub failed: usize,
}

/// Everything an experiment produced.
pub struct Outcome {
    /// Per-controller results.
    pub runs: Vec<Run>,
    /// Per-point summaries.
    pub points: Vec<Point>,
    /// The reference controller's label and mean total reward.
    pub reference: (String, f64),
    /// Files written.
    pub files: Vec<PathBuf>,
    /// Wall-clock seconds.
    pub seconds: f64,
}

fn seed_of(points_index: usize, rep: usize) -> u64 {
    // Independent sample sets: one seed per (point, repetition), shared by all methods so
    // they learn from the same episodes where they sample the same way.
    1 + (points_index as u64) * 100_003 + rep as u64
}

/// Train method `m` on sample set `rep` of point `p` and test the controller in fixed point
/// (the exported blob, read back: exactly what the microcontroller runs) and in f64.
fn run_one(
    cfg: &ExperimentConfig,
    plant: &dyn Plant,
    m: usize,
    p: usize,
    rep: usize,
) -> Result<Run> {
    let tc = &cfg.methods[m];
    let episodes = cfg.points[p];
    let seed = seed_of(p, rep);
    let t = Instant::now();
    let model = match (cfg.axis, tc.method) {
        (Axis::Steps, Method::OnlineLspi) => {
            let opts = OnlineOptions::for_steps(episodes);
            train_online(cfg.domain, plant, seed, tc, opts, |_| {}).map(|(m, _)| m)
        }
        (Axis::Steps, Method::CoarseLspi) => Err(anyhow!(
            "the steps axis is for online-lspi and the continuous batch learners"
        )),
        (Axis::Steps, _) => {
            let (data, n) = collect_random_steps(plant, episodes, seed);
            train_on(cfg.domain, plant, data, (n, seed), tc, vec![], |_| {})
        }
        (Axis::Episodes, _) => train_domain(cfg.domain, plant, episodes, seed, tc, vec![], |_| {}),
    }
    .with_context(|| {
        format!(
            "{} at {episodes} {}, seed {seed}",
            curve_key(tc),
            cfg.axis.names().0
        )
    })?;
    let train_seconds = t.elapsed().as_secs_f64();
    let float = model.compile()?;
    // Exactly what the microcontroller runs: the exported blob, read back.
    let fixed = AnyPolicy::quantise(&float).map_err(|e| anyhow!("quantise: {e}"))?;
    let buf = crate::export::blob_bytes(&fixed, &model.actions)?;
    let controller = load_controller(&buf)?;
    let test_seed = 7_000_000 + rep as u64;
    let rf = evaluate(
        plant,
        &blob_controller(&controller),
        cfg.eval_episodes,
        test_seed,
    );
    let rd = evaluate(
        plant,
        &f64_controller(&float, &model.actions),
        cfg.eval_episodes,
        test_seed,
    );
    Ok(Run {
        method: curve_key(tc),
        episodes,
        rep,
        seed,
        return_fixed: rf.mean_return,
        return_f64: rd.mean_return,
        balanced_fixed: rf.balanced_fraction,
        train_seconds,
        failed: None,
    })
}

/// Run the experiment (in parallel over all controllers; deterministic in its seeds).
pub fn run(cfg: &ExperimentConfig) -> Result<Outcome> {
    let t0 = Instant::now();
    let plant = cfg.actions.apply(cfg.domain.plant())?;
    let jobs: Vec<(usize, usize, usize)> = (0..cfg.methods.len())
        .flat_map(|m| {
            (0..cfg.points.len()).flat_map(move |p| (0..cfg.reps).map(move |r| (m, p, r)))
        })
        .collect();
    let pb = ProgressBar::new(jobs.len() as u64);
    pb.set_style(
        ProgressStyle::with_template(
            "{msg} [{bar:30}] {pos}/{len} controllers, {elapsed} (eta {eta})",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    pb.set_message(format!("experiment {}", plant.name()));
    let done = AtomicUsize::new(0);
    // Largest sample sets first, each controller its own task, so that the cores finish
    // together (the results go back in the jobs' order below).
    let mut order: Vec<usize> = (0..jobs.len()).collect();
    order.sort_by_key(|&j| std::cmp::Reverse(cfg.points[jobs[j].1]));
    let mut runs: Vec<(usize, Result<Run>)> = order
        .par_iter()
        .with_max_len(1)
        .map(|&j| (j, jobs[j]))
        .map(|(j, (m, p, rep))| {
            let run = run_one(cfg, plant.as_ref(), m, p, rep);
            done.fetch_add(1, Ordering::Relaxed);
            pb.inc(1);
            (j, run)
        })
        .collect();
    pb.finish_and_clear();
    runs.sort_by_key(|(j, _)| *j);
    let runs: Vec<Result<Run>> = runs.into_iter().map(|(_, r)| r).collect();
    // A run that produced no controller is recorded, not fatal: it is counted per point.
    let runs: Vec<Run> = runs
        .into_iter()
        .zip(&jobs)
        .map(|(r, &(m, p, rep))| {
            r.unwrap_or_else(|e| Run {
                method: curve_key(&cfg.methods[m]),
                episodes: cfg.points[p],
                rep,
                seed: seed_of(p, rep),
                return_fixed: f64::NAN,
                return_f64: f64::NAN,
                balanced_fixed: f64::NAN,
                train_seconds: f64::NAN,
                failed: Some(format!("{e:#}")),
            })
        })
        .collect();
    let mut points = Vec::new();
    for tc in &cfg.methods {
        for &episodes in &cfg.points {
            let all = runs
                .iter()
                .filter(|r| r.method == curve_key(tc) && r.episodes == episodes);
            let failed = all.clone().filter(|r| r.failed.is_some()).count();
            let sel: Vec<&Run> = all.filter(|r| r.failed.is_none()).collect();
            let (mean_fixed, ci95_fixed) =
                mean_ci95(&sel.iter().map(|r| r.return_fixed).collect::<Vec<_>>());
            let (mean_f64, ci95_f64) =
                mean_ci95(&sel.iter().map(|r| r.return_f64).collect::<Vec<_>>());
            points.push(Point {
                method: curve_key(tc),
                episodes,
                reps: sel.len(),
                mean_fixed,
                ci95_fixed,
                mean_f64,
                ci95_f64,
                balanced_fixed: sel.iter().map(|r| r.balanced_fixed).sum::<f64>()
                    / sel.len().max(1) as f64,
                train_seconds: sel.iter().map(|r| r.train_seconds).sum::<f64>()
                    / sel.len().max(1) as f64,
                failed,
            });
        }
    }
    let r = reference(cfg.domain, plant.as_ref());
    let re = evaluate_reference(plant.as_ref(), &r, cfg.reps.max(10), 7_000_000);
    let reference = (r.label.clone(), re.mean_return);
    let files = write(cfg, &runs, &points, &reference)?;
    Ok(Outcome {
        runs,
        points,
        reference,
        files,
        seconds: t0.elapsed().as_secs_f64(),
    })
}

fn write(
    cfg: &ExperimentConfig,
    runs: &[Run],
    points: &[Point],
    reference: &(String, f64),
) -> Result<Vec<PathBuf>> {
    let mut name = match cfg.axis {
        Axis::Episodes => cfg.domain.plant().name().to_string(),
        Axis::Steps => format!("online-{}", cfg.domain.plant().name()),
    };
    // Another action grid writes other files: `pendulum-levels-1000`, `bicycle-interleaved`.
    name.push_str(&cfg.actions.file_suffix());
    let dir = &cfg.out;
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let (x_name, x_label) = cfg.axis.names();
    let mut runs_csv = format!(
        "method,{x_name},rep,seed,return_fixed,return_f64,balanced_fixed,train_seconds,failed\n",
    );
    for r in runs {
        writeln!(
            runs_csv,
            "{},{},{},{},{},{},{},{:.4},{}",
            r.method,
            r.episodes,
            r.rep,
            r.seed,
            r.return_fixed,
            r.return_f64,
            r.balanced_fixed,
            r.train_seconds,
            r.failed.as_deref().unwrap_or("").replace([',', '\n'], ";")
        )?;
    }
    let mut sum_csv =
        format!("method,{x_name},reps,mean_fixed,ci95_fixed,mean_f64,ci95_f64,balanced_fixed,train_seconds,failed\n");
    for p in points {
        writeln!(
            sum_csv,
            "{},{},{},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{}",
            p.method,
            p.episodes,
            p.reps,
            p.mean_fixed,
            p.ci95_fixed,
            p.mean_f64,
            p.ci95_f64,
            p.balanced_fixed,
            p.train_seconds,
            p.failed
        )?;
    }
    writeln!(sum_csv, "reference,,,{:.4},,,,,,", reference.1)?;
    let runs_path = dir.join(format!("{name}-runs.csv"));
    let sum_path = dir.join(format!("{name}-summary.csv"));
    crate::write_atomic(&runs_path, runs_csv.as_bytes())?;
    crate::write_atomic(&sum_path, sum_csv.as_bytes())?;
    let mut curves = Vec::new();
    for tc in &cfg.methods {
        let label = match tc.method {
            Method::BasLspi => "action search + LSPI",
            Method::BasFqi => "action search + FQI",
            Method::ExhaustiveLspi => "combined approximator, all actions (LSPI)",
            Method::CoarseLspi => "3-action LSPI",
            Method::OnlineLspi => "action search + online LSPI",
        };
        let label = match tc.features {
            FeatureSet::Thesis => label.to_string(),
            FeatureSet::Full => format!("{label}, the project's map"),
        };
        curves.push(Curve {
            label,
            points: points
                .iter()
                .filter(|p| p.method == curve_key(tc))
                .map(|p| (p.episodes as f64, p.mean_fixed, p.ci95_fixed))
                .collect(),
        });
    }
    let plot_path = dir.join(format!("{name}.svg"));
    let title = format!(
        "{name}: total accumulated reward (fixed point, {} repetitions, 95 % CI)",
        cfg.reps
    );
    learning_curves(
        &plot_path,
        &title,
        x_label,
        "total reward per test episode",
        &curves,
        Some((&reference.0, reference.1)),
    )?;
    Ok(vec![
        runs_path,
        sum_path,
        plot_path.clone(),
        plot_path.with_extension("png"),
    ])
}

/// The summary as a text table.
pub fn table(points: &[Point]) -> String {
    let mut s = format!(
        "{:<16} {:>8} {:>5} {:>12} {:>9} {:>12} {:>9} {:>9} {:>8} {:>6}\n",
        "method",
        "episodes",
        "reps",
        "fixed mean",
        "± 95 %",
        "f64 mean",
        "± 95 %",
        "balanced",
        "train s",
        "failed"
    );
    for p in points {
        let _ = writeln!(
            s,
            "{:<16} {:>8} {:>5} {:>12.2} {:>9.2} {:>12.2} {:>9.2} {:>8.0}% {:>8.2} {:>6}",
            p.method,
            p.episodes,
            p.reps,
            p.mean_fixed,
            p.ci95_fixed,
            p.mean_f64,
            p.ci95_f64,
            100.0 * p.balanced_fixed,
            p.train_seconds,
            p.failed
        );
    }
    s
}

/// Where an experiment writes by default.
pub fn default_out() -> &'static Path {
    Path::new("experiments")
}
