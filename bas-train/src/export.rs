//! Quantise a model to the blob bas-embedded loads, and say what the rounding cost.
use anyhow::{anyhow, Result};
use bas_embedded::action::{Node, Spacing};
use bas_embedded::{AnyController, AnyPolicy, AnyPolicyF64, DecisionPath, Features, Search};
use clap::ValueEnum as _;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::eval::{both_codes, closed_loop_states, load_controller, readings};
use crate::model::{FeatureSpec, Model};
use crate::plant::{ActionVariable, Domain};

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
    /// Σ|w| of the model's weights (what the fixed-point error bounds grow with).
    pub weight_abs_sum: f64,
    /// Closed-loop states where the blob's decision equals the f64 model's (10^4 states from
    /// runs of the blob's own controller on the model's plant; `null` without a plant). Both
    /// decide on the same readings, the I16F16 values the microcontroller receives.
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
    /// The bound on a node comparison's fixed-point error, in value units (the largest of
    /// [`margin_bounds`](Self::margin_bounds)).
    pub margin_bound: f64,
    /// The bound at each comparison of a decision, in schedule order
    /// ([`AnyController::comparison_bound`]
    /// plus nothing: the weights' rounding is measured exactly, see `near_ties`).
    pub margin_bounds: Vec<f64>,
    /// Closed-loop states with a near-tie on the f64 search path (where fixed point may choose
    /// otherwise): a comparison whose f64 margin |V(left) - V(right)| is at most its level's
    /// bound plus the change the weights' rounding makes to it (computed exactly, with the
    /// blob's weights in f64), up to the node where the two paths part.
    pub near_ties: usize,
    /// Closed-loop disagreements that are not near-ties (a bug if not 0).
    pub unexplained: usize,
}

/// How many closed-loop states the report decides on.
pub const CLOSED_LOOP_STATES: usize = 10_000;

/// The blob of a fixed-point policy whose action variables are `actions`: a Gaussian grid
/// gets its node (or factor) tables as the trailer, listed values follow the policy. The
/// one writer of every tool's blobs.
pub fn blob_bytes(fixed: &AnyPolicy, actions: &[ActionVariable]) -> Result<Vec<u8>> {
    let listed: Vec<Vec<f32>> = actions
        .iter()
        .filter(|a| a.spacing == Spacing::Listed)
        .map(|a| a.values.iter().map(|&v| v as f32).collect())
        .collect();
    let listed: Vec<&[f32]> = listed.iter().map(Vec::as_slice).collect();
    let mut buf = vec![0u8; 64 * 1024 + listed.iter().map(|l| 4 * l.len()).sum::<usize>()];
    let n = fixed
        .to_blob_with_tables(&listed, &mut buf)
        .map_err(|e| anyhow!("cannot write the blob: {e}"))?;
    buf.truncate(n);
    Ok(buf)
}

/// Quantise `model` into blob bytes, and report how faithfully they decide.
pub fn export(model: &Model) -> Result<(Vec<u8>, ExportReport)> {
    let float = model.compile()?;
    let fixed =
        AnyPolicy::quantise(&float).map_err(|e| anyhow!("cannot quantise the model: {e}"))?;
    let buf = blob_bytes(&fixed, &model.actions)?;
    // The blob as the microcontroller will load it (its tables checked against the weights).
    let controller =
        load_controller(&buf).map_err(|e| anyhow!("the blob does not read back: {e}"))?;
    let back = fixed.dequantise();
    let largest = float
        .weights()
        .iter()
        .fold(0.0f64, |m, w| m.max(w.abs()))
        .max(f64::MIN_POSITIVE);
    let rounding: Vec<f64> = float
        .weights()
        .iter()
        .zip(back.weights().iter())
        .map(|(a, b)| (a - b).abs())
        .collect();
    let max_weight_rounding = rounding.iter().copied().fold(0.0, f64::max) / largest;
    let margin_bounds: Vec<f64> = float
        .action()
        .steps()
        .map(|(dim, level)| controller.comparison_bound(dim, level))
        .collect();
    let margin_bound = margin_bounds.iter().copied().fold(0.0, f64::max);
    let twins = Twins {
        controller: &controller,
        float: &float,
        blob: &back,
        bounds: &margin_bounds,
    };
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
    let training = twins.tally(&states)?;
    // A built-in plant's closed loop, where the model is that plant's shape (a spec may take
    // a built-in plant's name for a plant of its own: its loop is not this one).
    let closed = match Domain::from_str(&model.provenance.source, true) {
        Ok(domain) if fits_plant(model, domain) => {
            let states =
                closed_loop_states(&controller, domain, CLOSED_LOOP_STATES, 0x5EED_0000, 10);
            Some(twins.tally(&states)?)
        }
        _ => None,
    };
    let report = ExportReport {
        blob_bytes: buf.len(),
        weights: fixed.weights().len(),
        weight_exp: fixed.weight_exp(),
        decision_path: format!("{:?}", controller.path()),
        max_weight_rounding,
        weight_abs_sum: float.weights().iter().map(|w| w.abs()).sum(),
        agreement_closed_loop: closed.as_ref().map(Tally::same),
        within_one_code: closed.as_ref().map(Tally::within_one),
        closed_loop_states: closed.as_ref().map_or(0, |t| t.n),
        agreement_training: training.same(),
        within_one_code_training: training.within_one(),
        training_states: training.n,
        margin_bound,
        margin_bounds,
        near_ties: closed.as_ref().map_or(training.near_ties, |t| t.near_ties),
        unexplained: closed
            .as_ref()
            .map_or(training.unexplained, |t| t.unexplained),
    };
    Ok((buf, report))
}

