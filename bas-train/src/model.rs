//! The host model file: a self-describing f64 policy with its provenance (JSON).
//!
//! It keeps the thesis-level description (PCA, n_pc, n_u, σ, centres, kernel, γ) and the
//! weights; [`Model::compile`] turns it into the computational form that bas-embedded runs
//! (`Policy<F64>`), which `export` quantises into the blob.
use std::path::Path;

use anyhow::{bail, Context, Result};
use bas_embedded::action::Schedule;
use bas_embedded::features::{Features, MAX_AXES, MAX_CENTRES};
use bas_embedded::policy::{ActionAxis, StateAxis};
use bas_embedded::Kernel;
use bas_embedded::{ActionSpace, AnyPolicyF64, PolicyParts, Search};
use nalgebra::{DMatrix, SymmetricEigen};
use serde::{Deserialize, Serialize};

use crate::plant::ActionVariable;

/// Format tag of the model file.
pub const MODEL_FORMAT: &str = "bas-model/1";

/// How state readings become feature coordinates.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Projection {
    /// Mean of each state variable over the training states.
    pub mean: Vec<f64>,
    /// Divisor of each state variable (its standard deviation when z-scored, else 1).
    pub scale: Vec<f64>,
    /// Unit principal directions (rows), over the scaled state; the thesis keeps one.
    pub components: Vec<Vec<f64>>,
}

impl Projection {
    /// PCA of the training states, keeping `keep` components. With `zscore`, each variable is
    /// first standardised (PCA of the correlation matrix: the spec's default, without which
    /// neither the pendulum nor the bicycle is learnable through one component).
    /// Each direction's first nonzero entry is made positive.
    pub fn pca(states: &[Vec<f64>], keep: usize, zscore: bool) -> Result<Projection> {
        let n = states.len();
        let dim = states.first().map(Vec::len).unwrap_or(0);
        if n < 2 || dim == 0 {
            bail!("PCA needs at least two states, got {n}");
        }
        let mean: Vec<f64> = (0..dim)
            .map(|k| states.iter().map(|s| s[k]).sum::<f64>() / n as f64)
            .collect();
        let scale: Vec<f64> = (0..dim)
            .map(|k| {
                if zscore {
                    let var = states.iter().map(|s| (s[k] - mean[k]).powi(2)).sum::<f64>()
                        / (n - 1) as f64;
                    if var > 0.0 {
                        var.sqrt()
                    } else {
                        1.0
                    }
                } else {
                    1.0
                }
            })
            .collect();
        let mut cov = DMatrix::<f64>::zeros(dim, dim);
        for s in states {
            for i in 0..dim {
                for j in 0..dim {
                    cov[(i, j)] += (s[i] - mean[i]) / scale[i] * (s[j] - mean[j]) / scale[j];
                }
            }
        }
        cov /= (n - 1) as f64;
        let eig = SymmetricEigen::new(cov);
        let mut order: Vec<usize> = (0..dim).collect();
        order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
        let components = order
            .iter()
            .take(keep.min(dim))
            .map(|&c| {
                let mut v: Vec<f64> = (0..dim).map(|k| eig.eigenvectors[(k, c)]).collect();
                let first = v.iter().copied().find(|x| x.abs() > 1e-12).unwrap_or(1.0);
                if first < 0.0 {
                    v.iter_mut().for_each(|x| *x = -*x);
                }
                v
            })
            .collect();
        Ok(Projection {
            mean,
            scale,
            components,
        })
    }

    /// Identity projection: every state variable standardised by the given mean and scale.
    pub fn identity(mean: Vec<f64>, scale: Vec<f64>) -> Projection {
        let dim = mean.len();
        let components = (0..dim)
            .map(|i| (0..dim).map(|j| if i == j { 1.0 } else { 0.0 }).collect())
            .collect();
        Projection {
            mean,
            scale,
            components,
        }
    }
}

/// The feature map, at the thesis's level of description.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "family", rename_all = "kebab-case")]
pub enum FeatureSpec {
    /// A constant plus an RBF grid over (projected state coordinates, action values).
    Rbf {
        /// State → coordinates.
        projection: Projection,
        /// Divisor of each state coordinate (n_pc).
        state_norm: Vec<f64>,
        /// Divisor of each action variable (n_u).
        action_norm: Vec<f64>,
        /// Centres per state coordinate, in normalised units.
        state_centres: Vec<Vec<f64>>,
        /// Centres per action variable, in normalised units.
        action_centres: Vec<Vec<f64>>,
        /// Width σ.
        sigma: f64,
        /// The kernel.
        kernel: Kernel,
        /// Normalised state coordinates saturate at ± this.
        limit: f64,
    },
    /// Monomials over (projected state coordinates, action values) — the double integrator.
    Poly {
        /// State → coordinates.
        projection: Projection,
        /// Divisor of each state coordinate.
        state_norm: Vec<f64>,
        /// Divisor of each action variable.
        action_norm: Vec<f64>,
        /// Exponent per axis for every term.
        terms: Vec<Vec<u8>>,
        /// Normalised state coordinates saturate at ± this (≤ 1.25 for fixed point).
        limit: f64,
    },
}

