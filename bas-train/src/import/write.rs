//! Writing a built-in plant's spec (TOML) and transitions (CSV), for `bas-train sample`.
use std::path::Path;

use anyhow::{bail, Result};
use bas_embedded::action::{Schedule, Spacing};
use bas_embedded::{AnyController, Kernel};

use super::config::spread;
use crate::data::{code_value, collect_exploring, collect_random, has_mirror_images, Transition};
use crate::model::{grid, FeatureSpec, Projection};
use crate::plant::{Domain, Plant};
use crate::train::{self, FeatureSet, Formulation, Method, TrainConfig};

/// A CSV column name for a variable name with a unit: `"theta_dot [rad/s]"` → `theta_dot`.
pub fn column_name(name: &str) -> String {
    let base = name.split('[').next().unwrap_or(name).trim();
    let s: String = base
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() {
                c.to_ascii_lowercase()
            } else {
                '_'
            }
        })
        .collect();
    if s.is_empty() {
        "x".into()
    } else {
        s
    }
}

fn toml_str(s: &str) -> String {
    let mut out = String::from("\"");
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            c if c.is_control() => out.push_str(&format!("\\u{:04X}", c as u32)),
            c => out.push(c),
        }
    }
    out.push('"');
    out
}

fn toml_list(xs: &[f64]) -> String {
    let items: Vec<String> = xs.iter().map(|x| format!("{x:?}")).collect();
    format!("[{}]", items.join(", "))
}

