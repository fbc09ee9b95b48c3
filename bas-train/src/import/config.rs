//! From a spec to what training needs: the action variables, the training configuration
//! and the feature map fitted to the training states.
use anyhow::{bail, Result};
use bas_embedded::Kernel;

use super::monomials::monomials;
use super::spec::SpecFormulation;
use super::spec::{CentreAxis, Centres, FeaturesSpec, PerAxis, PlantSpec, ProjectionKind};
use crate::learn::{LearnOptions, Ridge};
use crate::model::{grid, FeatureSpec, Model, Projection, Provenance};
use crate::plant::{ActionVariable, Domain};
use crate::train::{Formulation, TrainConfig};

impl PlantSpec {
    /// The action variables of the model.
    pub fn action_variables(&self) -> Vec<ActionVariable> {
        self.action.get_ref().iter().map(|a| a.variable()).collect()
    }

    /// The model this spec trains, its weights still to be learned: the spec's state names,
    /// action variables, schedule and discount around `features`.
    pub fn skeleton(&self, features: FeatureSpec, provenance: Provenance) -> Model {
        crate::train::skeleton(
            self.state
                .get_ref()
                .iter()
                .map(|s| s.name.clone())
                .collect(),
            self.action_variables(),
            self.schedule,
            *self.gamma.get_ref(),
            features,
            provenance,
        )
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
            FeaturesSpec::Rbf { kernel, zscore, .. } => (kernel.kernel(), *zscore),
            FeaturesSpec::Polynomial { zscore, .. } => (Kernel::Thesis, *zscore),
        };
        cfg.kernel = kernel;
        cfg.zscore = zscore;
        let l = &self.learn;
        if l.epsilon.is_some() || l.max_iterations.is_some() || l.ridge.is_some() {
            let base = method.learn_options(crate::plant::comparisons(&self.action_variables()));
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

    /// Each action's n_u: the spec's `action_norm`, or half the action's range.
    pub(super) fn action_norms(&self) -> Vec<f64> {
        let vars = self.action_variables();
        match self.features.get_ref().coordinates().action_norm {
            Some(a) => expand(a, vars.len()),
            None => vars.iter().map(|a| (a.max - a.min) / 2.0).collect(),
        }
    }

    /// An RBF map's state centres per coordinate, in normalised units (a count is a grid on
    /// [−1, 1]); none for a polynomial map.
    pub(super) fn state_centres(&self) -> Vec<Vec<f64>> {
        match self.features.get_ref() {
            FeaturesSpec::Rbf { state_centres, .. } => {
                centres_of(state_centres, self.coordinates(), |_| (-1.0, 1.0))
            }
            FeaturesSpec::Polynomial { .. } => Vec::new(),
        }
    }

    /// An RBF map's action centres per action, in normalised units (a count is spread over
    /// the action's range); none for a polynomial map.
    pub(super) fn action_centres(&self) -> Vec<Vec<f64>> {
        let vars = self.action_variables();
        let norm = self.action_norms();
        match self.features.get_ref() {
            FeaturesSpec::Rbf { action_centres, .. } => {
                centres_of(action_centres, vars.len(), |j| {
                    (vars[j].min / norm[j], vars[j].max / norm[j])
                })
            }
            FeaturesSpec::Polynomial { .. } => Vec::new(),
        }
    }

    /// The feature map fitted to the training states.
    pub fn feature_spec(&self, states: &[Vec<f64>]) -> Result<FeatureSpec> {
        let n = self.state.get_ref().len();
        let coords = self.coordinates();
        let actions = self.action.get_ref();
        let c = self.features.get_ref().coordinates();
        let limit = c.limit;
        let projection = match c.projection {
            ProjectionKind::Pca => Projection::pca(states, *c.components, *c.zscore)?,
            ProjectionKind::Identity if *c.zscore => {
                let p = Projection::pca(states, 0, true)?;
                Projection::identity(p.mean, p.scale)
            }
            ProjectionKind::Identity => Projection::identity(vec![0.0; n], vec![1.0; n]),
        };
        let state_norm = expand(c.state_norm, coords);
        let action_norm = self.action_norms();
        Ok(match self.features.get_ref() {
            FeaturesSpec::Rbf { sigma, kernel, .. } => FeatureSpec::Rbf {
                projection,
                state_centres: self.state_centres(),
                action_centres: self.action_centres(),
                state_norm,
                action_norm,
                sigma: *sigma,
                kernel: kernel.kernel(),
                limit,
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
                limit,
            },
        })
    }
}

fn expand(p: &PerAxis, n: usize) -> Vec<f64> {
    match p {
        PerAxis::All(x) => vec![*x; n],
        PerAxis::Each(xs) => xs.clone(),
    }
}

/// Equally spaced positions from `lo` to `hi` (both included); the middle for one.
pub(super) fn spread(n: usize, lo: f64, hi: f64) -> Vec<f64> {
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
