//! The checks of a spec's values, each error located at `file:line:column`.
use std::fmt;
use std::path::Path;

use anyhow::{anyhow, Context, Result};

use super::monomials::monomials;
use super::spec::{CentreAxis, Centres, FeaturesSpec, PerAxis, PlantSpec, ProjectionKind};
use crate::plant::{check_values, levels_of, LevelsError};

/// Most state variables a spec may have (the host tools' capacity).
pub const MAX_STATES: usize = 8;
/// Most action dimensions a spec may have.
pub const MAX_ACTIONS: usize = 4;

/// 1-based line and column (in characters) of byte `at` of `text`.
pub fn line_col(text: &str, at: usize) -> (usize, usize) {
    let at = at.min(text.len());
    let mut at = at;
    while !text.is_char_boundary(at) {
        at -= 1;
    }
    let before = &text[..at];
    let line = before.matches('\n').count() + 1;
    let start = before.rfind('\n').map(|i| i + 1).unwrap_or(0);
    (line, before[start..].chars().count() + 1)
}

pub(super) fn located(path: &Path, text: &str, at: usize, msg: impl fmt::Display) -> anyhow::Error {
    let (l, c) = line_col(text, at);
    anyhow!("{}:{l}:{c}: {msg}", path.display())
}

impl PlantSpec {
    /// Parse and check a spec; errors are `file:line:column: what was expected`.
    pub fn parse(text: &str, path: &Path) -> Result<PlantSpec> {
        let spec: PlantSpec = toml::from_str(text).map_err(|e| {
            let at = e.span().map(|s| s.start).unwrap_or(0);
            located(path, text, at, e.message().trim_end())
        })?;
        spec.check(text, path)?;
        Ok(spec)
    }