/// Whether `model` reads the states and sets the actions of `domain`'s plant (as many of each).
fn fits_plant(model: &Model, domain: Domain) -> bool {
    let plant = domain.plant();
    plant.state_names().len() == model.state_names.len()
        && plant.action_variables().len() == model.actions.len()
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
                "fixed point and f64 choose the same codes on only {:.2} % of the states: {} \
                 of them pass a comparison whose two children's values differ by less than the \
                 fixed-point error bound of its level (up to {:.3e}); the bound grows with the \
                 weights (Σ|w| = {:.3e}: large weights of alternating sign are an \
                 ill-conditioned fit, which more data or more regularisation cure)",
                100.0 * agreement,
                self.near_ties,
                self.margin_bound,
                self.weight_abs_sum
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

/// The blob's controller and its f64 twins: the model, and the blob's own weights in f64.
struct Twins<'a> {
    controller: &'a AnyController<'a>,
    float: &'a AnyPolicyF64,
    blob: &'a AnyPolicyF64,
    bounds: &'a [f64],
}

impl Twins<'_> {
    fn tally(&self, states: &[Vec<f64>]) -> Result<Tally> {
        let mut t = Tally {
            n: states.len(),
            same: 0,
            within_one: 0,
            near_ties: 0,
            unexplained: 0,
        };
        for s in states {
            let (a, b) = both_codes(self.controller, self.float, s)?;
            let tie = self.near_tie(&readings(s))?;
            t.near_ties += usize::from(tie);
            t.same += usize::from(a == b);
            t.unexplained += usize::from(a != b && !tie);
            t.within_one += usize::from(a.iter().zip(&b).all(|(x, y)| x.abs_diff(*y) <= 1));
        }
        Ok(t)
    }

    /// Whether the model's search for readings `r` passes a comparison that fixed point may
    /// decide otherwise: |D| ≤ |D - D_blob| + bound(level), D the model's V(left) - V(right)
    /// and D_blob the same with the blob's weights (so the weights' rounding counts exactly),
    /// up to the node where the two f64 searches part.
    fn near_tie(&self, r: &[f64]) -> Result<bool> {
        // Every comparison of a search: its dimension, node, V(left) - V(right).
        let diffs = |p: &AnyPolicyF64| -> Result<Vec<(usize, Node, f64)>> {
            let mut out = Vec::new();
            p.decide_with(r, |x| out.push((x.dim, x.node, x.left - x.right)))
                .map_err(|e| anyhow!("{e}"))?;
            Ok(out)
        };
        let (model, blob) = (diffs(self.float)?, diffs(self.blob)?);
        let dims = &self.blob.action().dims;
        // The general search of an RBF map in the V form: a bound for each comparison, from
        // the features at its two children (far below the level's worst case).
        let per_node = self.controller.path() == DecisionPath::General
            && self.blob.search() == Search::BinaryV
            && matches!(self.blob.features(), Features::Rbf { .. });
        let mut h: Vec<u32> = dims.iter().map(|d| d.middle()).collect();
        let mut phi = vec![0.0; self.blob.feature_len()];
        for (k, (&(dim, node, d), &(_, _, d_blob))) in model.iter().zip(&blob).enumerate() {
            if node.is_leaf() {
                // Below a shallow leaf: no choice to disagree on.
                continue;
            }
            let mut bound = self.bounds.get(k).copied().unwrap_or(f64::INFINITY);
            let (left, right) = node.children();
            if per_node {
                let mut b = 0.0;
                for x in [left.point(), right.point()] {
                    h[dim] = x;
                    self.blob
                        .features_at(r, &h, &mut phi)
                        .map_err(|e| anyhow!("{e}"))?;
                    for (w, f) in self.blob.weights().iter().zip(&phi).skip(1) {
                        b += w.abs() * self.controller.feature_error(*f).unwrap_or(f64::INFINITY);
                    }
                }
                bound = bound.min(b);
                h[dim] = if d > 0.0 { left.point() } else { right.point() };
            }
            if d.abs() <= (d - d_blob).abs() + bound {
                return Ok(true);
            }
            if (d > 0.0) != (d_blob > 0.0) {
                break;
            }
        }
        Ok(false)
    }
}

impl Tally {
    fn same(&self) -> f64 {
        self.same as f64 / self.n.max(1) as f64
    }
    fn within_one(&self) -> f64 {
        self.within_one as f64 / self.n.max(1) as f64
    }
}

/// Read and load a blob file, naming the file in every error.
pub fn load_blob(path: &std::path::Path) -> Result<(AnyPolicy, Vec<u8>)> {
    let bytes = std::fs::read(path)
        .map_err(|e| anyhow!("cannot read policy blob {}: {e}", path.display()))?;
    let policy = AnyPolicy::from_blob(&bytes).map_err(|e| anyhow!("{}: {e}", path.display()))?;
    Ok((policy, bytes))
}