/// The spec of a built-in plant in the TOML format, fitted to nothing: a starting point for
/// your own. With [`FeatureSet::Thesis`], the thesis's map and learner (what
/// `bas-train train --domain` fits); with [`FeatureSet::Full`], the recipe for improving a
/// controller from logs of its own exploring runs: the project's map
/// ([`train::full_features_without_validation`]: no plant to choose among candidates) learned
/// by BAS-FQI, which stays robust on an exploring controller's data where LSTD's fixed point
/// on a narrow map breaks (online/project_map.rs has the figures), with mirror images on a
/// symmetric plant and the map fitted to the first log only (`fit = "first-file"`).
///
/// `states` are the training states, used only to read the shape of the map.
pub fn spec_for_domain(
    domain: Domain,
    plant: &dyn Plant,
    states: &[Transition],
    features: FeatureSet,
) -> Result<String> {
    let full = features == FeatureSet::Full;
    let method = if full {
        Method::BasFqi
    } else {
        Method::BasLspi
    };
    let cfg = TrainConfig::with_features(domain, method, features);
    let map = if full {
        train::full_features_without_validation(domain, states, &cfg)?
    } else {
        train::thesis_features(domain, states, &cfg)?
    };
    let mirror = full && has_mirror_images(plant);
    let what = match (full, mirror) {
        (false, _) => "the feature map is the thesis's for this plant",
        (true, true) => {
            "the feature map is the project's for this plant (`--features full`),\n\
             # fitted to the first log of `--data` only, and each transition is learned with its\n\
             # mirror image too"
        }
        (true, false) => {
            "the feature map is the project's for this plant (`--features full`),\n\
             # fitted to the first log of `--data` only (no mirror images: the action grid is\n\
             # not symmetric about 0)"
        }
    };
    let mut t = String::new();
    t.push_str(&format!(
        "# Plant spec for `bas-train train --data {name}.csv --spec {name}.toml`: written by\n\
         # `bas-train sample --domain {name}`. It describes the columns of the CSV and the\n\
         # controller to learn; {what}.\n\n",
        name = plant.name(),
    ));
    // Every line's comment starts in one column.
    let line = |key: String, comment: &str| format!("{key:<27}# {comment}\n");
    t.push_str(&format!("name = {}\n", toml_str(plant.name())));
    t.push_str(&format!("gamma = {:?}\n", plant.gamma()));
    if plant.schedule() != Schedule::Sequential {
        t.push_str(&line(
            format!("schedule = \"{}\"", plant.schedule().name()),
            "sequential | interleaved",
        ));
    }
    t.push_str(&line(
        format!("method = \"{}\"", cfg.method.name()),
        "bas-lspi | bas-fqi",
    ));
    t.push_str(&line(
        format!(
            "formulation = \"{}\"",
            match cfg.formulation {
                Formulation::V => "v",
                Formulation::Q => "q",
            }
        ),
        "v | q",
    ));
    if mirror {
        t.push_str(&line(
            "mirror = true".into(),
            "the plant is symmetric under x -> -x",
        ));
    }
    t.push('\n');
    t.push_str(
        "[columns]\nreward = \"reward\"\nterminal = \"terminal\"      # 0/1 or true/false\n\n",
    );
    for name in plant.state_names() {
        let c = column_name(&name);
        t.push_str(&format!(
            "[[state]]\nname = {}\ncolumn = {}\nnext = {}\n\n",
            toml_str(&name),
            toml_str(&c),
            toml_str(&format!("next_{c}"))
        ));
    }
    let vars = plant.action_variables();
    for v in &vars {
        t.push_str(&format!(
            "[[action]]\nname = {}\ncolumn = {}\n",
            toml_str(&v.name),
            toml_str(&column_name(&v.name)),
        ));
        if v.spacing == Spacing::Listed {
            t.push_str(&format!("values = {}\n\n", toml_list(&v.values)));
            continue;
        }
        t.push_str(&format!(
            "min = {:?}\nmax = {:?}\nlevels = {}\n",
            v.min, v.max, v.levels
        ));
        if v.spacing != Spacing::Even {
            t.push_str(&format!("spacing = {}\n", toml_str(v.spacing.name())));
        }
        t.push('\n');
    }
    t.push_str("[features]\n");
    if full {
        t.push_str(&line(
            "fit = \"first-file\"".into(),
            "all | first-file: the logs the map is fitted to",
        ));
    }
    match &map {
        FeatureSpec::Rbf {
            projection,
            state_norm,
            action_norm,
            state_centres,
            action_centres,
            sigma,
            kernel,
            limit,
        } => {
            t.push_str("family = \"rbf\"\nprojection = \"pca\"\n");
            t.push_str(&format!(
                "zscore = {}\ncomponents = {}\n",
                cfg.zscore,
                projection.components.len()
            ));
            t.push_str(&format!(
                "state_norm = {}  # n_pc: coordinate = pc / n_pc\n",
                toml_list(state_norm)
            ));
            let sc: Vec<String> = state_centres
                .iter()
                .map(|c| {
                    if *c == grid(c.len()) {
                        c.len().to_string()
                    } else {
                        toml_list(c)
                    }
                })
                .collect();
            t.push_str(&format!(
                "state_centres = [{}]  # per coordinate: a count (grid on [-1, 1]) or positions\n",
                sc.join(", ")
            ));
            t.push_str(&format!(
                "action_norm = {}  # n_u: coordinate = u / n_u\n",
                toml_list(action_norm)
            ));
            let ac: Vec<String> = action_centres
                .iter()
                .zip(vars.iter().zip(action_norm))
                .map(|(c, (v, n))| {
                    let (lo, hi) = (v.min / n, v.max / n);
                    let counted = if (lo, hi) == (-1.0, 1.0) {
                        grid(c.len())
                    } else {
                        spread(c.len(), lo, hi)
                    };
                    if *c == counted {
                        c.len().to_string()
                    } else {
                        toml_list(c)
                    }
                })
                .collect();
            t.push_str(&format!(
                "action_centres = [{}]  # per action: a count (over its range) or positions\n",
                ac.join(", ")
            ));
            t.push_str(&format!(
                "sigma = {sigma:?}\nkernel = \"{}\"\nlimit = {limit:?}\n",
                match kernel {
                    Kernel::Thesis => "thesis",
                    Kernel::Gaussian => "gaussian",
                }
            ));
        }
        FeatureSpec::Poly {
            projection,
            state_norm,
            action_norm,
            terms,
            limit,
        } => {
            let n = projection.mean.len();
            let plain = projection.mean.iter().all(|&m| m == 0.0)
                && projection.scale.iter().all(|&s| s == 1.0)
                && *projection == Projection::identity(vec![0.0; n], vec![1.0; n]);
            if !plain {
                bail!(
                    "the {} plant's polynomial map is not an identity projection",
                    plant.name()
                );
            }
            t.push_str("family = \"polynomial\"\nprojection = \"identity\"\nzscore = false\n");
            t.push_str(&format!(
                "state_norm = {}\naction_norm = {}\n",
                toml_list(state_norm),
                toml_list(action_norm)
            ));
            t.push_str("# exponents of (state coordinates..., actions...) per term\nterms = [\n");
            for term in terms {
                let e: Vec<String> = term.iter().map(u8::to_string).collect();
                t.push_str(&format!("    [{}],\n", e.join(", ")));
            }
            t.push_str(&format!("]\nlimit = {limit:?}\n"));
        }
    }
    Ok(t)
}