    /// Read and parse a spec file.
    pub fn load(path: &Path) -> Result<PlantSpec> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read plant spec {}", path.display()))?;
        PlantSpec::parse(&text, path)
    }

    fn check(&self, text: &str, path: &Path) -> Result<()> {
        let at = |s: std::ops::Range<usize>, msg: String| located(path, text, s.start, msg);
        let gamma = *self.gamma.get_ref();
        if !(gamma > 0.0 && gamma < 1.0) {
            return Err(at(
                self.gamma.span(),
                format!("gamma: expected a discount factor in (0, 1), found {gamma}"),
            ));
        }
        let states = self.state.get_ref();
        if states.is_empty() || states.len() > MAX_STATES {
            return Err(at(
                self.state.span(),
                format!(
                    "state: expected 1 to {MAX_STATES} [[state]] tables, found {}",
                    states.len()
                ),
            ));
        }
        let actions = self.action.get_ref();
        if actions.is_empty() || actions.len() > MAX_ACTIONS {
            return Err(at(
                self.action.span(),
                format!(
                    "action: expected 1 to {MAX_ACTIONS} [[action]] tables, found {}",
                    actions.len()
                ),
            ));
        }
        for a in actions {
            let fail = |span: std::ops::Range<usize>, e: &dyn fmt::Display| {
                Err(at(span, format!("action {:?}: {e}", a.name)))
            };
            if let Some(values) = &a.values {
                let given = [
                    ("min", a.min.as_ref().map(|x| x.span())),
                    ("max", a.max.as_ref().map(|x| x.span())),
                    ("levels", a.levels.as_ref().map(|x| x.span())),
                    ("bits", a.bits.as_ref().map(|x| x.span())),
                    ("spacing", a.spacing.as_ref().map(|x| x.span())),
                ];
                if let Some((field, Some(span))) = given.into_iter().find(|g| g.1.is_some()) {
                    return fail(
                        span,
                        &format!("`values` lists every level: give no `{field}` with it"),
                    );
                }
                let entries = values.get_ref();
                let v: Vec<f64> = entries.iter().map(|x| *x.get_ref()).collect();
                if let Err(e) = check_values(&v) {
                    let span = e
                        .entry
                        .and_then(|i| entries.get(i))
                        .map_or(values.span(), |x| x.span());
                    return fail(span, &e);
                }
                continue;
            }
            let (levels, bits) = (a.levels.as_ref(), a.bits.as_ref());
            let (Some(min), Some(max)) = (a.min.as_ref(), a.max.as_ref()) else {
                let missing = if a.min.is_none() { "min" } else { "max" };
                return fail(
                    self.action.span(),
                    &format!("missing `{missing}` (or give the levels as `values = [...]`)"),
                );
            };
            if let Err(e) = levels_of(levels.map(|l| *l.get_ref()), bits.map(|b| *b.get_ref())) {
                let span = match (&e, levels, bits) {
                    (LevelsError::Bits(_), _, Some(b)) => b.span(),
                    (LevelsError::Missing, _, _) => max.span(),
                    (_, Some(l), _) => l.span(),
                    _ => max.span(),
                };
                return fail(span, &e);
            }
            if let (Some(s), Err(e)) = (&a.spacing, a.spacing()) {
                return fail(s.span(), &format!("spacing: {e}, found {:?}", s.get_ref()));
            }
            let (min, max) = (*min.get_ref(), *max.get_ref());
            if !(min.is_finite() && max.is_finite() && min < max) {
                return fail(
                    a.max.as_ref().map_or(0..0, |m| m.span()),
                    &format!("expected finite min < max, found min = {min}, max = {max}"),
                );
            }
            // bas-embedded keeps the range in f32.
            if min.abs() > 1e30 || max.abs() > 1e30 {
                return fail(
                    a.min.as_ref().map_or(0..0, |m| m.span()),
                    &"min and max must be within ±1e30",
                );
            }
        }
        // Every CSV column named once.
        let mut names: Vec<(String, &str)> = Vec::new();
        for s in states {
            names.push((s.column.clone(), "a state column"));
            names.push((s.next_column(), "a next-state column"));
        }
        for a in actions {
            names.push((a.column.clone(), "an action column"));
        }
        names.push((self.columns.reward.clone(), "the reward column"));
        names.push((self.columns.terminal.clone(), "the terminal column"));
        for (i, (n, what)) in names.iter().enumerate() {
            if n.trim().is_empty() {
                return Err(at(
                    self.state.span(),
                    format!("{what}: expected a column name, found an empty one"),
                ));
            }
            if let Some((_, other)) = names[..i].iter().find(|(m, _)| m == n) {
                return Err(at(
                    self.state.span(),
                    format!("column {n:?} is named twice (as {other} and as {what})"),
                ));
            }
        }
        let fat = |msg: String| at(self.features.span(), format!("[features]: {msg}"));
        let coords = self.coordinates();
        let c = self.features.get_ref().coordinates();
        let (projection, components, limit) = (c.projection, c.components, c.limit);
        let (state_norm, action_norm) = (c.state_norm, c.action_norm);
        if *projection == ProjectionKind::Pca && !(1..=states.len()).contains(components) {
            return Err(fat(format!(
                "components: expected 1 to {} (the number of state variables), found {components}",
                states.len()
            )));
        }
        if coords + actions.len() > bas_embedded::features::MAX_AXES {
            return Err(fat(format!(
                "{coords} state coordinates and {} actions: at most {} axes in all",
                actions.len(),
                bas_embedded::features::MAX_AXES
            )));
        }
        per_axis(state_norm, coords, "state_norm", "state coordinate").map_err(fat)?;
        if let Some(n) = action_norm {
            per_axis(n, actions.len(), "action_norm", "action").map_err(fat)?;
        }
        // σ first: an RBF map's default limit is computed from it.
        if let FeaturesSpec::Rbf { sigma, .. } = self.features.get_ref() {
            if !(sigma.is_finite() && *sigma > 0.0) {
                return Err(fat(format!(
                    "sigma: expected a positive number, found {sigma}"
                )));
            }
        }
        if !(limit.is_finite() && limit > 0.0) {
            return Err(fat(format!(
                "limit: expected a positive number, found {limit}"
            )));
        }
        match self.features.get_ref() {
            FeaturesSpec::Rbf {
                state_centres,
                action_centres,
                sigma,
                kernel,
                ..
            } => {
                centre_axes(state_centres, coords, "state_centres", "state coordinate")
                    .map_err(fat)?;
                centre_axes(action_centres, actions.len(), "action_centres", "action")
                    .map_err(fat)?;
                self.within_kernel_units(*sigma, kernel.kernel(), limit)
                    .map_err(fat)?;
            }
            FeaturesSpec::Polynomial { terms, degree, .. } => {
                if limit > 1.25 {
                    return Err(fat(format!(
                        "limit: polynomial features take at most 1.25 (fixed point), found {limit}"
                    )));
                }
                let axes = coords + actions.len();
                let terms = match (terms, degree) {
                    (Some(t), None) => t.clone(),
                    (None, Some(d)) => monomials(axes, *d),
                    _ => {
                        return Err(fat(
                            "expected exactly one of `terms` and `degree`".to_string()
                        ))
                    }
                };
                if terms.is_empty() || terms.len() > bas_embedded::features::MAX_TERMS {
                    return Err(fat(format!(
                        "expected 1 to {} polynomial terms, found {}",
                        bas_embedded::features::MAX_TERMS,
                        terms.len()
                    )));
                }
                if let Some((i, t)) = terms.iter().enumerate().find(|(_, t)| t.len() != axes) {
                    return Err(fat(format!(
                        "terms[{i}]: expected {axes} exponents ({coords} state coordinates, then {} actions), found {}",
                        actions.len(),
                        t.len()
                    )));
                }
                if terms.iter().flatten().any(|&e| e > 4) {
                    return Err(fat("terms: exponents above 4 are not supported".into()));
                }
            }
        }
        if let Some(m) = self.mirror.as_ref().filter(|m| *m.get_ref()) {
            for v in self.action_variables() {
                if let Some(k) = crate::data::asymmetric_code(&v) {
                    let top = v.max_code();
                    return Err(at(
                        m.span(),
                        format!(
                            "mirror: needs every action's values symmetric about 0, and action {:?} has code {k} = {} but code {} = {}",
                            v.name,
                            v.value(k),
                            top - k,
                            v.value(top - k)
                        ),
                    ));
                }
            }
        }
        if let Some(e) = &self.learn.epsilon {
            let v = *e.get_ref();
            if !(v.is_finite() && v > 0.0) {
                return Err(at(
                    e.span(),
                    format!("[learn] epsilon: expected a positive number, found {v}"),
                ));
            }
        }
        if let Some(r) = &self.learn.ridge {
            let v = *r.get_ref();
            if !(v.is_finite() && v >= 0.0) {
                return Err(at(
                    r.span(),
                    format!("[learn] ridge: expected a non-negative number, found {v}"),
                ));
            }
        }
        Ok(())
    }
}

