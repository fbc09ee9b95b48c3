//! `bas-train demo`: the main job on built-in defaults: train the pendulum with the project's
//! map (`--features full`: the best controller this tool makes, on the firmware's fast path),
//! export, run the fixed-point controller in closed loop, plot one episode.
use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use bas_train::eval::{self, evaluate};
use bas_train::plant::options::PlantOptions;
use bas_train::plant::Domain;
use bas_train::study::optimum::StabilisationBound;
use bas_train::train::FeatureSet;

use super::train::{self, Learner};
use super::{export, Collection};

#[derive(clap::Args)]
#[command(mut_arg("episodes", |a| a.help("Training episodes")))]
pub struct DemoArgs {
    /// Directory for the model, the blob and the plot.
    #[arg(long, default_value = "bas-demo")]
    out: PathBuf,
    #[command(flatten)]
    collection: Collection,
}

pub fn run(args: &DemoArgs) -> Result<()> {
    let dir = &args.out;
    let Collection { episodes, seed } = args.collection;
    let model_path = dir.join("pendulum.model.json");
    let blob_path = dir.join("pendulum.bas");
    let plot_path = dir.join("pendulum-episode.svg");
    let learner = Learner {
        method: None,
        formulation: None,
        kernel: None,
        raw_pca: false,
        features: Some(FeatureSet::Full),
    };
    println!(
        "1/4 training the inverted pendulum with binary action search on the project's map (--features full), by LSPI and by FQI ({episodes} random episodes, seed {seed}), keeping the best by validation"
    );
    let model = train::train_model(
        Domain::Pendulum,
        &learner,
        &args.collection,
        &PlantOptions::default(),
        &Default::default(),
    )?;
    model.save(&model_path)?;
    train::print_train(&model, &model_path);
    println!("2/4 exporting the fixed-point blob");
    export::export_blob(&model_path, &blob_path, false)?;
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
    let bound = StabilisationBound::pendulum()?;
    println!(
        "    the most any controller can earn against this noise: {:.1} an episode on average (holding the pendulum up takes E u² ≥ {:.1} N²; bas-train bench optimum)",
        bound.reward_per_step * plant.test_horizon() as f64,
        bound.force_power
    );
    let chatter = report.chatter.first().copied().unwrap_or(f64::NAN);
    println!(
        "    chatter: the force changes by {chatter:.1} N a step on average (mean |u_t - u_t-1|)"
    );
    println!("4/4 plotting one episode");
    let mut rng = eval::episode_rng(7, 0);
    let (mut angles, mut forces) = (Vec::new(), Vec::new());
    let _ = eval::episode(plant.as_ref(), &ctl, &mut rng, 300, |s| {
        angles.push(s[0]);
        forces.push(ctl(s)[0]);
    });
    bas_train::study::plot::episode(
        &plot_path,
        &format!(
            "Inverted pendulum, fixed-point action search (first 30 s of a test episode; chatter {chatter:.1} N/step)"
        ),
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