/// The header and rows of a CSV of transitions of a built-in plant.
pub fn transitions_csv(plant: &dyn Plant, data: &[Transition]) -> String {
    let states: Vec<String> = plant.state_names().iter().map(|n| column_name(n)).collect();
    let vars = plant.action_variables();
    let mut header = vec!["episode".to_string(), "step".to_string()];
    header.extend(states.iter().cloned());
    header.extend(vars.iter().map(|v| column_name(&v.name)));
    header.push("reward".into());
    header.extend(states.iter().map(|s| format!("next_{s}")));
    header.push("terminal".into());
    let mut out = header.join(",");
    out.push('\n');
    let (mut episode, mut step) = (0usize, 0usize);
    for (i, t) in data.iter().enumerate() {
        if i > 0 {
            let prev = &data[i - 1];
            if prev.terminal || prev.next != t.state {
                episode += 1;
                step = 0;
            }
        }
        let mut row = vec![episode.to_string(), step.to_string()];
        row.extend(t.state.iter().map(|x| format!("{x:?}")));
        row.extend(
            vars.iter()
                .zip(&t.codes)
                .map(|(v, &c)| format!("{:?}", code_value(v, c))),
        );
        row.push(format!("{:?}", t.reward));
        row.extend(t.next.iter().map(|x| format!("{x:?}")));
        row.push(if t.terminal { "1" } else { "0" }.into());
        out.push_str(&row.join(","));
        out.push('\n');
        step += 1;
    }
    out
}

/// What [`sample_to_csv`] wrote.
#[derive(Clone, Debug, PartialEq)]
pub struct SampleReport {
    /// Transitions written.
    pub transitions: usize,
    /// Where the spec went.
    pub spec: std::path::PathBuf,
}

/// The default spec path for a CSV: the same name with `.toml`.
pub fn default_spec_path(csv: &Path) -> std::path::PathBuf {
    csv.with_extension("toml")
}

/// Where [`sample_to_csv`] writes the spec, and with which map ([`spec_for_domain`]).
#[derive(Clone, Copy, Debug)]
pub struct SpecOut<'a> {
    /// The spec's path (default: the CSV's with the extension `.toml`).
    pub path: Option<&'a Path>,
    /// The feature map and learner it describes.
    pub features: FeatureSet,
}

