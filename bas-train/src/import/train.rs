//! Training from a spec and its transitions.
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

use super::check::located;
use super::csv::read_transitions;
use super::preflight::{preflight, Preflight};
use super::report::Report;
use super::spec::{FitStates, PlantSpec};
use crate::data::{append_mirror_images, Transition};
use crate::model::{Model, Provenance};
use crate::train;

/// Read `spec` and the transitions in every file of `data` (logs of one plant: random ones,
/// exploring ones, in any number; each file's episodes stay its own), and learn a model with
/// [`train_spec`]. Returns each file's report, and the model's [`preflight`] check on the
/// logs (an error where the logs are too few for its linear model, or do not show what the
/// action does).
///
/// Nothing is written: the caller saves the model (atomically) if it wants it.
pub fn train_from_files(
    data: &[PathBuf],
    spec: &Path,
    progress: impl FnMut(usize),
) -> Result<(Model, Vec<Report>, Result<Preflight>)> {
    let plant = PlantSpec::load(spec)?;
    let mut logs = Vec::with_capacity(data.len());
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
        logs.push(t);
        reports.push(report);
    }
    let logged = logs.clone();
    let model = train_spec(&plant, logs, data, spec, progress)?;
    let check = preflight(&model, &logged, 1);
    Ok((model, reports, check))
}

/// The files' names, comma-separated.
fn names(paths: &[PathBuf]) -> String {
    let names: Vec<String> = paths.iter().map(|p| p.display().to_string()).collect();
    names.join(",")
}

