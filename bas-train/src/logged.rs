//! Your own plant: train from logged transitions (a CSV) described by a plant spec (TOML).
//!
//! The CSV has a header row and one transition per line: the state columns, the action
//! columns, the reward, the next-state columns and a terminal flag (other columns are
//! allowed and ignored). The spec names those columns and describes the plant: state
//! variables, action dimensions (range and resolution bits), γ, the feature map, the
//! formulation and the learner. Learning reuses [`crate::train::fit`] — the same code that
//! trains the built-in plants — so a log of a built-in plant with its generated spec gives
//! the same model, bit for bit, as training on the plant directly.
//!
//! ```toml
//! name = "pendulum"
//! gamma = 0.98
//! method = "bas-lspi"        # bas-lspi | bas-fqi
//! formulation = "v"          # v | q
//!
//! [columns]                  # the defaults
//! reward = "reward"
//! terminal = "terminal"      # 0/1 or true/false
//!
//! [[state]]
//! name = "theta [rad]"
//! column = "theta"
//! next = "next_theta"        # default: "next_" + column
//!
//! [[state]]
//! name = "theta_dot [rad/s]"
//! column = "theta_dot"
//!
//! [[action]]
//! name = "force [N]"
//! column = "force"
//! min = -50.0
//! max = 50.0
//! bits = 8
//!
//! [features]
//! family = "rbf"             # rbf | polynomial
//! projection = "pca"         # pca | identity
//! zscore = true              # standardise each state variable first
//! components = 1             # principal components kept
//! state_norm = 1.5           # n_pc: coordinate = pc / n_pc (one number, or one per coordinate)
//! state_centres = 5          # per coordinate: a count (grid on [-1, 1]) or a list of positions
//! action_norm = [50.0]       # n_u per action: coordinate = u / n_u
//! action_centres = [6]       # per action: a count (spread over the action's range) or positions
//! sigma = 1.0
//! kernel = "thesis"          # thesis: exp(-|x-c|/2σ²) | gaussian: exp(-|x-c|²/2σ²)
//! limit = 8.0                # state coordinates saturate at ± this (normalised units)
//! ```
//!
//! A `polynomial` feature map takes `terms` (exponents per coordinate, state coordinates then
//! actions, e.g. `[[0, 0, 0], [1, 0, 0], [0, 0, 2]]`) or `degree` (every monomial up to it),
//! defaults to `projection = "identity"`, `zscore = false` and `limit = 1.25` (the most the
//! fixed-point format takes). An optional `[learn]` table sets `epsilon`, `max_iterations`
//! and `ridge` of the learner (a fixed ridge instead of the one chosen from the data).
//!
//! Every error names the file, line and column and says what was expected; NaN, infinite
//! and missing values are errors, never dropped. Logged actions are snapped to the nearest
//! code of the action grid; how many were off the grid, and by how much, is reported.
use std::fmt;
use std::path::Path;

use anyhow::{anyhow, bail, Context, Result};
use bas_embedded::Kernel;
use serde::de::{self, Deserializer, SeqAccess, Visitor};
use serde::Deserialize;
use toml::Spanned;

use crate::data::{code_value, collect_random, Transition};
use crate::learn::{LearnOptions, Ridge};
use crate::model::{grid, FeatureSpec, Model, Projection, Provenance};
use crate::plant::{ActionVariable, Domain};
use crate::train::{self, Formulation, Method, TrainConfig};

/// Most state variables a spec may have (the host tools' capacity).
pub const MAX_STATES: usize = 8;
/// Most action dimensions a spec may have.
pub const MAX_ACTIONS: usize = 4;
/// A logged action within this fraction of a code step of a grid point counts as on the grid.
pub const ON_GRID: f64 = 1e-6;
/// At most this many problems are listed in one error.
const MAX_LISTED: usize = 10;

// ---------------------------------------------------------------------------------------
// The plant spec.

/// The learner a spec may choose (the action-search learners).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SpecMethod {
    /// Action search with LSPI.
    #[default]
    BasLspi,
    /// Action search with fitted iteration.
    BasFqi,
}

impl SpecMethod {
    fn method(self) -> Method {
        match self {
            SpecMethod::BasLspi => Method::BasLspi,
            SpecMethod::BasFqi => Method::BasFqi,
        }
    }
}

/// V or Q formulation, as the spec spells it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SpecFormulation {
    /// V values over the tree's nodes.
    #[default]
    V,
    /// Q values of the binary choice.
    Q,
}

/// The RBF kernel, as the spec spells it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SpecKernel {
    /// exp(-‖x-c‖/2σ²), as printed in the thesis.
    #[default]
    Thesis,
    /// exp(-‖x-c‖²/2σ²).
    Gaussian,
}

/// How the state becomes coordinates.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ProjectionKind {
    /// The first `components` principal directions.
    Pca,
    /// Every state variable is a coordinate.
    Identity,
}

/// One number for every axis, or one per axis.
#[derive(Clone, Debug, PartialEq)]
pub enum PerAxis {
    /// The same value for every axis.
    All(f64),
    /// One value per axis.
    Each(Vec<f64>),
}

/// The centres of one axis.
#[derive(Clone, Debug, PartialEq)]
pub enum CentreAxis {
    /// So many equally spaced centres (both ends included).
    Count(usize),
    /// Explicit positions, in normalised units.
    At(Vec<f64>),
}

/// Centres: one count for every axis, or one [`CentreAxis`] per axis.
#[derive(Clone, Debug, PartialEq)]
pub enum Centres {
    /// The same count on every axis.
    All(usize),
    /// One entry per axis.
    Each(Vec<CentreAxis>),
}

