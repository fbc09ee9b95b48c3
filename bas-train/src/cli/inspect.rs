//! `bas-train inspect`: show what is inside a blob.
use std::path::PathBuf;

use anyhow::Result;
use bas_embedded::action::Spacing;
use bas_embedded::blob::Header;
use bas_embedded::{Features, Search};
use bas_train::eval;
use bas_train::export::load_blob;

#[derive(clap::Args)]
pub struct InspectArgs {
    /// The blob.
    blob: PathBuf,
}

pub fn run(args: &InspectArgs) -> Result<()> {
    let path = &args.blob;
    let (policy, bytes) = load_blob(path)?;
    let h = Header::read(&bytes).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    println!(
        "{}: {} bytes, format version {}, CRC-32 ok",
        path.display(),
        bytes.len(),
        h.version
    );
    println!("state variables: {}", policy.state_len());
    // (Listed values are read through a controller; a blob whose tables do not load says so
    // below, and shows NaN here.)
    let controller = bas_embedded::AnyController::from_blob(&bytes).ok();
    for (j, d) in policy.action().dims.iter().enumerate() {
        let values: Vec<f64> = (0..d.levels)
            .map(|k| {
                controller
                    .as_ref()
                    .map_or(f64::NAN, |c| c.action_value(j, k as u16))
            })
            .collect();
        let steps = values.windows(2).map(|w| w[1] - w[0]);
        let (small, large) = steps.fold((f64::INFINITY, 0.0f64), |(a, b), s| (a.min(s), b.max(s)));
        let grid = match d.spacing {
            Spacing::Even => format!("step {}", (d.max - d.min) / f32::from(d.max_code())),
            Spacing::Listed if values.len() <= 16 => format!(
                "listed values {}",
                values
                    .iter()
                    .map(|v| format!("{v}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
            s => format!("{} spacing, steps {small:.6} to {large:.6}", s.name()),
        };
        println!(
            "action dimension {j}: [{}, {}], {} levels (codes 0 to {}), {} comparisons, {grid}",
            d.min,
            d.max,
            d.levels,
            d.max_code(),
            d.depth(),
        );
    }
    let search = match policy.search() {
        Search::BinaryV => "binary action search, V-value formulation",
        Search::BinaryQ => "binary action search, Q-value formulation",
        Search::Exhaustive => "exhaustive search over every action",
        _ => "other",
    };
    println!(
        "search: {search}; {} comparisons per decision, schedule {:?}",
        policy.action().comparisons(),
        policy.action().schedule
    );
    match &policy.features() {
        Features::Rbf { kernel, centres } => {
            let counts: Vec<String> = centres.iter().map(|c| c.len().to_string()).collect();
            println!(
                "features: constant + {} RBF grid ({:?} kernel) over {} state coordinate(s) and {} action coordinate(s) = {} features",
                counts.join(" x "),
                kernel,
                policy.state_axes().len(),
                policy.action_axes().len(),
                policy.feature_len()
            );
        }
        Features::Poly { terms } => println!("features: {} polynomial terms", terms.len()),
    }
    for (i, a) in policy.state_axes().iter().enumerate() {
        let row: Vec<String> = a.row.iter().map(|c| format!("{c:.6}")).collect();
        println!(
            "state coordinate {i}: [{}] . s + {:.6}, saturating at ±{}",
            row.join(", "),
            a.offset,
            a.limit
        );
    }
    println!(
        "weights: {} ({} block(s)), i32 with exponent {} (w = raw * 2^-{})",
        policy.weights().len(),
        policy.search().blocks(),
        policy.weight_exp(),
        policy.weight_exp()
    );
    match eval::load_controller(&bytes) {
        Ok(c) if h.trailer_len > 0 => println!(
            "decision path: {:?}; tables ({} bytes, checked against the weights): {}",
            c.path(),
            h.trailer_len,
            c.tables()
        ),
        Ok(c) => println!("decision path: {:?}", c.path()),
        Err(e) => println!("tables: refused ({e})"),
    }
    Ok(())
}
