//! `bas-train bench scaling`: how training and deciding grow with the number of actions,
//! action search against the exhaustive baseline (thesis 5.6: logarithmic against linear).
//! A benchmark that prints a table, measured side by side in one run.
use std::fmt::Write as _;
use std::time::Instant;

use anyhow::{anyhow, Result};
use bas_embedded::num::input_from_f64;
use bas_embedded::{AnyController, AnyPolicy};

use crate::baseline::EXHAUSTIVE_MAX_ACTIONS;
use crate::plant::options::ActionOptions;
use crate::plant::Domain;
use crate::train::{train_domain, Method, TrainConfig};

/// Seconds per decision of `policy`'s blob through the controller (as a firmware decides).
fn decision_seconds(policy: &AnyPolicy, states: &[Vec<f64>], budget_s: f64) -> Result<f64> {
    // (The built-in plants' grids are even: no listed values.)
    let buf = crate::export::blob_bytes(policy, &[])?;
    let controller = AnyController::from_blob(&buf).map_err(|e| anyhow!("{e}"))?;
    let inputs: Vec<Vec<_>> = states
        .iter()
        .map(|s| s.iter().map(|&x| input_from_f64(x)).collect())
        .collect();
    let t = Instant::now();
    let mut n = 0usize;
    let mut sink = 0u32;
    while n == 0 || t.elapsed().as_secs_f64() < budget_s {
        for s in &inputs {
            if let Ok(a) = controller.decide(std::hint::black_box(s)) {
                sink = sink.wrapping_add(u32::from(a.codes[0]));
            }
            n += 1;
        }
    }
    std::hint::black_box(sink);
    Ok(t.elapsed().as_secs_f64() / n as f64)
}

/// Run the scaling benchmark on the pendulum for 2^4 … 2^16 actions.
pub fn scaling(episodes: usize, seed: u64) -> Result<String> {
    let mut out = String::new();
    writeln!(out, "pendulum, {episodes} training episodes, seed {seed}; times on this host (one decision in bas-embedded's fixed point)")?;
    writeln!(
        out,
        "{:>5} {:>7} | {:>12} {:>14} | {:>14} {:>16} | {:>9}",
        "bits",
        "actions",
        "BAS train s",
        "BAS decide µs",
        "exh. train s",
        "exh. decide µs",
        "ratio"
    )?;
    let mut probe_rng = crate::eval::episode_rng(seed, 0);
    let base = Domain::Pendulum.plant();
    let states: Vec<Vec<f64>> = (0..64).map(|_| base.test_start(&mut probe_rng)).collect();
    for bits in [4u8, 6, 8, 10, 12, 14, 16] {
        let grid = ActionOptions {
            levels: vec![1 << bits],
            ..ActionOptions::default()
        };
        let plant = grid.apply(Domain::Pendulum.plant())?;
        let actions = 1usize << bits;
        let plant = plant.as_ref();
        let train = |method| {
            let cfg = TrainConfig::thesis(Domain::Pendulum, method);
            train_domain(
                Domain::Pendulum,
                plant,
                episodes,
                seed,
                &cfg,
                vec![],
                |_| {},
            )
        };
        let t = Instant::now();
        let bas = train(Method::BasLspi)?;
        let bas_train = t.elapsed().as_secs_f64();
        let bas_fixed = AnyPolicy::quantise(&bas.compile()?).map_err(|e| anyhow!("{e}"))?;
        let bas_decide = decision_seconds(&bas_fixed, &states, 0.2)?;
        // The exhaustive decision is timed with the same weights searched exhaustively, so
        // the ratio is the search alone; its training is timed where it fits in memory.
        let mut exh_model = bas.clone();
        exh_model.search = bas_embedded::Search::Exhaustive;
        let exh_fixed = AnyPolicy::quantise(&exh_model.compile()?).map_err(|e| anyhow!("{e}"))?;
        let exh_decide = decision_seconds(&exh_fixed, &states[..8], 0.2)?;
        let exh_train = if actions <= EXHAUSTIVE_MAX_ACTIONS {
            let t = Instant::now();
            train(Method::ExhaustiveLspi)?;
            format!("{:.3}", t.elapsed().as_secs_f64())
        } else {
            "(memory)".to_string()
        };
        writeln!(
            out,
            "{:>5} {:>7} | {:>12.3} {:>14.2} | {:>14} {:>16.1} | {:>8.0}x",
            bits,
            actions,
            bas_train,
            bas_decide * 1e6,
            exh_train,
            exh_decide * 1e6,
            exh_decide / bas_decide
        )?;
    }
    writeln!(
        out,
        "(memory): the exhaustive learner keeps φ(s', a') for every action of every sample; beyond {EXHAUSTIVE_MAX_ACTIONS} actions it is not run"
    )?;
    Ok(out)
}