fn count_from<E: de::Error>(v: i128) -> Result<usize, E> {
    if (1..=i128::from(bas_embedded::features::MAX_CENTRES as u32)).contains(&v) {
        Ok(v as usize)
    } else {
        Err(E::custom(format!(
            "expected a number of centres from 1 to {}, found {v}",
            bas_embedded::features::MAX_CENTRES
        )))
    }
}

impl<'de> Deserialize<'de> for PerAxis {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = PerAxis;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a number, or a list of numbers (one per axis)")
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> Result<PerAxis, E> {
                Ok(PerAxis::All(v))
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<PerAxis, E> {
                Ok(PerAxis::All(v as f64))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<PerAxis, E> {
                Ok(PerAxis::All(v as f64))
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<PerAxis, A::Error> {
                let mut out = Vec::new();
                while let Some(x) = seq.next_element::<f64>()? {
                    out.push(x);
                }
                Ok(PerAxis::Each(out))
            }
        }
        d.deserialize_any(V)
    }
}

impl<'de> Deserialize<'de> for CentreAxis {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = CentreAxis;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a number of centres, or a list of centre positions")
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<CentreAxis, E> {
                count_from(i128::from(v)).map(CentreAxis::Count)
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<CentreAxis, E> {
                count_from(i128::from(v)).map(CentreAxis::Count)
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<CentreAxis, A::Error> {
                let mut out = Vec::new();
                while let Some(x) = seq.next_element::<f64>()? {
                    out.push(x);
                }
                Ok(CentreAxis::At(out))
            }
        }
        d.deserialize_any(V)
    }
}

impl<'de> Deserialize<'de> for Centres {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = Centres;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str(
                    "a number of centres, or a list with a count or a list of positions per axis",
                )
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<Centres, E> {
                count_from(i128::from(v)).map(Centres::All)
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<Centres, E> {
                count_from(i128::from(v)).map(Centres::All)
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Centres, A::Error> {
                let mut out = Vec::new();
                while let Some(x) = seq.next_element::<CentreAxis>()? {
                    out.push(x);
                }
                Ok(Centres::Each(out))
            }
        }
        d.deserialize_any(V)
    }
}

/// One state variable of the spec.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StateSpec {
    /// Name with unit (kept in the model file).
    pub name: String,
    /// CSV column of the state before the action.
    pub column: String,
    /// CSV column of the state after it (default `"next_" + column`).
    pub next: Option<String>,
}

impl StateSpec {
    /// The next-state column.
    pub fn next_column(&self) -> String {
        self.next
            .clone()
            .unwrap_or_else(|| format!("next_{}", self.column))
    }
}

/// One action dimension of the spec.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActionSpec {
    /// Name with unit.
    pub name: String,
    /// CSV column.
    pub column: String,
    /// Value of code 0.
    pub min: Spanned<f64>,
    /// Value of the largest code.
    pub max: Spanned<f64>,
    /// Resolution bits, 1 to 16.
    pub bits: Spanned<u8>,
}

/// Column names of the reward and the terminal flag.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Columns {
    /// Reward column.
    #[serde(default = "default_reward")]
    pub reward: String,
    /// Terminal-flag column (0/1, true/false).
    #[serde(default = "default_terminal")]
    pub terminal: String,
}

fn default_reward() -> String {
    "reward".into()
}
fn default_terminal() -> String {
    "terminal".into()
}

impl Default for Columns {
    fn default() -> Self {
        Columns {
            reward: default_reward(),
            terminal: default_terminal(),
        }
    }
}

fn yes() -> bool {
    true
}
fn one() -> usize {
    1
}
fn pca() -> ProjectionKind {
    ProjectionKind::Pca
}
fn identity() -> ProjectionKind {
    ProjectionKind::Identity
}
fn unit() -> PerAxis {
    PerAxis::All(1.0)
}
fn sigma_one() -> f64 {
    1.0
}
fn rbf_limit() -> f64 {
    8.0
}
fn poly_limit() -> f64 {
    1.25
}

/// The feature map of the spec.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(tag = "family", rename_all = "kebab-case", deny_unknown_fields)]
pub enum FeaturesSpec {
    /// A constant plus an RBF grid over the state coordinates and the actions.
    Rbf {
        /// State → coordinates (default PCA).
        #[serde(default = "pca")]
        projection: ProjectionKind,
        /// Standardise each state variable first (default true).
        #[serde(default = "yes")]
        zscore: bool,
        /// Principal components kept (PCA only; default 1).
        #[serde(default = "one")]
        components: usize,
        /// Divisor of each state coordinate (the thesis's n_pc; default 1).
        #[serde(default = "unit")]
        state_norm: PerAxis,
        /// Centres per state coordinate.
        state_centres: Centres,
        /// Divisor of each action (the thesis's n_u; default half of the range).
        action_norm: Option<PerAxis>,
        /// Centres per action.
        action_centres: Centres,
        /// Width σ (default 1).
        #[serde(default = "sigma_one")]
        sigma: f64,
        /// The kernel (default thesis).
        #[serde(default)]
        kernel: SpecKernel,
        /// Saturation of the normalised state coordinates (default 8).
        #[serde(default = "rbf_limit")]
        limit: f64,
    },
    /// Monomials of the coordinates and the actions.
    Polynomial {
        /// State → coordinates (default identity).
        #[serde(default = "identity")]
        projection: ProjectionKind,
        /// Standardise each state variable first (default false).
        #[serde(default)]
        zscore: bool,
        /// Principal components kept (PCA only; default 1).
        #[serde(default = "one")]
        components: usize,
        /// Divisor of each state coordinate (default 1).
        #[serde(default = "unit")]
        state_norm: PerAxis,
        /// Divisor of each action (default half of the range).
        action_norm: Option<PerAxis>,
        /// Exponents per term: one per coordinate, then one per action.
        terms: Option<Vec<Vec<u8>>>,
        /// Every monomial of total degree up to this (instead of `terms`).
        degree: Option<u8>,
        /// Saturation of the normalised state coordinates (default 1.25, the most allowed).
        #[serde(default = "poly_limit")]
        limit: f64,
    },
}