/// Log `episodes` random-policy episodes of a built-in plant (as `bas-train train --domain`
/// collects them, same seed, same transitions) to a CSV at `out`, and write the matching
/// spec as `spec_out` says. Both files are written
/// whole or not at all; an existing file is replaced. With `explorer`, the episodes are a
/// blob's controller exploring instead ([`collect_exploring`]).
pub fn sample_to_csv(
    domain: Domain,
    plant: &dyn Plant,
    episodes: usize,
    seed: u64,
    out: &Path,
    spec_out: SpecOut<'_>,
    explorer: Option<(&AnyController<'_>, f64)>,
) -> Result<SampleReport> {
    if episodes == 0 {
        bail!("--episodes must be at least 1");
    }
    let spec_path = spec_out
        .path
        .map(Path::to_path_buf)
        .unwrap_or_else(|| default_spec_path(out));
    if spec_path == out {
        bail!(
            "the spec and the CSV would both be {}: give --spec-out another name",
            out.display()
        );
    }
    let data = match explorer {
        None => collect_random(plant, episodes, seed),
        Some((controller, eps)) => collect_exploring(plant, controller, eps, episodes, seed)?,
    };
    let spec = spec_for_domain(domain, plant, &data, spec_out.features)?;
    let csv = transitions_csv(plant, &data);
    let spec_existed = spec_path.exists();
    crate::write_atomic(&spec_path, spec.as_bytes())?;
    if let Err(e) = crate::write_atomic(out, csv.as_bytes()) {
        if !spec_existed {
            let _ = std::fs::remove_file(&spec_path);
        }
        return Err(e);
    }
    Ok(SampleReport {
        transitions: data.len(),
        spec: spec_path,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::import::{read_transitions, PlantSpec};

    #[test]
    fn generated_specs_parse() {
        for d in [Domain::Pendulum, Domain::Bicycle, Domain::DoubleIntegrator] {
            let data = collect_random(d.plant().as_ref(), 20, 1);
            let text = spec_for_domain(d, d.plant().as_ref(), &data, FeatureSet::Thesis).unwrap();
            let spec = PlantSpec::parse(&text, Path::new("x.toml"))
                .unwrap_or_else(|e| panic!("{d:?}: {e:#}\n{text}"));
            let states: Vec<Vec<f64>> = data.iter().map(|t| t.state.clone()).collect();
            let cfg = TrainConfig::thesis(d, Method::BasLspi);
            assert_eq!(
                spec.feature_spec(&states).unwrap(),
                train::thesis_features(d, &data, &cfg).unwrap(),
                "{d:?}"
            );
            assert_eq!(spec.train_config().formulation, cfg.formulation);
        }
    }

    /// `--features full`: the project's map as `train` fits it without validation, learned by
    /// BAS-FQI, with mirror images (all three built-in plants are symmetric) and the map
    /// fitted to the first log.
    #[test]
    fn generated_full_specs_are_the_project_recipe() {
        for d in [Domain::Pendulum, Domain::Bicycle, Domain::DoubleIntegrator] {
            let data = collect_random(d.plant().as_ref(), 20, 1);
            let text = spec_for_domain(d, d.plant().as_ref(), &data, FeatureSet::Full).unwrap();
            let spec = PlantSpec::parse(&text, Path::new("x.toml"))
                .unwrap_or_else(|e| panic!("{d:?}: {e:#}\n{text}"));
            let states: Vec<Vec<f64>> = data.iter().map(|t| t.state.clone()).collect();
            let cfg = TrainConfig::with_features(d, Method::BasFqi, FeatureSet::Full);
            assert_eq!(
                spec.feature_spec(&states).unwrap(),
                train::full_features_without_validation(d, &data, &cfg).unwrap(),
                "{d:?}"
            );
            let got = spec.train_config();
            assert_eq!(
                (got.method, got.formulation, got.kernel),
                (Method::BasFqi, cfg.formulation, cfg.kernel),
                "{d:?}"
            );
            assert!(spec.mirrors(), "{d:?}");
            assert_eq!(
                *spec.features.get_ref().coordinates().fit,
                crate::import::FitStates::FirstFile
            );
        }
    }

    /// Another action grid (levels, interleaved schedule): the spec says it, and the log
    /// reads back on its codes.
    #[test]
    fn other_grids_round_trip_through_spec_and_csv() {
        use crate::plant::options::ActionOptions;
        let d = Domain::Bicycle;
        let grids = [
            (
                ActionOptions {
                    levels: vec![3600, 5],
                    schedule: Schedule::Interleaved,
                    ..ActionOptions::default()
                },
                ["levels = 3600", "levels = 5"],
            ),
            (
                ActionOptions {
                    values: Some("-2,-0.5,-0.1,0,0.1,0.5,2;-0.02,0,0.02".into()),
                    ..ActionOptions::default()
                },
                [
                    "values = [-2.0, -0.5, -0.1, 0.0, 0.1, 0.5, 2.0]",
                    "values = [-0.02, 0.0, 0.02]",
                ],
            ),
            (
                ActionOptions {
                    levels: vec![1000, 7],
                    spacing: vec![Spacing::Logarithmic, Spacing::Cubic],
                    ..ActionOptions::default()
                },
                ["spacing = \"logarithmic\"", "spacing = \"cubic\""],
            ),
        ];
        for (grid, want) in grids {
            let plant = grid.apply(d.plant()).unwrap();
            let plant = plant.as_ref();
            let data = collect_random(plant, 10, 4);
            let text = spec_for_domain(d, plant, &data, FeatureSet::Thesis).unwrap();
            assert!(want.iter().all(|w| text.contains(w)), "{text}");
            let spec = PlantSpec::parse(&text, Path::new("b.toml")).unwrap();
            assert_eq!(spec.schedule, grid.schedule);
            assert_eq!(spec.action_variables(), plant.action_variables());
            let csv = transitions_csv(plant, &data);
            let (back, report) = read_transitions(&csv, Path::new("b.csv"), &spec).unwrap();
            assert_eq!(back, data, "{grid:?}");
            assert!(report.snapped.iter().all(|s| s.off_grid == 0));
        }
    }

    #[test]
    fn csv_round_trips_the_transitions() {
        let d = Domain::Bicycle;
        let data = collect_random(d.plant().as_ref(), 30, 2);
        let spec = PlantSpec::parse(
            &spec_for_domain(d, d.plant().as_ref(), &data, FeatureSet::Thesis).unwrap(),
            Path::new("b.toml"),
        )
        .unwrap();
        let csv = transitions_csv(d.plant().as_ref(), &data);
        let (back, report) =
            read_transitions(&format!("\u{feff}{csv}"), Path::new("b.csv"), &spec).unwrap();
        assert_eq!(back, data);
        assert_eq!(report.episodes, 30);
        assert!(report.snapped.iter().all(|s| s.off_grid == 0));
        assert_eq!(report.ignored_columns, vec!["episode", "step"]);
    }
}
