//! Quantise a model to the blob bas-embedded loads, and say what the rounding cost.
use anyhow::{anyhow, Result};
use bas_embedded::{AnyController, AnyPolicy, AnyPolicyF64, DecisionPath, Features, Kernel};
use clap::ValueEnum as _;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::eval::{blob_controller, both_codes, episode, episode_rng, load_controller};
use crate::model::{FeatureSpec, Model};
use crate::plant::Domain;

/// What quantisation did, and how faithfully the blob decides (the JSON object
/// `bas-train export --json` prints as its last line).
#[derive(Clone, Debug, Serialize)]
pub struct ExportReport {
    /// Blob size in bytes.
    pub blob_bytes: usize,
    /// Weights in the blob.
    pub weights: usize,
    /// Blob-wide weight exponent (raw = w · 2^exp).
    pub weight_exp: i8,
    /// The path the blob's decisions take (`General`, `NodeTables`, `Factored`).
    pub decision_path: String,
    /// Largest |w - quantised w|, relative to the largest |w|.
    pub max_weight_rounding: f64,
    /// Closed-loop states where the blob's decision equals the f64 model's (10^4 states from
    /// runs of the blob's own controller on the model's plant; `null` without a plant).
    pub agreement_closed_loop: Option<f64>,
    /// Closed-loop states where every code is within one step of the f64 decision.
    pub within_one_code: Option<f64>,
    /// Closed-loop states used.
    pub closed_loop_states: usize,
    /// Calibration states (a sample of the training states) where the decisions agree.
    pub agreement_training: f64,
    /// Calibration states where every code is within one step.
    pub within_one_code_training: f64,
    /// Calibration states used.
    pub training_states: usize,
    /// The bound on a node comparison's fixed-point error, in value units: a comparison whose
    /// f64 margin |V(left) - V(right)| exceeds it is decided as in f64.
    pub margin_bound: f64,
    /// Closed-loop states whose smallest f64 margin along the f64 search path is below the
    /// bound (where fixed point may choose otherwise).
    pub near_ties: usize,
    /// Closed-loop disagreements that are not near-ties (a bug if not 0).
    pub unexplained: usize,
}

/// How many closed-loop states the report decides on.
pub const CLOSED_LOOP_STATES: usize = 10_000;

/// Quantise `model` into blob bytes, and report how faithfully they decide.
pub fn export(model: &Model) -> Result<(Vec<u8>, ExportReport)> {
    let float = model.compile()?;
    let fixed =
        AnyPolicy::quantise(&float).map_err(|e| anyhow!("cannot quantise the model: {e}"))?;
    let mut buf = vec![0u8; 64 * 1024];
    // A Gaussian grid gets its node (or factor) tables as the blob's trailer; any other
    // policy, the plain blob.
    let n = fixed
        .to_blob_separable(&mut buf)
        .map_err(|e| anyhow!("cannot write the blob: {e}"))?;
    buf.truncate(n);
    // The blob as the microcontroller will load it (its tables checked against the weights).
    let controller =
        load_controller(&buf).map_err(|e| anyhow!("the blob does not read back: {e}"))?;
    let back = fixed.dequantise();
    let largest = float
        .weights
        .iter()
        .fold(0.0f64, |m, w| m.max(w.abs()))
        .max(f64::MIN_POSITIVE);
    let rounding: Vec<f64> = float
        .weights
        .iter()
        .zip(back.weights.iter())
        .map(|(a, b)| (a - b).abs())
        .collect();
    let max_weight_rounding = rounding.iter().copied().fold(0.0, f64::max) / largest;
    let margin_bound = margin_bound(&controller, &float, &rounding);
    // The calibration states (a sample of the training states); a model without them is
    // checked on states drawn within ±2 spreads of the training mean.
    let mut states = model.calibration_states.clone();
    if states.is_empty() {
        let projection = match &model.features {
            FeatureSpec::Rbf { projection, .. } | FeatureSpec::Poly { projection, .. } => {
                projection
            }
        };
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        states = (0..500)
            .map(|_| {
                projection
                    .mean
                    .iter()
                    .zip(&projection.scale)
                    .map(|(m, sc)| m + sc * rng.gen_range(-2.0..2.0))
                    .collect()
            })
            .collect();
    }
    let training = Tally::of(&controller, &float, &states, margin_bound)?;
    let closed = match Domain::from_str(&model.provenance.source, true) {
        Ok(domain) => {
            let states = closed_loop_states(&controller, domain, CLOSED_LOOP_STATES);
            Some(Tally::of(&controller, &float, &states, margin_bound)?)
        }
        Err(_) => None,
    };
    let report = ExportReport {
        blob_bytes: n,
        weights: fixed.weights.len(),
        weight_exp: fixed.weight_exp,
        decision_path: format!("{:?}", controller.path()),
        max_weight_rounding,
        agreement_closed_loop: closed.as_ref().map(Tally::same),
        within_one_code: closed.as_ref().map(Tally::within_one),
        closed_loop_states: closed.as_ref().map_or(0, |t| t.n),
        agreement_training: training.same(),
        within_one_code_training: training.within_one(),
        training_states: training.n,
        margin_bound,
        near_ties: closed.as_ref().map_or(training.near_ties, |t| t.near_ties),
        unexplained: closed
            .as_ref()
            .map_or(training.unexplained, |t| t.unexplained),
    };
    Ok((buf, report))
}