/// Where a model came from (`Default`: nothing known, for models made by hand).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Provenance {
    /// Learner, e.g. `"bas-lspi"`.
    pub method: String,
    /// Domain or data source.
    pub source: String,
    /// Training episodes (0 for logged data).
    pub episodes: usize,
    /// Seed of sample collection.
    pub seed: u64,
    /// Original transitions learned from.
    pub transitions: usize,
    /// Samples after the tree transformation.
    pub samples: usize,
    /// Learner iterations run.
    pub iterations: usize,
    /// Whether the learner met its stopping rule before the iteration limit.
    pub converged: bool,
    /// Plant options and other choices, as `name=value`.
    pub options: Vec<String>,
    /// Tool version.
    pub tool: String,
}

/// A trained controller as the host keeps it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Model {
    /// Always [`MODEL_FORMAT`].
    pub format: String,
    /// State variable names with units, in input order.
    pub state_names: Vec<String>,
    /// Action variables in code order.
    pub actions: Vec<ActionVariable>,
    /// The order of the search's comparisons over the action variables (sequential when a
    /// model file does not say).
    #[serde(default)]
    pub schedule: Schedule,
    /// Discount factor the model was learned with.
    pub gamma: f64,
    /// How values steer the search.
    pub search: Search,
    /// The feature map.
    pub features: FeatureSpec,
    /// Weights: blocks of the feature count (two blocks in the Q formulation).
    pub weights: Vec<f64>,
    /// Where it came from.
    pub provenance: Provenance,
    /// A sample of the training states (at most 500), kept to check the export against.
    #[serde(default)]
    pub calibration_states: Vec<Vec<f64>>,
}

/// The largest coordinate of an RBF map in kernel units the firmware takes (a difference of
/// two is then exact in its 32-bit coordinates).
pub const MAX_KERNEL_UNITS: f64 = bas_embedded::num::COORD_MAX;

/// The axis of one action in the blob: its search points, half a code apart from the
/// value of code 0, in units of `norm` times `ks` ([`FeatureSpec::kernel_units`]; 1 for
/// a polynomial map).
pub fn action_axis(a: &ActionVariable, norm: f64, ks: f64) -> ActionAxis<bas_embedded::F64> {
    let half_codes = 2.0 * f64::from(a.max_code());
    ActionAxis {
        origin: a.min / norm * ks,
        step: (a.max - a.min) / half_codes / norm * ks,
    }
}

impl FeatureSpec {
    /// The thesis's pendulum/bicycle map: a constant plus an RBF grid over the first
    /// principal component and the action variables, of width `sigma` (the thesis's 1).
    pub fn thesis_rbf(
        projection: Projection,
        n_pc: f64,
        action_norm: Vec<f64>,
        pc_centres: Vec<f64>,
        action_centres: Vec<Vec<f64>>,
        kernel: Kernel,
        sigma: f64,
    ) -> FeatureSpec {
        FeatureSpec::Rbf {
            state_norm: vec![n_pc; projection.components.len()],
            projection,
            action_norm,
            state_centres: vec![pc_centres],
            action_centres,
            sigma,
            kernel,
            limit: FeatureSpec::rbf_limit(sigma, kernel),
        }
    }

    /// Where an RBF map's readings saturate: 8 units out (the grid spans ±1), or nearer where
    /// the kernel's units would put that beyond the firmware's coordinate range of ±64 (the
    /// thesis kernel's unit is σ²: 8 units of σ = 0.35 are 65 of them).
    pub fn rbf_limit(sigma: f64, kernel: Kernel) -> f64 {
        match kernel {
            Kernel::Thesis => 8.0f64.min(MAX_KERNEL_UNITS * sigma * sigma),
            Kernel::Gaussian => 8.0f64.min(MAX_KERNEL_UNITS * sigma),
        }
    }

    /// Kernel units per normalised unit of an RBF map: the blob's coordinates are divided by
    /// σ² (thesis kernel) or σ (Gaussian), so the tables in bas-embedded need no parameter,
    /// and must stay within ±[`MAX_KERNEL_UNITS`].
    pub fn kernel_units(sigma: f64, kernel: Kernel) -> f64 {
        match kernel {
            Kernel::Thesis => 1.0 / (sigma * sigma),
            Kernel::Gaussian => 1.0 / sigma,
        }
    }

