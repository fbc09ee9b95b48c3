//! The plant spec as written in the TOML file: the types serde reads it into.
//!
//! Serde checks the shape (types, names, unknown and missing fields); [`PlantSpec::parse`]
//! then checks the values (see `check`).
use std::fmt;

use bas_embedded::action::Schedule;
use serde::de::{self, Deserializer, SeqAccess, Visitor};
use serde::Deserialize;
use toml::Spanned;

use crate::train::Method;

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
    pub(super) fn method(self) -> Method {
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

impl SpecKernel {
    /// The kernel it names.
    pub fn kernel(self) -> bas_embedded::Kernel {
        match self {
            SpecKernel::Thesis => bas_embedded::Kernel::Thesis,
            SpecKernel::Gaussian => bas_embedded::Kernel::Gaussian,
        }
    }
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

/// Which logs' states the map's projection and z-scores are fitted to.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FitStates {
    /// Every file of `--data`.
    #[default]
    All,
    /// The first file of `--data` only: later logs, an exploring controller's near its
    /// operating point, leave the map where the first (random) log put it.
    FirstFile,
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

// `PerAxis`, `CentreAxis` and `Centres` have hand-written visitors, not `#[serde(untagged)]`
// enums (nor such enums behind `try_from`): an untagged enum reports any mistake inside it
// as one fixed message ("data did not match any variant …" or its `expecting` text), so a
// spec would lose "expected a number of centres from 1 to 8, found 9" for `[9]` and
// serde's "invalid type: …, expected …" (e.g. for `state_centres = "five"`).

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

/// Every element of a sequence, in order.
fn elements<'de, T: Deserialize<'de>, A: SeqAccess<'de>>(mut seq: A) -> Result<Vec<T>, A::Error> {
    let mut out = Vec::new();
    while let Some(x) = seq.next_element::<T>()? {
        out.push(x);
    }
    Ok(out)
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
            fn visit_seq<A: SeqAccess<'de>>(self, seq: A) -> Result<PerAxis, A::Error> {
                elements(seq).map(PerAxis::Each)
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
            fn visit_seq<A: SeqAccess<'de>>(self, seq: A) -> Result<CentreAxis, A::Error> {
                elements(seq).map(CentreAxis::At)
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
            fn visit_seq<A: SeqAccess<'de>>(self, seq: A) -> Result<Centres, A::Error> {
                elements(seq).map(Centres::Each)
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

/// One action dimension of the spec: `min`, `max` and `levels` (with an optional named
/// `spacing`), or the listed `values`.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActionSpec {
    /// Name with unit.
    pub name: String,
    /// CSV column.
    pub column: String,
    /// Value of code 0.
    #[serde(default)]
    pub min: Option<Spanned<f64>>,
    /// Value of the largest code.
    #[serde(default)]
    pub max: Option<Spanned<f64>>,
    /// Number of values, 2 to 65,536 (codes 0 … levels − 1).
    #[serde(default)]
    pub levels: Option<Spanned<u32>>,
    /// The older spelling: 2^bits levels, bits 1 to 16.
    #[serde(default)]
    pub bits: Option<Spanned<u8>>,
    /// How the levels lie between `min` and `max`: `even` (the default), `cubic`,
    /// `logarithmic`.
    #[serde(default)]
    pub spacing: Option<Spanned<String>>,
    /// The values themselves, strictly increasing (instead of min, max and levels).
    #[serde(default)]
    pub values: Option<Spanned<Vec<Spanned<f64>>>>,
}

impl ActionSpec {
    /// The action variable the spec describes (what its check accepted: a checked spec
    /// gives a valid one).
    pub fn variable(&self) -> crate::plant::ActionVariable {
        use crate::plant::ActionVariable;
        if let Some(values) = &self.values {
            let v: Vec<f64> = values.get_ref().iter().map(|x| *x.get_ref()).collect();
            if let Ok(var) = ActionVariable::listed(&self.name, v) {
                return var;
            }
        }
        let levels = self.levels.as_ref().map(|l| *l.get_ref());
        let levels =
            crate::plant::levels_of(levels, self.bits.as_ref().map(|b| *b.get_ref())).unwrap_or(0);
        let get = |x: &Option<Spanned<f64>>| x.as_ref().map_or(f64::NAN, |x| *x.get_ref());
        ActionVariable {
            spacing: self.spacing().unwrap_or_default(),
            ..ActionVariable::new(&self.name, get(&self.min), get(&self.max), levels)
        }
    }

    /// The named spacing (`Even` when none is given).
    pub fn spacing(&self) -> Result<bas_embedded::action::Spacing, &'static str> {
        self.spacing
            .as_ref()
            .map_or(Ok(bas_embedded::action::Spacing::Even), |s| {
                s.get_ref().parse()
            })
    }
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
        /// Saturation of the normalised state coordinates (default 8, or nearer where the
        /// kernel's width puts 8 units beyond the firmware's ±64 kernel units:
        /// [`crate::model::FeatureSpec::rbf_limit`]).
        #[serde(default)]
        limit: Option<f64>,
        /// The logs the projection and z-scores are fitted to (default all).
        #[serde(default)]
        fit: FitStates,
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
        /// The logs the projection and z-scores are fitted to (default all).
        #[serde(default)]
        fit: FitStates,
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
    /// Action dimensions, in code order.
    pub action: Spanned<Vec<ActionSpec>>,
    /// The order of the search's comparisons over several action dimensions:
    /// `"sequential"` (default) or `"interleaved"`.
    #[serde(default)]
    pub schedule: Schedule,
    /// The feature map.
    pub features: Spanned<FeaturesSpec>,
    /// Learner settings.
    #[serde(default)]
    pub learn: LearnSpec,
    /// The plant is symmetric under x ↦ −x (state, action and next state negated give an
    /// equally likely transition with the same reward): learn each transition's mirror image
    /// too. Needs an action grid symmetric about 0.
    #[serde(default)]
    pub mirror: Option<Spanned<bool>>,
}