impl ExportReport {
    /// Why fixed point is not reliable for this policy, if it is not: a warning for people
    /// (`None` when the closed-loop agreement is at least 99.9 % and every disagreement is a
    /// near-tie).
    pub fn warning(&self) -> Option<String> {
        let agreement = self
            .agreement_closed_loop
            .unwrap_or(self.agreement_training);
        if self.unexplained > 0 {
            return Some(format!(
                "{} disagreement(s) of fixed point with f64 are not near-ties: a fixed-point \
                 error beyond the bound {:.3e} (please report it)",
                self.unexplained, self.margin_bound
            ));
        }
        (agreement < 0.999).then(|| {
            format!(
                "fixed point and f64 choose the same codes on only {:.2} % of the states: on {} \
                 of them the values of the two children differ by less than {:.3e}, the \
                 fixed-point error bound, which grows with Σ|w| (large weights of alternating \
                 sign: an ill-conditioned fit; more data or more regularisation cure it)",
                100.0 * agreement,
                self.near_ties,
                self.margin_bound
            )
        })
    }
}

/// Agreement counts over a set of states.
struct Tally {
    n: usize,
    same: usize,
    within_one: usize,
    near_ties: usize,
    unexplained: usize,
}

impl Tally {
    fn of(
        controller: &AnyController<'_>,
        float: &AnyPolicyF64,
        states: &[Vec<f64>],
        bound: f64,
    ) -> Result<Tally> {
        let mut t = Tally {
            n: states.len(),
            same: 0,
            within_one: 0,
            near_ties: 0,
            unexplained: 0,
        };
        for s in states {
            let (a, b) = both_codes(controller, float, s)?;
            // The smallest margin along the f64 search path (the node where the two paths
            // part is on it).
            let mut margin = f64::INFINITY;
            float
                .decide_with(s, |p| margin = margin.min((p.left - p.right).abs()))
                .map_err(|e| anyhow!("{e}"))?;
            let tie = margin <= bound;
            t.near_ties += usize::from(tie);
            t.same += usize::from(a == b);
            t.unexplained += usize::from(a != b && !tie);
            t.within_one += usize::from(a.iter().zip(&b).all(|(x, y)| x.abs_diff(*y) <= 1));
        }
        Ok(t)
    }
    fn same(&self) -> f64 {
        self.same as f64 / self.n.max(1) as f64
    }
    fn within_one(&self) -> f64 {
        self.within_one as f64 / self.n.max(1) as f64
    }
}

/// `n` states from closed-loop runs of the blob's own controller on `domain`'s plant (test
/// starts, seeded; each episode contributes at most a tenth of them, so that the states
/// cover several starts).
pub fn closed_loop_states(
    controller: &AnyController<'_>,
    domain: Domain,
    n: usize,
) -> Vec<Vec<f64>> {
    let plant = domain.plant();
    let ctl = blob_controller(controller);
    let per_episode = n.div_ceil(10).max(1);
    let mut states = Vec::with_capacity(n);
    let mut i = 0;
    while states.len() < n && i < 10_000 {
        let mut rng = episode_rng(0x5EED_0000, i);
        let mut taken = 0;
        let _ = episode(plant.as_ref(), &ctl, &mut rng, per_episode, |s| {
            if taken < per_episode && states.len() < n {
                states.push(s.to_vec());
                taken += 1;
            }
        });
        i += 1;
    }
    states
}

/// The bound on a node comparison's fixed-point error, in the f64 model's value units:
/// `|(V_fx(l) - V_fx(r)) - (V(l) - V(r))| ≤ ε · Σ|w| + 2 Σ|Δw| + slope · δx · 2 Σ|w|`, with
/// - ε the decision path's error of the value difference per unit of Σ|w| (bas-embedded's
///   tests state and check it: node tables 4e-6, factor tables 2 × 2e-6, the general path
///   2 × the kernel's table error, 2.5e-5 for the thesis kernel and 4e-6 for the Gaussian;
///   polynomial features 2 × 1e-6);
/// - Δw the weights' rounding (every feature is at most 1 in magnitude);
/// - δx the state coordinate's rounding (the I16F16 reading, 2^-17 per variable times the
///   projection's row, the coordinate's own 2^-25) and `slope` the kernel's steepest slope
///   (Gaussian e^-1/2, thesis 1/2; 4 · 1.25³ for degree-4 monomials of |x| ≤ 1.25).
fn margin_bound(controller: &AnyController<'_>, float: &AnyPolicyF64, rounding: &[f64]) -> f64 {
    let sum_w: f64 = float.weights.iter().skip(1).map(|w| w.abs()).sum();
    let sum_dw: f64 = rounding.iter().sum();
    let (eps, slope) = match (&float.features, controller.path()) {
        (_, DecisionPath::NodeTables) => (4e-6, (-0.5f64).exp()),
        (_, DecisionPath::Factored) => (4e-6, (-0.5f64).exp()),
        (
            Features::Rbf {
                kernel: Kernel::Thesis,
                ..
            },
            _,
        ) => (5e-5, 0.5),
        (Features::Rbf { .. }, _) => (8e-6, (-0.5f64).exp()),
        (Features::Poly { .. }, _) => (2e-6, 4.0 * 1.25f64.powi(3)),
    };
    let dx = float
        .state_axes
        .iter()
        .map(|a| a.row.iter().map(|c| c.abs()).sum::<f64>() * 2f64.powi(-17) + 2f64.powi(-25))
        .fold(0.0, f64::max);
    eps * sum_w + 2.0 * sum_dw + slope * dx * 2.0 * sum_w
}

/// Read and load a blob file, naming the file in every error.
pub fn load_blob(path: &std::path::Path) -> Result<(AnyPolicy, Vec<u8>)> {
    let bytes = std::fs::read(path)
        .map_err(|e| anyhow!("cannot read policy blob {}: {e}", path.display()))?;
    let policy = AnyPolicy::from_blob(&bytes).map_err(|e| anyhow!("{}: {e}", path.display()))?;
    Ok((policy, bytes))
}
