//! The controller in closed loop with a simulated plant on the host, and (see `qemu`) the
//! same controller as Cortex-M firmware under QEMU.
//!
//! The host loop is exactly what a microcontroller would do each control interval: read
//! the plant's state, saturate it into the fixed-point input format, run bas-embedded's
//! search, and apply the codes' physical values to the plant.
//!
//! `update` sends a policy over a serial line into a device's A/B policy store (the
//! protocol of `bas_embedded::store`), and simulates that device on the host.
pub mod qemu;
pub mod update;

use std::path::Path;
use std::time::Instant;

use anyhow::{bail, Result};
use bas_embedded::num::input_from_f64;
use bas_train::eval::{blob_controller, evaluate, EvalReport};
use bas_train::export::load_blob;
use bas_train::plant::{Domain, Plant};
use serde::Serialize;

/// The JSON summary `firmware-sim run --json` prints as its last line.
#[derive(Clone, Debug, Serialize)]
pub struct RunSummary {
    /// Plant.
    pub domain: String,
    /// Episodes run.
    pub episodes: usize,
    /// Mean undiscounted total reward.
    pub mean_return: f64,
    /// 95 % confidence half-width of the mean.
    pub ci95: f64,
    /// Mean steps per episode.
    pub mean_steps: f64,
    /// Episodes that reached the step limit.
    pub balanced_fraction: f64,
    /// Host decisions per second of bas-embedded's fixed-point search (one core).
    pub decisions_per_second: f64,
    /// Comparisons per decision.
    pub comparisons_per_decision: u32,
    /// Total reward of each episode.
    pub returns: Vec<f64>,
    /// Mean |u_t − u_{t−1}| per step, per action dimension (in the action's unit): how much
    /// the controller chatters.
    pub chatter: Vec<f64>,
}

/// Value comparisons one decision makes: ⌈log2 levels⌉ per dimension for action search,
/// one fewer than the number of actions for the exhaustive and discrete controllers.
pub fn comparisons(policy: &bas_embedded::AnyPolicy) -> u32 {
    match policy.search() {
        bas_embedded::Search::Exhaustive => policy
            .action()
            .dims
            .iter()
            .map(|d| d.levels)
            .product::<u32>()
            .saturating_sub(1),
        bas_embedded::Search::Discrete { count } => u32::from(count).saturating_sub(1),
        _ => policy.action().comparisons(),
    }
}

/// Run `episodes` test episodes of `domain` with the blob's fixed-point controller.
pub fn run(
    policy_path: &Path,
    domain: Domain,
    episodes: usize,
    seed: u64,
) -> Result<(RunSummary, EvalReport)> {
    run_on(policy_path, domain.plant().as_ref(), episodes, seed)
}

/// Run `episodes` test episodes of `plant` with the blob's fixed-point controller.
pub fn run_on(
    policy_path: &Path,
    plant: &dyn Plant,
    episodes: usize,
    seed: u64,
) -> Result<(RunSummary, EvalReport)> {
    if episodes == 0 {
        bail!("--episodes must be at least 1");
    }
    let (_, bytes) = load_blob(policy_path)?;
    let controller = bas_train::eval::load_controller(&bytes)?;
    let policy = controller.policy();
    if usize::from(policy.state_len()) != plant.state_names().len()
        || policy.action().dims.len() != plant.action_variables().len()
    {
        bail!(
            "{}: the blob takes {} state variables and {} action dimensions, the {} plant has {} and {}",
            policy_path.display(),
            policy.state_len(),
            policy.action().dims.len(),
            plant.name(),
            plant.state_names().len(),
            plant.action_variables().len()
        );
    }
    // The firmware's own decision path (tables for a Gaussian blob).
    let ctl = blob_controller(&controller);
    let report = evaluate(plant, &ctl, episodes, seed);
    // Decision throughput, measured on the start states of the episodes.
    let mut rng = bas_train::eval::episode_rng(seed, 0);
    let probe: Vec<Vec<_>> = (0..256)
        .map(|_| {
            plant
                .test_start(&mut rng)
                .iter()
                .map(|&x| input_from_f64(x))
                .collect()
        })
        .collect();
    let reps = 20;
    let t0 = Instant::now();
    let mut sink = 0u32;
    for _ in 0..reps {
        for s in &probe {
            if let Ok(a) = controller.decide(std::hint::black_box(s)) {
                sink = sink.wrapping_add(u32::from(a.codes.first().copied().unwrap_or(0)));
            }
        }
    }
    std::hint::black_box(sink);
    let secs = t0.elapsed().as_secs_f64().max(1e-9);
    let summary = RunSummary {
        domain: plant.name().to_string(),
        episodes,
        mean_return: report.mean_return,
        ci95: report.ci95,
        mean_steps: report.mean_steps,
        balanced_fraction: report.balanced_fraction,
        decisions_per_second: (reps * probe.len()) as f64 / secs,
        comparisons_per_decision: comparisons(policy),
        returns: report.returns.clone(),
        chatter: report.chatter.clone(),
    };
    Ok((summary, report))
}
