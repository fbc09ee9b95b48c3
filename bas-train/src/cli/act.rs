//! `bas-train act`: hardware-in-the-loop, the blob's controller on stdin and stdout in the
//! line format of [`bas_train::act`].
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Result;
use bas_train::eval;
use bas_train::export::load_blob;

#[derive(clap::Args)]
pub struct ActArgs {
    /// The blob.
    #[arg(long)]
    policy: PathBuf,
    /// Answer exploring actions: at each level of the search a random child with this
    /// probability (0 to 1); an answer that is not the firmware's ends with `explored`.
    #[arg(long, value_parser = probability)]
    explore: Option<f64>,
    /// Seed of the exploration.
    #[arg(long, default_value_t = 1, requires = "explore")]
    seed: u64,
}

/// A probability: a number from 0 to 1.
pub(super) fn probability(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(p) if (0.0..=1.0).contains(&p) => Ok(p),
        _ => Err(format!("{s:?} is not a probability from 0 to 1")),
    }
}

/// Answer every line of stdin; exit code 1 at the end if a line was an error.
pub fn run(args: &ActArgs) -> Result<ExitCode> {
    let (_, bytes) = load_blob(&args.policy)?;
    // The firmware's decision: the controller takes the path the blob says.
    let controller = eval::load_controller(&bytes)?;
    let explore = args.explore.map(|epsilon| bas_train::act::Explore {
        epsilon,
        rng: rand::SeedableRng::seed_from_u64(args.seed),
    });
    let ok = bas_train::act::act(
        &controller,
        std::io::stdin().lock(),
        std::io::stdout().lock(),
        explore,
    )?;
    Ok(if ok {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}