    /// Number of features per weight block.
    pub fn len(&self) -> usize {
        match self {
            FeatureSpec::Rbf {
                state_centres,
                action_centres,
                ..
            } => {
                1 + state_centres
                    .iter()
                    .chain(action_centres)
                    .map(Vec::len)
                    .product::<usize>()
            }
            FeatureSpec::Poly { terms, .. } => terms.len(),
        }
    }

    /// Whether the map has no features.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Equally spaced centres in \[-1, 1\] (n ≥ 2), or {0} for n = 1.
pub fn grid(n: usize) -> Vec<f64> {
    if n == 1 {
        return vec![0.0];
    }
    (0..n)
        .map(|i| -1.0 + 2.0 * i as f64 / (n - 1) as f64)
        .collect()
}

fn hv<T, const N: usize>(
    items: impl IntoIterator<Item = T>,
    what: &str,
) -> Result<heapless::Vec<T, N>> {
    let mut v = heapless::Vec::new();
    for x in items {
        if v.push(x).is_err() {
            bail!("{what}: more than {N}");
        }
    }
    Ok(v)
}

impl Model {
    /// The computational form bas-embedded runs, in f64.
    pub fn compile(&self) -> Result<AnyPolicyF64> {
        let dims = hv(
            self.actions.iter().map(ActionVariable::dimension),
            "action variables",
        )?;
        let (projection, state_norm, action_norm, limit, ks) = match &self.features {
            FeatureSpec::Rbf {
                projection,
                state_norm,
                action_norm,
                limit,
                sigma,
                kernel,
                ..
            } => {
                let ks = FeatureSpec::kernel_units(*sigma, *kernel);
                (projection, state_norm, action_norm, *limit, ks)
            }
            FeatureSpec::Poly {
                projection,
                state_norm,
                action_norm,
                limit,
                ..
            } => (projection, state_norm, action_norm, *limit, 1.0),
        };
        let s = self.state_names.len();
        if projection.mean.len() != s || projection.scale.len() != s {
            bail!(
                "features.projection: mean/scale have {} / {} entries for {s} state variables",
                projection.mean.len(),
                projection.scale.len()
            );
        }
        if state_norm.len() != projection.components.len()
            || action_norm.len() != self.actions.len()
        {
            bail!("features: one norm per state coordinate and per action variable");
        }
        let mut state_axes = heapless::Vec::new();
        for (comp, n) in projection.components.iter().zip(state_norm) {
            if comp.len() != s {
                bail!("features.projection.components: a direction has {} entries for {s} state variables", comp.len());
            }
            let row: Vec<f64> = (0..s)
                .map(|k| comp[k] / (projection.scale[k] * n) * ks)
                .collect();
            let offset = -(0..s).map(|k| row[k] * projection.mean[k]).sum::<f64>();
            let axis = StateAxis {
                row: hv(row, "state variables")?,
                offset,
                limit: limit * ks,
            };
            if state_axes.push(axis).is_err() {
                bail!("more than {MAX_AXES} axes");
            }
        }
        let mut action_axes = heapless::Vec::new();
        for (a, n) in self.actions.iter().zip(action_norm) {
            if action_axes.push(action_axis(a, *n, ks)).is_err() {
                bail!("more than 4 action variables");
            }
        }
        let features = match &self.features {
            FeatureSpec::Rbf {
                state_centres,
                action_centres,
                kernel,
                ..
            } => {
                let mut centres: heapless::Vec<heapless::Vec<f64, MAX_CENTRES>, MAX_AXES> =
                    heapless::Vec::new();
                for axis in state_centres.iter().chain(action_centres) {
                    if centres
                        .push(hv(axis.iter().map(|c| c * ks), "centres on an axis")?)
                        .is_err()
                    {
                        bail!("more than {MAX_AXES} axes");
                    }
                }
                Features::Rbf {
                    kernel: *kernel,
                    centres,
                }
            }
            FeatureSpec::Poly { terms, .. } => {
                let mut out = heapless::Vec::new();
                for t in terms {
                    if out.push(hv(t.iter().copied(), "exponents")?).is_err() {
                        bail!("too many polynomial terms");
                    }
                }
                Features::Poly { terms: out }
            }
        };
        let n = self.features.len() * self.search.blocks();
        let weights = if self.weights.is_empty() {
            vec![0.0; n]
        } else {
            self.weights.clone()
        };
        AnyPolicyF64::from_parts(PolicyParts {
            action: ActionSpace {
                dims,
                schedule: self.schedule,
            },
            search: self.search,
            state_len: u8::try_from(s).context("too many state variables")?,
            state_axes,
            action_axes,
            features,
            weights: hv(weights, "weights")?,
            weight_exp: 0,
        })
        .map_err(|e| anyhow::anyhow!("model does not compile: {e}"))
    }

