//! `bas-train export`: quantise a model file to the blob the microcontroller loads, and
//! print the quantisation report.
use std::path::{Path, PathBuf};

use anyhow::Result;
use bas_train::export::export;
use bas_train::model::Model;

#[derive(clap::Args)]
pub struct ExportArgs {
    /// The model file.
    model: PathBuf,
    /// Where to write the blob.
    #[arg(long)]
    out: PathBuf,
    /// Also print the quantisation report as one JSON object, the last line.
    #[arg(long)]
    json: bool,
}

pub fn run(args: &ExportArgs) -> Result<()> {
    export_blob(&args.model, &args.out, args.json)
}

/// Export the model file `model_path` to the blob `out` and print the report (also as JSON
/// if `json`).
pub(super) fn export_blob(model_path: &Path, out: &Path, json: bool) -> Result<()> {
    let model = Model::load(model_path)?;
    let (blob, report) = export(&model)?;
    bas_train::write_atomic(out, &blob)?;
    println!(
        "wrote {} ({} bytes, {} weights, weight exponent {}, decision path {}); max weight rounding {:.2e} of the largest",
        out.display(),
        report.blob_bytes,
        report.weights,
        report.weight_exp,
        report.decision_path,
        report.max_weight_rounding,
    );
    if let (Some(same), Some(near)) = (report.agreement_closed_loop, report.within_one_code) {
        println!(
            "on {} closed-loop states fixed point and f64 choose the same codes in {:.2} %, within one step in {:.2} %; \
             {} near-ties (margin below the error bound {:.2e}), {} other disagreements",
            report.closed_loop_states,
            100.0 * same,
            100.0 * near,
            report.near_ties,
            report.margin_bound,
            report.unexplained
        );
    }
    println!(
        "on {} training states the same codes in {:.1} %, within one step in {:.1} %",
        report.training_states,
        100.0 * report.agreement_training,
        100.0 * report.within_one_code_training
    );
    if let Some(w) = report.warning() {
        eprintln!("warning: {w}");
    }
    if json {
        println!("{}", serde_json::to_string(&report)?);
    }
    Ok(())
}
