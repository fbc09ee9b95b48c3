//! `firmware-sim`: run a policy blob in closed loop with a simulated plant.
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Result;
use bas_train::plant::Domain;
use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "firmware-sim",
    version,
    about = "Closed-loop runs of the bas-embedded controller against simulated plants"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run test episodes with the fixed-point controller of a blob.
    Run {
        /// The policy blob (from `bas-train export`).
        #[arg(long)]
        policy: PathBuf,
        /// The plant.
        #[arg(long, value_enum)]
        domain: Domain,
        /// Test episodes.
        #[arg(long, default_value_t = 20)]
        episodes: usize,
        /// Seed of the test episodes' start states and noise.
        #[arg(long, default_value_t = 7)]
        seed: u64,
        /// Print the summary as one JSON object on the last line.
        #[arg(long)]
        json: bool,
    },
}

fn run() -> Result<()> {
    match Cli::parse().command {
        Command::Run {
            policy,
            domain,
            episodes,
            seed,
            json,
        } => {
            let (summary, _) = firmware_sim::run(&policy, domain, episodes, seed)?;
            println!(
                "{}: {} episodes, mean total reward {:.1} ± {:.1} (95 %), {:.0} % reached the step limit, mean {:.1} steps; \
                 {} comparisons per decision, {:.0} decisions/s on this host",
                summary.domain,
                summary.episodes,
                summary.mean_return,
                summary.ci95,
                100.0 * summary.balanced_fraction,
                summary.mean_steps,
                summary.comparisons_per_decision,
                summary.decisions_per_second
            );
            if json {
                println!("{}", serde_json::to_string(&summary)?);
            }
        }
    }
    Ok(())
}

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}
