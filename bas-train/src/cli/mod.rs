//! The command line: the schema ([`Cli`], [`Command`]) and the dispatch. Each command is a
//! module with its arguments and its body; the options several commands share are here.
use std::process::ExitCode;

use anyhow::Result;
use clap::{Parser, Subcommand};

mod act;
mod bench;
mod demo;
mod experiment;
mod export;
mod inspect;
mod sample;
mod train;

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

#[derive(Subcommand)]
enum Command {
    /// Collect random episodes from a plant and learn a controller.
    Train(train::TrainArgs),
    /// Log random episodes of a built-in plant to a CSV, with a plant spec to train from it.
    Sample(sample::SampleArgs),
    /// Quantise a model file to the blob the microcontroller loads.
    Export(export::ExportArgs),
    /// Show what is inside a blob.
    Inspect(inspect::InspectArgs),
    /// Hardware-in-the-loop: read states on stdin (one per line), answer codes and values.
    Act(act::ActArgs),
    /// The main job on built-in defaults: train the pendulum on the project's map, export, run
    /// in fixed point, plot.
    Demo(demo::DemoArgs),
    /// Reproduce a chapter-6 experiment: learning curves of every method, CSV and plots.
    Experiment(experiment::ExperimentArgs),
    /// Benchmarks that print a table.
    Bench(bench::BenchArgs),
}

/// The random episodes `train --domain`, `sample` and `demo` collect from a built-in plant:
/// how many, and the seed. `--episodes` has no help here: each command sets its own (with
/// `mut_arg`), saying what the episodes are for there.
#[derive(clap::Args)]
struct Collection {
    #[arg(long, default_value_t = 1000)]
    episodes: usize,
    /// Seed of sample collection.
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

/// Parse the command line and run the command; the exit code of a command that ran.
pub fn run() -> Result<ExitCode> {
    match Cli::parse().command {
        Command::Train(args) => train::run(args)?,
        Command::Sample(args) => sample::run(&args)?,
        Command::Export(args) => export::run(&args)?,
        Command::Inspect(args) => inspect::run(&args)?,
        Command::Act(args) => return act::run(&args),
        Command::Demo(args) => demo::run(&args)?,
        Command::Experiment(args) => experiment::run(args)?,
        Command::Bench(args) => bench::run(&args)?,
    }
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    /// Every command's `--help`, subcommands included, is plain text: the doc comments clap
    /// shows must not carry rustdoc's link syntax (`[`name`]`) that reads as noise in a
    /// terminal (`train --features full` showed three before its text was its own).
    #[test]
    fn help_has_no_rustdoc_links() {
        fn walk(cmd: &mut clap::Command, path: &str, bad: &mut Vec<String>) {
            let text = cmd.render_long_help().to_string();
            for line in text
                .lines()
                .filter(|l| l.contains("[`") || l.contains("`]"))
            {
                bad.push(format!("{path}: {}", line.trim()));
            }
            for sub in cmd.get_subcommands_mut() {
                let name = format!("{path} {}", sub.get_name());
                walk(sub, &name, bad);
            }
        }
        let mut cmd = Cli::command();
        cmd.build();
        let mut bad = Vec::new();
        walk(&mut cmd, "bas-train", &mut bad);
        assert!(
            bad.is_empty(),
            "rustdoc links in --help:\n{}",
            bad.join("\n")
        );
    }
}