/// The fields both feature families have: how the state becomes coordinates.
pub struct Coordinates<'a> {
    /// State → coordinates.
    pub projection: &'a ProjectionKind,
    /// Standardise each state variable first.
    pub zscore: &'a bool,
    /// Principal components kept (PCA only).
    pub components: &'a usize,
    /// Divisor of each state coordinate.
    pub state_norm: &'a PerAxis,
    /// Divisor of each action.
    pub action_norm: &'a Option<PerAxis>,
    /// Saturation of the normalised state coordinates (an RBF map's default resolved).
    pub limit: f64,
    /// The logs the projection and z-scores are fitted to.
    pub fit: &'a FitStates,
}

impl FeaturesSpec {
    /// The fields both families have.
    pub fn coordinates(&self) -> Coordinates<'_> {
        match self {
            FeaturesSpec::Rbf {
                projection,
                zscore,
                components,
                state_norm,
                action_norm,
                limit,
                fit,
                sigma,
                kernel,
                ..
            } => Coordinates {
                projection,
                zscore,
                components,
                state_norm,
                action_norm,
                limit: limit.unwrap_or_else(|| {
                    crate::model::FeatureSpec::rbf_limit(*sigma, kernel.kernel())
                }),
                fit,
            },
            FeaturesSpec::Polynomial {
                projection,
                zscore,
                components,
                state_norm,
                action_norm,
                limit,
                fit,
                ..
            } => Coordinates {
                projection,
                zscore,
                components,
                state_norm,
                action_norm,
                limit: *limit,
                fit,
            },
        }
    }
}

impl PlantSpec {
    /// Whether each transition is learned with its mirror image too (`mirror = true`).
    pub fn mirrors(&self) -> bool {
        self.mirror.as_ref().is_some_and(|m| *m.get_ref())
    }

    /// Number of state coordinates the feature map has.
    pub fn coordinates(&self) -> usize {
        let c = self.features.get_ref().coordinates();
        match c.projection {
            ProjectionKind::Pca => *c.components,
            ProjectionKind::Identity => self.state.get_ref().len(),
        }
    }
}
