//! Training from a spec and its transitions.
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

use super::check::located;
use super::csv::read_transitions;
use super::report::Report;
use super::spec::PlantSpec;
use crate::data::Transition;
use crate::model::{Model, Provenance};
use crate::train;

/// Read `spec` and the transitions in every file of `data` (logs of one plant: random ones,
/// exploring ones, in any number; each file's episodes stay its own), and learn a model with
/// [`train::fit`]. Returns each file's report.
///
/// Nothing is written: the caller saves the model (atomically) if it wants it.
pub fn train_from_files(
    data: &[PathBuf],
    spec: &Path,
    progress: impl FnMut(usize),
) -> Result<(Model, Vec<Report>)> {
    let plant = PlantSpec::load(spec)?;
    let mut transitions = Vec::new();
    let mut reports = Vec::with_capacity(data.len());
    for path in data {
        let text = std::fs::read(path)
            .with_context(|| format!("cannot read transitions {}", path.display()))?;
        let text = String::from_utf8(text).map_err(|e| {
            let good = e.utf8_error().valid_up_to();
            let s = String::from_utf8_lossy(&e.as_bytes()[..good]).into_owned();
            located(path, &s, good, "expected UTF-8 text, found an invalid byte")
        })?;
        let (t, report) = read_transitions(&text, path, &plant)?;
        transitions.extend(t);
        reports.push(report);
    }
    let model = train_spec(&plant, &transitions, data, spec, progress)?;
    Ok((model, reports))
}

/// The files' names, comma-separated.
fn names(paths: &[PathBuf]) -> String {
    let names: Vec<String> = paths.iter().map(|p| p.display().to_string()).collect();
    names.join(",")
}

/// Learn a model for `spec` from `transitions` (the files are named in the provenance).
pub fn train_spec(
    spec: &PlantSpec,
    transitions: &[Transition],
    data_paths: &[PathBuf],
    spec_path: &Path,
    progress: impl FnMut(usize),
) -> Result<Model> {
    let cfg = spec.train_config();
    let states: Vec<Vec<f64>> = transitions.iter().map(|t| t.state.clone()).collect();
    let features = spec
        .feature_spec(&states)
        .with_context(|| format!("{}: cannot fit the feature map", spec_path.display()))?;
    let provenance = Provenance {
        method: cfg.method.name().to_string(),
        source: spec
            .name
            .clone()
            .unwrap_or_else(|| format!("logged data {}", names(data_paths))),
        episodes: 0,
        seed: 0,
        transitions: transitions.len(),
        samples: 0,
        iterations: 0,
        converged: false,
        options: vec![
            format!("data={}", names(data_paths)),
            format!("spec={}", spec_path.display()),
            format!("formulation={:?}", cfg.formulation),
        ],
        tool: concat!("bas-train ", env!("CARGO_PKG_VERSION")).to_string(),
    };
    let sk = train::skeleton(
        spec.state
            .get_ref()
            .iter()
            .map(|s| s.name.clone())
            .collect(),
        spec.action_variables(),
        spec.schedule,
        *spec.gamma.get_ref(),
        features,
        provenance,
    );
    let (mut model, learned, samples) = train::fit(sk, transitions, &cfg, progress)
        .with_context(|| format!("{}: cannot learn", spec_path.display()))?;
    train::record_outcome(&mut model, transitions, &learned, samples);
    Ok(model)
}
