//! Quantise a model to the blob bas-embedded loads, and say what the rounding cost.
use anyhow::{anyhow, Result};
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
    /// Probe states used (uniform within mean ± 2 σ of the training states).
    pub probes: usize,
}

/// Quantise `model` into blob bytes.
pub fn export(model: &Model) -> Result<(Vec<u8>, ExportReport)> {
    let float = model.compile()?;
    let fixed =
        AnyPolicy::quantise(&float).map_err(|e| anyhow!("cannot quantise the model: {e}"))?;
    let mut buf = vec![0u8; 64 * 1024];
    let n = fixed
        .to_blob(&mut buf)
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
    let projection = match &model.features {
        FeatureSpec::Rbf { projection, .. } | FeatureSpec::Poly { projection, .. } => projection,
    };
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let probes = 2000;
    let mut same = 0;
    for _ in 0..probes {
        let s: Vec<f64> = projection
            .mean
            .iter()
            .zip(&projection.scale)
            .map(|(m, sc)| m + sc * rng.gen_range(-2.0..2.0))
            .collect();
        let (a, b) = both_codes(&fixed, &float, &s)?;
        same += usize::from(a == b);
    }
    let report = ExportReport {
        blob_bytes: n,
        weights: fixed.weights.len(),
        weight_exp: fixed.weight_exp,
        max_weight_error,
        agreement: same as f64 / probes as f64,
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