/// Learn a model for `spec` from `logs`, the transitions of each file of `data_paths` (named
/// in the provenance), with [`train::fit`]: the map fitted to the states of every log or of
/// the first (the spec's `fit`), each transition learned with its mirror image too if the
/// spec says `mirror = true` (the logs' transitions, then their mirror images, as a built-in
/// plant's are).
pub fn train_spec(
    spec: &PlantSpec,
    logs: Vec<Vec<Transition>>,
    data_paths: &[PathBuf],
    spec_path: &Path,
    progress: impl FnMut(usize),
) -> Result<Model> {
    debug_assert_eq!(logs.len(), data_paths.len(), "one log per file");
    let cfg = spec.train_config();
    let fit = *spec.features.get_ref().coordinates().fit;
    let logged = logs.iter().map(Vec::len).sum::<usize>();
    let first = logs.first().map_or(0, Vec::len);
    let mut transitions: Vec<Transition> = logs.into_iter().flatten().collect();
    if spec.mirrors() {
        transitions = append_mirror_images(&spec.action_variables(), transitions);
    }
    // The map is fitted to the mirror images of its logs' states too, as a built-in plant's
    // is: a symmetric projection, its mean 0.
    let fitted_to: Vec<&Transition> = match fit {
        FitStates::All => transitions.iter().collect(),
        FitStates::FirstFile => {
            let mirrored = transitions.get(logged..logged + first).unwrap_or_default();
            transitions[..first].iter().chain(mirrored).collect()
        }
    };
    let states: Vec<Vec<f64>> = fitted_to.iter().map(|t| t.state.clone()).collect();
    let first_path = data_paths.first().map(|p| p.display().to_string());
    let features = spec.feature_spec(&states).with_context(|| match fit {
        FitStates::All => format!("{}: cannot fit the feature map", spec_path.display()),
        FitStates::FirstFile => format!(
            "{}: cannot fit the feature map to the states of the first log, {} (fit = \"first-file\")",
            spec_path.display(),
            first_path.clone().unwrap_or_default()
        ),
    })?;
    let provenance = Provenance {
        method: cfg.method.name().to_string(),
        source: spec
            .name
            .clone()
            .unwrap_or_else(|| format!("logged data {}", names(data_paths))),
        episodes: 0,
        seed: 0,
        transitions: logged,
        samples: 0,
        iterations: 0,
        converged: false,
        options: vec![
            format!("data={}", names(data_paths)),
            format!("spec={}", spec_path.display()),
            format!("formulation={:?}", cfg.formulation),
        ]
        .into_iter()
        .chain(
            (fit == FitStates::FirstFile)
                .then(|| format!("fit=first-file ({})", first_path.unwrap_or_default())),
        )
        .chain(
            spec.mirrors()
                .then(|| format!("mirror=on ({logged} mirror images)")),
        )
        .collect(),
        tool: concat!("bas-train ", env!("CARGO_PKG_VERSION")).to_string(),
    };
    let sk = spec.skeleton(features, provenance);
    let (mut model, learned, samples) = train::fit(sk, &transitions, &cfg, progress)
        .with_context(|| format!("{}: cannot learn", spec_path.display()))?;
    train::record_outcome(&mut model, &transitions, &learned, samples);
    Ok(model)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::collect_random;
    use crate::model::{FeatureSpec, Projection};
    use crate::plant::Domain;
    use crate::train::FeatureSet;

    fn projection(m: &Model) -> &Projection {
        match &m.features {
            FeatureSpec::Rbf { projection, .. } => projection,
            other => panic!("not an RBF map: {other:?}"),
        }
    }

    /// `fit = "first-file"` fits the projection to the first log's states (and their mirror
    /// images with `mirror = true`); every log's transitions, and their mirror images, are
    /// learned. `fit = "all"` without `mirror` fits it to every log's states alone.
    #[test]
    fn the_map_is_fitted_to_the_logs_the_spec_names() {
        let plant = Domain::Pendulum.plant();
        let logs = [
            collect_random(plant.as_ref(), 8, 1),
            collect_random(plant.as_ref(), 8, 2),
        ];
        let text = crate::import::spec_for_domain(
            Domain::Pendulum,
            plant.as_ref(),
            &logs[0],
            FeatureSet::Full,
        )
        .unwrap();
        let paths = [PathBuf::from("a.csv"), PathBuf::from("b.csv")];
        let states = |logs: &[Vec<Transition>], mirrored: bool| -> Vec<Vec<f64>> {
            let s: Vec<Vec<f64>> = logs.iter().flatten().map(|t| t.state.clone()).collect();
            let neg = s.iter().map(|x| x.iter().map(|v| -v).collect());
            let neg: Vec<Vec<f64>> = if mirrored { neg.collect() } else { Vec::new() };
            s.iter().cloned().chain(neg).collect()
        };
        let n = logs[0].len() + logs[1].len();

        let spec = PlantSpec::parse(&text, Path::new("s.toml")).unwrap();
        let m = train_spec(&spec, logs.to_vec(), &paths, Path::new("s.toml"), |_| {}).unwrap();
        let first = Projection::pca(&states(&logs[..1], true), 1, true).unwrap();
        assert_eq!(projection(&m), &first);
        assert_eq!(m.provenance.transitions, n);
        assert_eq!(m.provenance.samples, 2 * n * 8, "mirror images learned");
        let opts = m.provenance.options.join("; ");
        assert!(opts.contains("fit=first-file (a.csv)"), "{opts}");
        assert!(
            opts.contains(&format!("mirror=on ({n} mirror images)")),
            "{opts}"
        );

        let plain = text
            .replace("mirror = true", "")
            .replace("fit = \"first-file\"", "fit = \"all\"");
        let spec = PlantSpec::parse(&plain, Path::new("s.toml")).unwrap();
        let m = train_spec(&spec, logs.to_vec(), &paths, Path::new("s.toml"), |_| {}).unwrap();
        let all = Projection::pca(&states(&logs, false), 1, true).unwrap();
        assert_eq!(projection(&m), &all);
        assert_ne!(all, first);
        assert_eq!(m.provenance.samples, n * 8);
        assert!(!m.provenance.options.join(";").contains("mirror"));
    }
}
