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
        #[command(flatten)]
        plant: bas_train::plant::options::PlantOptions,
    },
    /// Build the Cortex-M firmware with a blob, run it on QEMU over a golden trace (or your
    /// own states, --trace) and compare every decision with the host's (instructions, not
    /// cycles).
    Qemu {
        /// The policy blob (from `bas-train export`).
        #[arg(long)]
        policy: PathBuf,
        /// The target: thumbv7m-none-eabi (Cortex-M3, lm3s6965evb), thumbv6m-none-eabi
        /// (Cortex-M0, microbit) or thumbv7em-none-eabihf (Cortex-M4F, mps2-an386).
        #[arg(long, value_enum)]
        target: firmware_sim::qemu::Target,
        /// The plant of the golden trace (default: from the blob's shape).
        #[arg(long, value_enum)]
        domain: Option<Domain>,
        /// States in the golden trace.
        #[arg(long, default_value_t = 1200, conflicts_with = "trace")]
        states: usize,
        /// Seed of the closed-loop runs that make the trace.
        #[arg(long, default_value_t = 7, conflicts_with = "trace")]
        seed: u64,
        /// Your states instead of the golden trace: one per line, as `bas-train act` reads
        /// them (numbers separated by spaces or commas; NaN, ±inf and out-of-range readings
        /// follow the firmware's rule).
        #[arg(long)]
        trace: Option<PathBuf>,
        /// Write the firmware's answer for every state of --trace, one line per state in
        /// `bas-train act`'s format (codes, then physical values).
        #[arg(long, requires = "trace")]
        codes_out: Option<PathBuf>,
        /// The search the firmware runs: the blob's, or exhaustive over every action.
        #[arg(long, value_enum, default_value = "blob")]
        search: firmware_sim::qemu::SearchArg,
        /// The arithmetic the firmware decides in: fixed point (every core) or f32 (a core
        /// with an FPU: thumbv7em-none-eabihf); the host's reference decides in the same.
        #[arg(long, value_enum, default_value = "fixed")]
        arith: firmware_sim::qemu::ArithArg,
        /// Print the report as one JSON object on the last line.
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
            plant,
        } => {
            let (summary, _) =
                firmware_sim::run_on(&policy, plant.build(domain).as_ref(), episodes, seed)?;
            println!(
                "{}: {} episodes, mean total reward {:.1} ± {:.1} (95 %), {:.0} % reached the step limit, mean {:.1} steps; \
                 {} comparisons per decision, {:.0} decisions/s on this host; chatter (mean |Δu| a step) {:?}",
                summary.domain,
                summary.episodes,
                summary.mean_return,
                summary.ci95,
                100.0 * summary.balanced_fraction,
                summary.mean_steps,
                summary.comparisons_per_decision,
                summary.decisions_per_second,
                summary
                    .chatter
                    .iter()
                    .map(|c| (c * 1e3).round() / 1e3)
                    .collect::<Vec<_>>()
            );
            if json {
                println!("{}", serde_json::to_string(&summary)?);
            }
        }
        Command::Qemu {
            policy,
            target,
            domain,
            states,
            seed,
            search,
            arith,
            trace,
            codes_out,
            json,
        } => {
            let mut opts = firmware_sim::qemu::QemuOptions::new(policy, target);
            opts.domain = domain;
            opts.states = states;
            opts.seed = seed;
            opts.search = search;
            opts.arith = arith;
            opts.trace = trace;
            opts.codes_out = codes_out.clone();
            let r = firmware_sim::qemu::run(&opts)?;
            println!(
                "{} on {} ({}, {:?}), {} kernel, {} search: {} decisions, {} differ from the host; \
                 {}..{} instructions per decision (mean {:.1}; QEMU instructions, not cycles); \
                 flash {} B, static RAM {} B, stack {} B (decisions alone {} B); blob {} B",
                r.trace_file.as_deref().unwrap_or(&r.domain),
                r.target.triple(),
                r.machine,
                r.arith,
                r.kernel,
                r.search,
                r.decisions,
                r.mismatches,
                r.instructions_min,
                r.instructions_max,
                r.instructions_mean,
                r.flash_bytes,
                r.static_ram_bytes,
                r.stack_bytes,
                r.stack_decide_bytes,
                r.blob_bytes
            );
            if let (Some(path), Some(file)) = (&codes_out, &r.trace_file) {
                println!(
                    "wrote the firmware's answers to the {} states of {file} to {}",
                    r.decisions,
                    path.display()
                );
            }
            if json {
                println!("{}", serde_json::to_string(&r)?);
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