/// Optional learner settings.
#[derive(Clone, Debug, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LearnSpec {
    /// Stop when the weights change by less than this.
    pub epsilon: Option<Spanned<f64>>,
    /// Iteration limit.
    pub max_iterations: Option<usize>,
    /// A fixed ridge of the least-squares problems (default: chosen from the data).
    pub ridge: Option<Spanned<f64>>,
}

/// A plant spec as written in the TOML file.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantSpec {
    /// Name of the plant (kept in the model's provenance).
    #[serde(default)]
    pub name: Option<String>,
    /// Discount factor, in (0, 1).
    pub gamma: Spanned<f64>,
    /// The learner.
    #[serde(default)]
    pub method: SpecMethod,
    /// The formulation.
    #[serde(default)]
    pub formulation: SpecFormulation,
    /// Reward and terminal columns.
    #[serde(default)]
    pub columns: Columns,
    /// State variables, in input order.
    pub state: Spanned<Vec<StateSpec>>,
    /// Action dimensions, in search order.
    pub action: Spanned<Vec<ActionSpec>>,
    /// The feature map.
    pub features: Spanned<FeaturesSpec>,
    /// Learner settings.
    #[serde(default)]
    pub learn: LearnSpec,
}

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

fn located(path: &Path, text: &str, at: usize, msg: impl fmt::Display) -> anyhow::Error {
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

    /// Number of state coordinates the feature map has.
    pub fn coordinates(&self) -> usize {
        let n = self.state.get_ref().len();
        match self.features.get_ref() {
            FeaturesSpec::Rbf {
                projection,
                components,
                ..
            }
            | FeaturesSpec::Polynomial {
                projection,
                components,
                ..
            } => match projection {
                ProjectionKind::Pca => *components,
                ProjectionKind::Identity => n,
            },
        }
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
            let bits = *a.bits.get_ref();
            if !(1..=16).contains(&bits) {
                return Err(at(
                    a.bits.span(),
                    format!("action {:?}: bits: expected 1 to 16, found {bits}", a.name),
                ));
            }
            let (min, max) = (*a.min.get_ref(), *a.max.get_ref());
            if !(min.is_finite() && max.is_finite() && min < max) {
                return Err(at(
                    a.max.span(),
                    format!(
                        "action {:?}: expected finite min < max, found min = {min}, max = {max}",
                        a.name
                    ),
                ));
            }
            // bas-embedded keeps the range in f32.
            if min.abs() > 1e30 || max.abs() > 1e30 {
                return Err(at(
                    a.min.span(),
                    format!("action {:?}: min and max must be within ±1e30", a.name),
                ));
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
        let (projection, components, state_norm, action_norm, limit) = match self.features.get_ref()
        {
            FeaturesSpec::Rbf {
                projection,
                components,
                state_norm,
                action_norm,
                limit,
                ..
            }
            | FeaturesSpec::Polynomial {
                projection,
                components,
                state_norm,
                action_norm,
                limit,
                ..
            } => (projection, components, state_norm, action_norm, limit),
        };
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
        if !(limit.is_finite() && *limit > 0.0) {
            return Err(fat(format!(
                "limit: expected a positive number, found {limit}"
            )));
        }
        match self.features.get_ref() {
            FeaturesSpec::Rbf {
                state_centres,
                action_centres,
                sigma,
                ..
            } => {
                if !(sigma.is_finite() && *sigma > 0.0) {
                    return Err(fat(format!(
                        "sigma: expected a positive number, found {sigma}"
                    )));
                }
                centre_axes(state_centres, coords, "state_centres", "state coordinate")
                    .map_err(fat)?;
                centre_axes(action_centres, actions.len(), "action_centres", "action")
                    .map_err(fat)?;
            }
            FeaturesSpec::Polynomial { terms, degree, .. } => {
                if *limit > 1.25 {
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

    /// The action variables of the model.
    pub fn action_variables(&self) -> Vec<ActionVariable> {
        self.action
            .get_ref()
            .iter()
            .map(|a| ActionVariable {
                name: a.name.clone(),
                min: *a.min.get_ref(),
                max: *a.max.get_ref(),
                bits: *a.bits.get_ref(),
            })
            .collect()
    }

    /// The training configuration the spec describes.
    pub fn train_config(&self) -> TrainConfig {
        let method = self.method.method();
        // Start from a built-in configuration so fields added later get their defaults.
        let mut cfg = TrainConfig::thesis(Domain::Pendulum, method);
        cfg.formulation = match self.formulation {
            SpecFormulation::V => Formulation::V,
            SpecFormulation::Q => Formulation::Q,
        };
        let (kernel, zscore) = match self.features.get_ref() {
            FeaturesSpec::Rbf { kernel, zscore, .. } => (kernel_of(*kernel), *zscore),
            FeaturesSpec::Polynomial { zscore, .. } => (Kernel::Thesis, *zscore),
        };
        cfg.kernel = kernel;
        cfg.zscore = zscore;
        let l = &self.learn;
        if l.epsilon.is_some() || l.max_iterations.is_some() || l.ridge.is_some() {
            let base = method.learn_options();
            cfg.learn = Some(LearnOptions {
                epsilon: l.epsilon.as_ref().map_or(base.epsilon, |e| *e.get_ref()),
                max_iterations: l.max_iterations.unwrap_or(base.max_iterations),
                ridge: l
                    .ridge
                    .as_ref()
                    .map_or(base.ridge, |r| Ridge::Fixed(*r.get_ref())),
            });
        }
        cfg
    }

    /// The feature map fitted to the training states.
    pub fn feature_spec(&self, states: &[Vec<f64>]) -> Result<FeatureSpec> {
        let n = self.state.get_ref().len();
        let coords = self.coordinates();
        let actions = self.action.get_ref();
        let (projection, zscore, components, state_norm, action_norm, limit) =
            match self.features.get_ref() {
                FeaturesSpec::Rbf {
                    projection,
                    zscore,
                    components,
                    state_norm,
                    action_norm,
                    limit,
                    ..
                }
                | FeaturesSpec::Polynomial {
                    projection,
                    zscore,
                    components,
                    state_norm,
                    action_norm,
                    limit,
                    ..
                } => (
                    projection,
                    zscore,
                    components,
                    state_norm,
                    action_norm,
                    limit,
                ),
            };
        let projection = match projection {
            ProjectionKind::Pca => Projection::pca(states, *components, *zscore)?,
            ProjectionKind::Identity if *zscore => {
                let p = Projection::pca(states, 0, true)?;
                Projection::identity(p.mean, p.scale)
            }
            ProjectionKind::Identity => Projection::identity(vec![0.0; n], vec![1.0; n]),
        };
        let state_norm = expand(state_norm, coords);
        let action_norm = match action_norm {
            Some(a) => expand(a, actions.len()),
            None => actions
                .iter()
                .map(|a| (a.max.get_ref() - a.min.get_ref()) / 2.0)
                .collect(),
        };
        Ok(match self.features.get_ref() {
            FeaturesSpec::Rbf {
                state_centres,
                action_centres,
                sigma,
                kernel,
                ..
            } => FeatureSpec::Rbf {
                projection,
                state_centres: centres_of(state_centres, coords, |_| (-1.0, 1.0)),
                action_centres: centres_of(action_centres, actions.len(), |j| {
                    let a = &actions[j];
                    (
                        a.min.get_ref() / action_norm[j],
                        a.max.get_ref() / action_norm[j],
                    )
                }),
                state_norm,
                action_norm,
                sigma: *sigma,
                kernel: kernel_of(*kernel),
                limit: *limit,
            },
            FeaturesSpec::Polynomial { terms, degree, .. } => FeatureSpec::Poly {
                projection,
                state_norm,
                action_norm,
                terms: match (terms, degree) {
                    (Some(t), _) => t.clone(),
                    (None, Some(d)) => monomials(coords + actions.len(), *d),
                    (None, None) => bail!("[features]: expected `terms` or `degree`"),
                },
                limit: *limit,
            },
        })
    }
}

fn kernel_of(k: SpecKernel) -> Kernel {
    match k {
        SpecKernel::Thesis => Kernel::Thesis,
        SpecKernel::Gaussian => Kernel::Gaussian,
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

fn expand(p: &PerAxis, n: usize) -> Vec<f64> {
    match p {
        PerAxis::All(x) => vec![*x; n],
        PerAxis::Each(xs) => xs.clone(),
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
                if let Some(x) = xs.iter().find(|x| !(x.is_finite() && x.abs() <= 64.0)) {
                    return Err(format!(
                        "{field}[{i}]: expected positions within ±64, found {x}"
                    ));
                }
            }
        }
    }
    Ok(())
}

/// Equally spaced positions from `lo` to `hi` (both included); the middle for one.
fn spread(n: usize, lo: f64, hi: f64) -> Vec<f64> {
    if n == 1 {
        return vec![(lo + hi) / 2.0];
    }
    (0..n)
        .map(|i| lo + (hi - lo) * i as f64 / (n - 1) as f64)
        .collect()
}

fn centres_of(c: &Centres, n: usize, range: impl Fn(usize) -> (f64, f64)) -> Vec<Vec<f64>> {
    (0..n)
        .map(|j| {
            let (lo, hi) = range(j);
            let count = |k: usize| {
                if (lo, hi) == (-1.0, 1.0) {
                    grid(k)
                } else {
                    spread(k, lo, hi)
                }
            };
            match c {
                Centres::All(k) => count(*k),
                Centres::Each(axes) => match &axes[j] {
                    CentreAxis::Count(k) => count(*k),
                    CentreAxis::At(xs) => xs.clone(),
                },
            }
        })
        .collect()
}

/// Every monomial of `axes` variables with total degree ≤ `degree`, in graded order.
pub fn monomials(axes: usize, degree: u8) -> Vec<Vec<u8>> {
    let mut out = Vec::new();
    for total in 0..=degree {
        let mut e = vec![0u8; axes];
        fill(&mut e, 0, total, &mut out);
    }
    out
}

fn fill(e: &mut Vec<u8>, i: usize, left: u8, out: &mut Vec<Vec<u8>>) {
    if i + 1 >= e.len() {
        if let Some(last) = e.last_mut() {
            *last = left;
            out.push(e.clone());
        } else if left == 0 {
            out.push(Vec::new());
        }
        return;
    }
    for k in (0..=left).rev() {
        e[i] = k;
        fill(e, i + 1, left - k, out);
    }
    e[i] = 0;
}

// ---------------------------------------------------------------------------------------
// The CSV of transitions.

/// One field of a CSV line: its text and 1-based column (in characters).
struct Field {
    text: String,
    column: usize,
}

/// Split one CSV line at commas; double-quoted fields may hold commas and `""`.
fn split_line(line: &str) -> std::result::Result<Vec<Field>, (usize, String)> {
    let mut out = Vec::new();
    let chars: Vec<char> = line.chars().collect();
    let mut i = 0;
    loop {
        let start = i;
        let mut text = String::new();
        // Leading blanks, then maybe a quoted field.
        let mut j = i;
        while j < chars.len() && (chars[j] == ' ' || chars[j] == '\t') {
            j += 1;
        }
        if j < chars.len() && chars[j] == '"' {
            j += 1;
            loop {
                match chars.get(j) {
                    None => {
                        return Err((
                            start + 1,
                            "expected a closing double quote before the end of the line".into(),
                        ))
                    }
                    Some('"') if chars.get(j + 1) == Some(&'"') => {
                        text.push('"');
                        j += 2;
                    }
                    Some('"') => {
                        j += 1;
                        break;
                    }
                    Some(c) => {
                        text.push(*c);
                        j += 1;
                    }
                }
            }
            while j < chars.len() && (chars[j] == ' ' || chars[j] == '\t') {
                j += 1;
            }
            if j < chars.len() && chars[j] != ',' {
                return Err((
                    j + 1,
                    format!(
                        "expected a comma after the quoted field, found {:?}",
                        chars[j]
                    ),
                ));
            }
            i = j;
        } else {
            while i < chars.len() && chars[i] != ',' {
                text.push(chars[i]);
                i += 1;
            }
            text = text.trim().to_string();
        }
        out.push(Field {
            text,
            column: start + 1,
        });
        if i >= chars.len() {
            return Ok(out);
        }
        i += 1; // the comma
    }
}

/// Where each value of a transition comes from in the CSV.
struct Layout {
    state: Vec<usize>,
    action: Vec<usize>,
    reward: usize,
    next: Vec<usize>,
    terminal: usize,
}

/// How the logged actions of one dimension met the code grid.
#[derive(Clone, Debug, PartialEq)]
pub struct SnapReport {
    /// Action name.
    pub name: String,
    /// Logged values more than [`ON_GRID`] code steps from a grid point.
    pub off_grid: usize,
    /// Largest distance to the nearest code, in code steps (≤ 0.5 inside the range).
    pub max_steps: f64,
    /// The same in the action's units.
    pub max_distance: f64,
    /// `file:line:column` of the farthest value.
    pub worst_at: Option<String>,
}

/// What reading and training did.
#[derive(Clone, Debug, PartialEq)]
pub struct Report {
    /// Transitions read.
    pub transitions: usize,
    /// Of which terminal.
    pub terminal: usize,
    /// Episodes (runs of transitions where each state is the previous next state).
    pub episodes: usize,
    /// CSV columns the spec does not use.
    pub ignored_columns: Vec<String>,
    /// Snapping, per action dimension.
    pub snapped: Vec<SnapReport>,
}

impl fmt::Display for Report {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "read {} transitions ({} terminal, {} episodes)",
            self.transitions, self.terminal, self.episodes
        )?;
        if !self.ignored_columns.is_empty() {
            write!(f, "; ignored columns: {}", self.ignored_columns.join(", "))?;
        }
        for s in &self.snapped {
            if s.off_grid == 0 {
                write!(
                    f,
                    "\naction {:?}: every logged value is on the code grid",
                    s.name
                )?;
            } else {
                write!(
                    f,
                    "\naction {:?}: {} of {} logged values were off the code grid and were snapped to the nearest code (largest distance {:.3} code steps = {:.3e}{})",
                    s.name,
                    s.off_grid,
                    self.transitions,
                    s.max_steps,
                    s.max_distance,
                    s.worst_at.as_ref().map(|w| format!(", at {w}")).unwrap_or_default()
                )?;
            }
        }
        Ok(())
    }
}

fn column_of(
    header: &[Field],
    name: &str,
    what: &str,
    path: &Path,
) -> std::result::Result<usize, String> {
    header.iter().position(|f| f.text == name).ok_or_else(|| {
        let found: Vec<&str> = header.iter().map(|f| f.text.as_str()).collect();
        format!(
            "{}:1:1: expected a column {name:?} ({what}) in the header, found: {}",
            path.display(),
            found.join(", ")
        )
    })
}

fn parse_number(f: &Field, name: &str) -> std::result::Result<f64, String> {
    if f.text.is_empty() {
        return Err(format!(
            "column {name:?}: expected a number, the value is missing"
        ));
    }
    let x: f64 = f
        .text
        .parse()
        .map_err(|_| format!("column {name:?}: expected a number, found {:?}", f.text))?;
    if x.is_nan() {
        return Err(format!("column {name:?}: expected a number, found NaN"));
    }
    if x.is_infinite() {
        return Err(format!(
            "column {name:?}: expected a finite number, found {:?}",
            f.text
        ));
    }
    Ok(x)
}

fn parse_flag(f: &Field, name: &str) -> std::result::Result<bool, String> {
    match f.text.to_ascii_lowercase().as_str() {
        "1" | "true" => Ok(true),
        "0" | "false" => Ok(false),
        "" => Err(format!(
            "column {name:?}: expected a terminal flag (0, 1, true or false), the value is missing"
        )),
        other => Err(format!(
            "column {name:?}: expected a terminal flag (0, 1, true or false), found {other:?}"
        )),
    }
}

/// Problems found while reading, listed together.
struct Problems {
    list: Vec<String>,
    total: usize,
}

impl Problems {
    fn push(&mut self, p: String) {
        self.total += 1;
        if self.list.len() < MAX_LISTED {
            self.list.push(p);
        }
    }
    fn into_result(self) -> Result<()> {
        if self.total == 0 {
            return Ok(());
        }
        let mut msg = self.list.join("\n");
        if self.total > self.list.len() {
            msg.push_str(&format!(
                "\n… and {} more problems",
                self.total - self.list.len()
            ));
        }
        Err(anyhow!(msg))
    }
}

/// Read the transitions of a CSV `text` (named `path` in errors) as `spec` describes them.
pub fn read_transitions(
    text: &str,
    path: &Path,
    spec: &PlantSpec,
) -> Result<(Vec<Transition>, Report)> {
    // A byte-order mark (spreadsheets write one) is not part of the first column's name.
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut lines = text.split('\n').enumerate().map(|(i, l)| {
        let l = l.strip_suffix('\r').unwrap_or(l);
        (i + 1, l)
    });
    let at = |line: usize, col: usize, msg: &str| format!("{}:{line}:{col}: {msg}", path.display());
    // The header is the first line that is not blank or a comment.
    let (header_line, header) = loop {
        match lines.next() {
            None => bail!(
                "{}:1:1: expected a header row naming the columns, the file is empty",
                path.display()
            ),
            Some((_, l)) if l.trim().is_empty() || l.trim_start().starts_with('#') => continue,
            Some((n, l)) => break (n, split_line(l).map_err(|(c, m)| anyhow!(at(n, c, &m)))?),
        }
    };
    let fix_line = |e: String| {
        // column_of reports line 1; the header may be further down.
        e.replacen(":1:1:", &format!(":{header_line}:1:"), 1)
    };
    for (i, f) in header.iter().enumerate() {
        if f.text.is_empty() {
            bail!(at(
                header_line,
                f.column,
                "expected a column name, found an empty one"
            ));
        }
        if header[..i].iter().any(|g| g.text == f.text) {
            bail!(at(
                header_line,
                f.column,
                &format!("column {:?} appears twice in the header", f.text)
            ));
        }
    }
    let states = spec.state.get_ref();
    let actions = spec.action.get_ref();
    let col = |name: &str, what: String| {
        column_of(&header, name, &what, path).map_err(|e| anyhow!(fix_line(e)))
    };
    let layout = Layout {
        state: states
            .iter()
            .map(|s| col(&s.column, format!("state variable {:?}", s.name)))
            .collect::<Result<_>>()?,
        action: actions
            .iter()
            .map(|a| col(&a.column, format!("action {:?}", a.name)))
            .collect::<Result<_>>()?,
        reward: col(&spec.columns.reward, "the reward".into())?,
        next: states
            .iter()
            .map(|s| col(&s.next_column(), format!("next state of {:?}", s.name)))
            .collect::<Result<_>>()?,
        terminal: col(&spec.columns.terminal, "the terminal flag".into())?,
    };
    let used: Vec<usize> = layout
        .state
        .iter()
        .chain(&layout.action)
        .chain(&layout.next)
        .copied()
        .chain([layout.reward, layout.terminal])
        .collect();
    let ignored_columns = header
        .iter()
        .enumerate()
        .filter(|(i, _)| !used.contains(i))
        .map(|(_, f)| f.text.clone())
        .collect();
    let vars = spec.action_variables();
    let mut snapped: Vec<SnapReport> = actions
        .iter()
        .map(|a| SnapReport {
            name: a.name.clone(),
            off_grid: 0,
            max_steps: 0.0,
            max_distance: 0.0,
            worst_at: None,
        })
        .collect();
    let mut problems = Problems {
        list: Vec::new(),
        total: 0,
    };
    let mut data = Vec::new();
    for (n, line) in lines {
        if line.trim().is_empty() || line.trim_start().starts_with('#') {
            continue;
        }
        let fields = match split_line(line) {
            Ok(f) => f,
            Err((c, m)) => {
                problems.push(at(n, c, &m));
                continue;
            }
        };
        if fields.len() != header.len() {
            let c = if fields.len() > header.len() {
                fields[header.len()].column
            } else {
                line.chars().count() + 1
            };
            problems.push(at(
                n,
                c,
                &format!(
                    "expected {} fields (as in the header), found {}",
                    header.len(),
                    fields.len()
                ),
            ));
            continue;
        }
        let mut ok = true;
        let mut num = |i: usize| match parse_number(&fields[i], &header[i].text) {
            Ok(x) => x,
            Err(m) => {
                problems.push(at(n, fields[i].column, &m));
                ok = false;
                f64::NAN
            }
        };
        let state: Vec<f64> = layout.state.iter().map(|&i| num(i)).collect();
        let values: Vec<f64> = layout.action.iter().map(|&i| num(i)).collect();
        let reward = num(layout.reward);
        let next: Vec<f64> = layout.next.iter().map(|&i| num(i)).collect();
        let terminal = match parse_flag(&fields[layout.terminal], &header[layout.terminal].text) {
            Ok(t) => t,
            Err(m) => {
                problems.push(at(n, fields[layout.terminal].column, &m));
                ok = false;
                false
            }
        };
        let mut codes = Vec::with_capacity(vars.len());
        for ((j, v), &x) in vars.iter().enumerate().zip(&values) {
            if x.is_nan() {
                continue; // already reported
            }
            let max_code = ((1u32 << v.bits) - 1) as f64;
            let step = (v.max - v.min) / max_code;
            let k = ((x - v.min) / step).round();
            if k < 0.0 || k > max_code {
                let f = &fields[layout.action[j]];
                problems.push(at(
                    n,
                    f.column,
                    &format!(
                        "column {:?}: expected an action in [{}, {}] (the spec's range for {:?}), found {x}",
                        header[layout.action[j]].text, v.min, v.max, v.name
                    ),
                ));
                ok = false;
                continue;
            }
            let code = k as u16;
            let d = (x - code_value(v, code)).abs();
            let steps = d / step;
            let s = &mut snapped[j];
            if steps > ON_GRID {
                s.off_grid += 1;
            }
            if steps > s.max_steps {
                s.max_steps = steps;
                s.max_distance = d;
                s.worst_at = Some(
                    at(n, fields[layout.action[j]].column, "")
                        .trim_end_matches(": ")
                        .to_string(),
                );
            }
            codes.push(code);
        }
        if ok {
            data.push(Transition {
                state,
                codes,
                reward,
                next,
                terminal,
            });
        }
    }
    problems.into_result()?;
    if data.is_empty() {
        bail!(
            "{}:{}:1: expected transitions after the header, found none",
            path.display(),
            header_line + 1
        );
    }
    let episodes = data
        .iter()
        .enumerate()
        .filter(|(i, t)| {
            *i == 0 || {
                let prev = &data[i - 1];
                prev.terminal || prev.next != t.state
            }
        })
        .count();
    let report = Report {
        transitions: data.len(),
        terminal: data.iter().filter(|t| t.terminal).count(),
        episodes,
        ignored_columns,
        snapped,
    };
    Ok((data, report))
}

// ---------------------------------------------------------------------------------------
// Training and sampling.

/// Read `spec` and the transitions in `data`, and learn a model with [`train::fit`].
///
/// Nothing is written: the caller saves the model (atomically) if it wants it.
pub fn train_from_files(
    data: &Path,
    spec: &Path,
    progress: impl FnMut(usize),
) -> Result<(Model, Report)> {
    let plant = PlantSpec::load(spec)?;
    let text = std::fs::read(data)
        .with_context(|| format!("cannot read transitions {}", data.display()))?;
    let text = String::from_utf8(text).map_err(|e| {
        let good = e.utf8_error().valid_up_to();
        let s = String::from_utf8_lossy(&e.as_bytes()[..good]).into_owned();
        located(data, &s, good, "expected UTF-8 text, found an invalid byte")
    })?;
    let (transitions, report) = read_transitions(&text, data, &plant)?;
    let model = train_spec(&plant, &transitions, data, spec, progress)?;
    Ok((model, report))
}

/// Learn a model for `spec` from `transitions` (the files are named in the provenance).
pub fn train_spec(
    spec: &PlantSpec,
    transitions: &[Transition],
    data_path: &Path,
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
            .unwrap_or_else(|| format!("logged data {}", data_path.display())),
        episodes: 0,
        seed: 0,
        transitions: transitions.len(),
        samples: 0,
        iterations: 0,
        converged: false,
        options: vec![
            format!("data={}", data_path.display()),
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
        *spec.gamma.get_ref(),
        features,
        provenance,
    );
    let (mut model, learned, samples) = train::fit(sk, transitions, &cfg, progress)
        .with_context(|| format!("{}: cannot learn", spec_path.display()))?;
    train::record_outcome(&mut model, transitions, &learned, samples);
    Ok(model)
}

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

/// The spec of a built-in plant in the TOML format, with the thesis's feature map (the one
/// `bas-train train --domain` fits), fitted to nothing: a starting point for your own.
///
/// `states` are the training states, used only to read the shape of the thesis's map.
pub fn spec_for_domain(domain: Domain, states: &[Transition]) -> Result<String> {
    let plant = domain.plant();
    let cfg = TrainConfig::thesis(domain, Method::BasLspi);
    let features = train::thesis_features(domain, states, &cfg)?;
    let mut t = String::new();
    t.push_str(&format!(
        "# Plant spec for `bas-train train --data {name}.csv --spec {name}.toml`: written by\n\
         # `bas-train sample --domain {name}`. It describes the columns of the CSV and the\n\
         # controller to learn; the feature map is the thesis's for this plant.\n\n",
        name = plant.name()
    ));
    t.push_str(&format!("name = {}\n", toml_str(plant.name())));
    t.push_str(&format!("gamma = {:?}\n", plant.gamma()));
    t.push_str("method = \"bas-lspi\"        # bas-lspi | bas-fqi\n");
    t.push_str(&format!(
        "formulation = \"{}\"          # v | q\n\n",
        match cfg.formulation {
            Formulation::V => "v",
            Formulation::Q => "q",
        }
    ));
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
            "[[action]]\nname = {}\ncolumn = {}\nmin = {:?}\nmax = {:?}\nbits = {}\n\n",
            toml_str(&v.name),
            toml_str(&column_name(&v.name)),
            v.min,
            v.max,
            v.bits
        ));
    }
    t.push_str("[features]\n");
    match &features {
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
pub fn transitions_csv(domain: Domain, data: &[Transition]) -> String {
    let plant = domain.plant();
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

/// Log `episodes` random-policy episodes of a built-in plant (as `bas-train train --domain`
/// collects them, same seed, same transitions) to a CSV at `out`, and write the matching
/// spec to `spec_out` (default: `out` with the extension `.toml`). Both files are written
/// whole or not at all; an existing file is replaced.
pub fn sample_to_csv(
    domain: Domain,
    episodes: usize,
    seed: u64,
    out: &Path,
    spec_out: Option<&Path>,
) -> Result<SampleReport> {
    if episodes == 0 {
        bail!("--episodes must be at least 1");
    }
    let spec_path = spec_out
        .map(Path::to_path_buf)
        .unwrap_or_else(|| default_spec_path(out));
    if spec_path == out {
        bail!(
            "the spec and the CSV would both be {}: give --spec-out another name",
            out.display()
        );
    }
    let plant = domain.plant();
    let data = collect_random(plant.as_ref(), episodes, seed);
    let spec = spec_for_domain(domain, &data)?;
    let csv = transitions_csv(domain, &data);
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

    fn pendulum_spec() -> String {
        let data = collect_random(Domain::Pendulum.plant().as_ref(), 5, 1);
        spec_for_domain(Domain::Pendulum, &data).unwrap()
    }

    fn err(text: &str) -> String {
        format!(
            "{:#}",
            PlantSpec::parse(text, Path::new("p.toml")).unwrap_err()
        )
    }

    #[test]
    fn generated_specs_parse() {
        for d in [Domain::Pendulum, Domain::Bicycle, Domain::DoubleIntegrator] {
            let data = collect_random(d.plant().as_ref(), 20, 1);
            let text = spec_for_domain(d, &data).unwrap();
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

    #[test]
    fn spec_errors_have_locations() {
        let good = pendulum_spec();
        let e = err(&good.replace("bits = 8", "bits = 17"));
        assert!(
            e.starts_with("p.toml:") && e.contains("bits: expected 1 to 16"),
            "{e}"
        );
        let line = good.lines().position(|l| l.starts_with("bits")).unwrap() + 1;
        assert!(e.starts_with(&format!("p.toml:{line}:8:")), "{e}");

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

    fn read(csv: &str) -> Result<(Vec<Transition>, Report)> {
        let spec = PlantSpec::parse(&pendulum_spec(), Path::new("p.toml")).unwrap();
        read_transitions(csv, Path::new("d.csv"), &spec)
    }

    const HEADER: &str = "theta,theta_dot,force,reward,next_theta,next_theta_dot,terminal";

    #[test]
    fn csv_errors_have_locations() {
        let e = format!(
            "{:#}",
            read(&format!(
                "{HEADER}\n0.1,0.2,50,1,0.1,0.2,0\n0.1,x,50,1,0.1,0.2,0\n"
            ))
            .unwrap_err()
        );
        assert_eq!(
            e,
            "d.csv:3:5: column \"theta_dot\": expected a number, found \"x\""
        );
        let e = format!(
            "{:#}",
            read(&format!("{HEADER}\n0.1,,50,1,0.1,0.2,0\n")).unwrap_err()
        );
        assert_eq!(
            e,
            "d.csv:2:5: column \"theta_dot\": expected a number, the value is missing"
        );
        let e = format!(
            "{:#}",
            read(&format!("{HEADER}\n0.1,NaN,50,1,0.1,0.2,0\n")).unwrap_err()
        );
        assert_eq!(
            e,
            "d.csv:2:5: column \"theta_dot\": expected a number, found NaN"
        );
        let e = format!(
            "{:#}",
            read(&format!("{HEADER}\n0.1,0.2,50,1,0.1,0.2\n")).unwrap_err()
        );
        assert_eq!(
            e,
            "d.csv:2:21: expected 7 fields (as in the header), found 6"
        );
        let e = format!(
            "{:#}",
            read(&format!("{HEADER}\n0.1,0.2,50,1,0.1,0.2,maybe\n")).unwrap_err()
        );
        assert!(
            e.starts_with("d.csv:2:22: column \"terminal\": expected a terminal flag"),
            "{e}"
        );
        let e = format!(
            "{:#}",
            read(&format!("{HEADER}\n0.1,0.2,60,1,0.1,0.2,0\n")).unwrap_err()
        );
        assert!(
            e.starts_with("d.csv:2:9: column \"force\": expected an action in [-50, 50]"),
            "{e}"
        );
        let e = format!("{:#}", read("theta,force\n1,2\n").unwrap_err());
        assert!(e.starts_with("d.csv:1:1: expected a column \"theta_dot\" (state variable \"theta_dot [rad/s]\") in the header, found: theta, force"), "{e}");
        let e = format!("{:#}", read(&format!("{HEADER}\n")).unwrap_err());
        assert_eq!(
            e,
            "d.csv:2:1: expected transitions after the header, found none"
        );
        let e = format!("{:#}", read("").unwrap_err());
        assert!(e.starts_with("d.csv:1:1: expected a header row"), "{e}");
        // Every bad line is listed, up to ten, then counted.
        let bad: String = (0..15).map(|_| "0.1,0.2,50,1,0.1,inf,0\n").collect();
        let e = format!("{:#}", read(&format!("{HEADER}\n{bad}")).unwrap_err());
        assert!(e.contains("d.csv:11:") && !e.contains("d.csv:12:"), "{e}");
        assert!(e.ends_with("… and 5 more problems"), "{e}");
        assert!(e.contains("expected a finite number, found \"inf\""), "{e}");
    }

    #[test]
    fn off_grid_actions_are_snapped_and_counted() {
        let csv = format!(
            "{HEADER},note\n0.1,0.2,50,1,0.1,0.2,0,\"a, b\"\n0.1,0.2,0.1,1,0.1,0.2,1,x\n 0.1 , 0.2 ,-50,1,0.1,0.2,true,y\n"
        );
        let (data, report) = read(&csv).unwrap();
        assert_eq!(data.len(), 3);
        assert_eq!(data[0].codes, vec![255]);
        // 0.1 N is nearest to code 128 (0.196 N): 0.245 code steps away.
        assert_eq!(data[1].codes, vec![128]);
        assert_eq!(data[2].codes, vec![0]);
        assert!(data[2].terminal && data[1].terminal && !data[0].terminal);
        assert_eq!(report.ignored_columns, vec!["note".to_string()]);
        let s = &report.snapped[0];
        assert_eq!(s.off_grid, 1);
        assert!((s.max_steps - 0.245).abs() < 1e-3, "{s:?}");
        assert_eq!(s.worst_at.as_deref(), Some("d.csv:3:9"));
        assert!(report
            .to_string()
            .contains("1 of 3 logged values were off the code grid"));
    }

    #[test]
    fn monomials_up_to_degree() {
        assert_eq!(monomials(2, 1), vec![vec![0, 0], vec![1, 0], vec![0, 1]]);
        assert_eq!(monomials(3, 2).len(), 10);
        assert_eq!(monomials(1, 3), vec![vec![0], vec![1], vec![2], vec![3]]);
    }

    #[test]
    fn csv_round_trips_the_transitions() {
        let d = Domain::Bicycle;
        let data = collect_random(d.plant().as_ref(), 30, 2);
        let spec =
            PlantSpec::parse(&spec_for_domain(d, &data).unwrap(), Path::new("b.toml")).unwrap();
        let csv = transitions_csv(d, &data);
        let (back, report) =
            read_transitions(&format!("\u{feff}{csv}"), Path::new("b.csv"), &spec).unwrap();
        assert_eq!(back, data);
        assert_eq!(report.episodes, 30);
        assert!(report.snapped.iter().all(|s| s.off_grid == 0));
        assert_eq!(report.ignored_columns, vec!["episode", "step"]);
    }
}