fn per_axis(p: &PerAxis, n: usize, field: &str, what: &str) -> std::result::Result<(), String> {
    let xs = match p {
        PerAxis::All(x) => vec![*x],
        PerAxis::Each(xs) => {
            if xs.len() != n {
                return Err(format!(
                    "{field}: expected one number per {what} ({n}), found {}",
                    xs.len()
                ));
            }
            xs.clone()
        }
    };
    match xs.iter().find(|x| !(x.is_finite() && **x > 0.0)) {
        Some(x) => Err(format!("{field}: expected positive numbers, found {x}")),
        None => Ok(()),
    }
}

fn centre_axes(c: &Centres, n: usize, field: &str, what: &str) -> std::result::Result<(), String> {
    if let Centres::Each(axes) = c {
        if axes.len() != n {
            return Err(format!(
                "{field}: expected one entry per {what} ({n}), found {}",
                axes.len()
            ));
        }
        for (i, a) in axes.iter().enumerate() {
            if let CentreAxis::At(xs) = a {
                if xs.is_empty() || xs.len() > bas_embedded::features::MAX_CENTRES {
                    return Err(format!(
                        "{field}[{i}]: expected 1 to {} centre positions, found {}",
                        bas_embedded::features::MAX_CENTRES,
                        xs.len()
                    ));
                }
                // Their range is the firmware's, in kernel units (`range`).
                if let Some(x) = xs.iter().find(|x| !x.is_finite()) {
                    return Err(format!(
                        "{field}[{i}]: expected finite positions, found {x}"
                    ));
                }
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::import::fixtures::{pendulum_spec, spec_error as err};

    #[test]
    fn spec_errors_have_locations() {
        let good = pendulum_spec();
        let e = err(&good.replace("levels = 256", "levels = 1"));
        assert!(
            e.starts_with("p.toml:") && e.contains("levels: expected 2 to 65536, found 1"),
            "{e}"
        );
        let line = good.lines().position(|l| l.starts_with("levels")).unwrap() + 1;
        assert!(e.starts_with(&format!("p.toml:{line}:10:")), "{e}");
        let e = err(&good.replace("levels = 256", "levels = 65537"));
        assert!(
            e.contains("levels: expected 2 to 65536, found 65537"),
            "{e}"
        );
        // The older spelling reads, and is checked as before.
        assert!(PlantSpec::parse(
            &good.replace("levels = 256", "bits = 8"),
            Path::new("p.toml")
        )
        .is_ok());
        let e = err(&good.replace("levels = 256", "bits = 17"));
        assert!(e.contains("bits: expected 1 to 16"), "{e}");
        let e = err(&good.replace("levels = 256", "levels = 256\nbits = 8"));
        assert!(e.contains("give `levels` or `bits`, not both"), "{e}");
        let e = err(&good.replace("levels = 256\n", ""));
        assert!(e.contains("missing `levels = N`"), "{e}");
        // Listed values and spacings, each error at the offending entry or field.
        let listed = good
            .replace("levels = 256\n", "")
            .replace("min = -50.0\nmax = 50.0\n", "");
        assert!(
            listed.len() < good.len() - 20,
            "the fixture's action table moved"
        );
        let with = |v: &str| {
            listed.replace(
                "column = \"force\"\n",
                &format!("column = \"force\"\n{v}\n"),
            )
        };
        let ok = PlantSpec::parse(&with("values = [-50, -12, 0, 12, 50]"), Path::new("p.toml"));
        let vars = ok.unwrap().action_variables();
        assert_eq!(vars[0].values, [-50.0, -12.0, 0.0, 12.0, 50.0]);
        for (values, want, column) in [
            (
                "values = [-50, 12, 0, 50]",
                "values: not strictly increasing: entry 2 (0) after 12",
                20,
            ),
            (
                "values = [-50, nan, 50]",
                "values: entry 1 is NaN, not a finite number",
                16,
            ),
            (
                "values = [-50, 12, inf]",
                "values: entry 2 is inf, not a finite number",
                20,
            ),
            (
                "values = [3]",
                "values: expected 2 to 65536 values, found 1",
                10,
            ),
        ] {
            let text = with(values);
            let e = err(&text);
            let line = text.lines().position(|l| l.starts_with("values")).unwrap() + 1;
            assert!(
                e.starts_with(&format!(
                    "p.toml:{line}:{column}: action \"force [N]\": {want}"
                )),
                "{values}: {e}"
            );
        }
        let e = err(&with("values = [-1, 1]\nlevels = 2"));
        assert!(
            e.contains("`values` lists every level: give no `levels` with it"),
            "{e}"
        );
        let e = err(&good.replace("levels = 256", "levels = 256\nspacing = \"zigzag\""));
        assert!(
            e.contains("spacing: expected `even`, `cubic` or `logarithmic`"),
            "{e}"
        );
        let cubic = PlantSpec::parse(
            &good.replace("levels = 256", "levels = 1000\nspacing = \"cubic\""),
            Path::new("p.toml"),
        );
        let var = &cubic.unwrap().action_variables()[0];
        assert_eq!(
            (var.levels, var.spacing),
            (1000, bas_embedded::action::Spacing::Cubic)
        );
        let e = err(&listed);
        assert!(e.contains("missing `min`"), "{e}");
        let e = err(&format!("schedule = \"zigzag\"\n{good}"));
        assert!(
            e.starts_with("p.toml:1:12:") && e.contains("unknown variant"),
            "{e}"
        );

        let e = err(&good.replace("gamma = 0.98", "gamma = 1.5"));
        assert!(
            e.contains("p.toml:") && e.contains("gamma: expected a discount factor"),
            "{e}"
        );
        let e = err(&good.replace("gamma = 0.98", "gamma = \"high\""));
        assert!(
            e.contains("invalid type: string \"high\", expected f64"),
            "{e}"
        );
        let e = err(&good.replace("kernel = \"thesis\"", "kernel = \"box\""));
        assert!(
            e.contains("unknown variant `box`, expected `thesis` or `gaussian`"),
            "{e}"
        );
        let e = err(&good.replace("family = \"rbf\"", "family = \"rbf\"\nbogus = 1"));
        assert!(e.contains("unknown field `bogus`"), "{e}");
        let e = err(&good.replace("action_centres = [6]", "action_centres = [6, 3]"));
        assert!(
            e.contains("action_centres: expected one entry per action (1), found 2"),
            "{e}"
        );
        let e = err(&good.replace("state_centres = [5]", "state_centres = [9]"));
        assert!(
            e.contains("expected a number of centres from 1 to 8, found 9"),
            "{e}"
        );
        let e = err(&good.replace("[[action]]", "[[action]]\nmin = 3"));
        assert!(e.contains("duplicate key"), "{e}");
        let e = err("gamma = 0.9\n[[state]]\nname = \"x\"\n");
        assert!(
            e.starts_with("p.toml:") && e.contains("missing field `column`"),
            "{e}"
        );
        let e = err(&format!("{good}\n[learn]\nepsilon = -1.0\n"));
        let line = good.lines().count() + 3;
        assert!(
            e.starts_with(&format!(
                "p.toml:{line}:11: [learn] epsilon: expected a positive"
            )),
            "{e}"
        );
        let e = err(&good.replace("column = \"force\"", "column = \"theta\""));
        assert!(e.contains("column \"theta\" is named twice"), "{e}");
    }

    /// `mirror = true` needs a grid symmetric about 0, refused at the field otherwise with
    /// the first pair of codes whose values are not opposite; `fit` takes its two values.
    #[test]
    fn mirror_and_fit_are_checked() {
        let good = pendulum_spec().replace("[columns]", "mirror = true\n\n[columns]");
        let spec = PlantSpec::parse(&good, Path::new("p.toml")).unwrap();
        assert!(spec.mirrors());
        let line = good.lines().position(|l| l.starts_with("mirror")).unwrap() + 1;
        let e = err(&good.replace("min = -50.0", "min = -40.0"));
        assert!(
            e.starts_with(&format!("p.toml:{line}:10: mirror: needs every action's values symmetric about 0, and action \"force [N]\" has code 0 = -40 but code 255 = 50")),
            "{e}"
        );
        let listed = good.replace("levels = 256\n", "").replace(
            "min = -50.0\nmax = 50.0\n",
            "values = [-50, -10, 0, 12, 50]\n",
        );
        let e = err(&listed);
        assert!(e.contains("has code 1 = -10 but code 3 = 12"), "{e}");
        let first = good.replace("[features]\n", "[features]\nfit = \"first-file\"\n");
        let spec = PlantSpec::parse(&first, Path::new("p.toml")).unwrap();
        assert_eq!(
            *spec.features.get_ref().coordinates().fit,
            crate::import::FitStates::FirstFile
        );
        let e = err(&good.replace("[features]\n", "[features]\nfit = \"last\"\n"));
        assert!(e.contains("unknown variant `last`"), "{e}");
    }
}