    /// Read a model file, naming the file in every error.
    pub fn load(path: &Path) -> Result<Model> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read model file {}", path.display()))?;
        let model: Model = serde_json::from_str(&text)
            .with_context(|| format!("{}: not a bas model file", path.display()))?;
        if model.format != MODEL_FORMAT {
            bail!(
                "{}: format {:?}, this build reads {MODEL_FORMAT:?}",
                path.display(),
                model.format
            );
        }
        model
            .compile()
            .with_context(|| format!("{}", path.display()))?;
        Ok(model)
    }

    /// Write the model file (creating parent directories); written whole or not at all.
    pub fn save(&self, path: &Path) -> Result<()> {
        let text = serde_json::to_string_pretty(self)?;
        crate::write_atomic(path, text.as_bytes())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The compiled feature map computes exactly the thesis-level formula, also with several
    /// state coordinates: φ_0 = 1, then k(Σ_a ((x_a - c_a)/n_a)²) over the grid, last axis fastest.
    #[test]
    fn compiled_rbf_features_match_the_formula() {
        let projection = Projection {
            mean: vec![0.1, -0.2],
            scale: vec![0.5, 2.0],
            components: vec![vec![0.8, 0.6], vec![-0.6, 0.8]],
        };
        for kernel in [Kernel::Thesis, Kernel::Gaussian] {
            let sigma = 0.8;
            let model = Model {
                format: MODEL_FORMAT.into(),
                state_names: vec!["a".into(), "b".into()],
                actions: vec![ActionVariable::new("u", -50.0, 50.0, 256)],
                schedule: Schedule::Sequential,
                gamma: 0.9,
                search: Search::BinaryV,
                features: FeatureSpec::Rbf {
                    projection: projection.clone(),
                    state_norm: vec![1.5, 0.7],
                    action_norm: vec![50.0],
                    state_centres: vec![grid(3), grid(2)],
                    action_centres: vec![grid(4)],
                    sigma,
                    kernel,
                    limit: 8.0,
                },
                weights: vec![],
                provenance: Provenance::default(),
                calibration_states: vec![],
            };
            let p = model.compile().unwrap();
            let s = [0.3, -1.1];
            let h = 2 * 77; // code 77
            let u = -50.0 + 100.0 * 77.0 / 255.0;
            let mut got = vec![0.0; p.feature_len()];
            p.features_at(&s, &[h], &mut got).unwrap();
            let z: Vec<f64> = (0..2)
                .map(|k| (s[k] - projection.mean[k]) / projection.scale[k])
                .collect();
            let pc: Vec<f64> = projection
                .components
                .iter()
                .map(|c| c[0] * z[0] + c[1] * z[1])
                .collect();
            let mut want = vec![1.0];
            for c0 in grid(3) {
                for c1 in grid(2) {
                    for cu in grid(4) {
                        let r2 = (pc[0] / 1.5 - c0).powi(2)
                            + (pc[1] / 0.7 - c1).powi(2)
                            + (u / 50.0 - cu).powi(2);
                        want.push(match kernel {
                            Kernel::Thesis => (-r2.sqrt() / (2.0 * sigma * sigma)).exp(),
                            Kernel::Gaussian => (-r2 / (2.0 * sigma * sigma)).exp(),
                        });
                    }
                }
            }
            assert_eq!(got.len(), want.len());
            // The thesis kernel is its table's interpolant of the formula (within 2.5e-5 of
            // it, see bas-embedded's kernel module); the Gaussian is the formula itself.
            let tol = match kernel {
                Kernel::Thesis => 2.5e-5,
                Kernel::Gaussian => 1e-12,
            };
            for (i, (g, w)) in got.iter().zip(&want).enumerate() {
                assert!((g - w).abs() < tol, "{kernel:?} feature {i}: {g} vs {w}");
            }
            // Several points of one state in one call: each row as that point alone.
            let n = p.feature_len();
            let mut batch = vec![f64::NAN; 3 * n];
            p.features_at(&s, &[2 * 3, h, 2 * 250], &mut batch).unwrap();
            for (j, hj) in [2 * 3, h, 2 * 250].into_iter().enumerate() {
                let mut one = vec![0.0; n];
                p.features_at(&s, &[hj], &mut one).unwrap();
                assert_eq!(&batch[j * n..(j + 1) * n], &one[..], "{kernel:?} point {j}");
            }
            assert!(
                p.features_at(&s, &[h, h], &mut got).is_err(),
                "two points need two rows of room"
            );
            assert!(p.features_at(&s, &[], &mut got).is_err(), "no point");
        }
    }
}
