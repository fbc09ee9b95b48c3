//! Quantise a model to the blob bas-embedded loads, and say what the rounding cost.
use anyhow::{anyhow, Result};
use bas_embedded::separable::Lattice;
use bas_embedded::AnyPolicy;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::eval::both_codes;
use crate::model::{FeatureSpec, Model};

/// What quantisation did.
#[derive(Clone, Debug, Serialize)]
pub struct ExportReport {
    /// Blob size in bytes.
    pub blob_bytes: usize,
    /// Weights in the blob.
    pub weights: usize,
    /// Blob-wide weight exponent (raw = w · 2^exp).
    pub weight_exp: i8,
    /// Largest |w - quantised w|, relative to the largest |w|.
    pub max_weight_error: f64,
    /// Probe states where the fixed-point decision equals the f64 decision.
    pub agreement: f64,
    /// Probe states where every code is within one step of the f64 decision.
    pub within_one_code: f64,
    /// Probe states used (the model's calibration states).
    pub probes: usize,
}

/// Quantise `model` into blob bytes.
pub fn export(model: &Model) -> Result<(Vec<u8>, ExportReport)> {
    let float = model.compile()?;
    let fixed =
        AnyPolicy::quantise(&float).map_err(|e| anyhow!("cannot quantise the model: {e}"))?;
    let mut buf = vec![0u8; 64 * 1024];
    // A Gaussian grid on the search lattice gets its factor tables as the blob's trailer
    // (bas-embedded's separable fast path); any other policy, the plain blob.
    let n = fixed
        .to_blob_separable(&mut buf)
        .map_err(|e| anyhow!("cannot write the blob: {e}"))?;
    buf.truncate(n);
    let back = fixed.dequantise();
    let largest = float
        .weights
        .iter()
        .fold(0.0f64, |m, w| m.max(w.abs()))
        .max(f64::MIN_POSITIVE);
    let max_weight_error = float
        .weights
        .iter()
        .zip(back.weights.iter())
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max)
        / largest;
    // Check on the model's calibration states (a sample of its training states); a model
    // without them is checked on states drawn within ±2 spreads of the training mean.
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
    // The tables as the microcontroller will read them (and checked against the weights).
    let lattice = Lattice::from_blob(&buf, &fixed)
        .map_err(|e| anyhow!("the blob's lattice tables do not read back: {e}"))?;
    let probes = states.len();
    let (mut same, mut near) = (0, 0);
    for s in &states {
        let (a, b) = both_codes(&fixed, lattice.as_ref(), &float, s)?;
        same += usize::from(a == b);
        near += usize::from(a.iter().zip(&b).all(|(x, y)| x.abs_diff(*y) <= 1));
    }
    let report = ExportReport {
        blob_bytes: n,
        weights: fixed.weights.len(),
        weight_exp: fixed.weight_exp,
        max_weight_error,
        agreement: same as f64 / probes.max(1) as f64,
        within_one_code: near as f64 / probes.max(1) as f64,
        probes,
    };
    Ok((buf, report))
}

/// Read and load a blob file, naming the file in every error.
pub fn load_blob(path: &std::path::Path) -> Result<(AnyPolicy, Vec<u8>)> {
    let bytes = std::fs::read(path)
        .map_err(|e| anyhow!("cannot read policy blob {}: {e}", path.display()))?;
    let policy = AnyPolicy::from_blob(&bytes).map_err(|e| anyhow!("{}: {e}", path.display()))?;
    Ok((policy, bytes))
}
