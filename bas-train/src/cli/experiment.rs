//! `bas-train experiment`: reproduce a chapter-6 experiment, the learning curves of every
//! method, as CSV and plots.
use std::path::PathBuf;

use anyhow::{bail, Result};
use bas_train::plant::options::ActionOptions;
use bas_train::plant::Domain;
use bas_train::study::experiment::{self, ExperimentConfig};
use bas_train::train::{Method, TrainConfig};

#[derive(clap::Args)]
pub struct ExperimentArgs {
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
    /// Online LSPI beside batch LSPI from random episodes, against interaction steps (the
    /// x-axis, `--points`, counts steps; writes `online-<domain>.*`).
    #[arg(long)]
    online: bool,
    #[command(flatten)]
    actions: ActionOptions,
}

pub fn run(args: ExperimentArgs) -> Result<()> {
    let ExperimentArgs {
        domain,
        reps,
        out,
        points,
        methods,
        eval_episodes,
        online,
        actions,
    } = args;
    if reps == 0 || eval_episodes == 0 {
        bail!("--reps and --eval-episodes must be at least 1");
    }
    let mut cfg = if online {
        ExperimentConfig::online(domain, reps, out)
    } else {
        ExperimentConfig::thesis(domain, reps, out)
    };
    if let Some(p) = points {
        if p.is_empty() || p.contains(&0) {
            bail!("--points: training-episode or step counts must be at least 1");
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
    cfg.actions = actions;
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
