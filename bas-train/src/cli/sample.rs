//! `bas-train sample`: log random episodes of a built-in plant to a CSV, with the plant spec
//! that `train --data` reads.
use std::path::PathBuf;

use anyhow::Result;
use bas_train::eval::load_controller;
use bas_train::export::load_blob;
use bas_train::import::SpecOut;
use bas_train::plant::options::ActionOptions;
use bas_train::plant::Domain;
use bas_train::train::FeatureSet;

use super::Collection;

#[derive(clap::Args)]
#[command(mut_arg("episodes", |a| {
    a.help("Random episodes (the same ones `train --domain` collects for this seed)")
}))]
pub struct SampleArgs {
    /// The plant.
    #[arg(long, value_enum)]
    domain: Domain,
    #[command(flatten)]
    collection: Collection,
    #[command(flatten)]
    actions: ActionOptions,
    /// Where to write the transitions (CSV).
    #[arg(long)]
    out: PathBuf,
    /// Where to write the plant spec (default: --out with the extension .toml).
    #[arg(long)]
    spec_out: Option<PathBuf>,
    /// The map and learner the spec describes: `thesis` (the thesis's map, BAS-LSPI: what
    /// `train --domain` fits), or `full`, the project's recipe for improving a controller from
    /// its own exploring runs: BAS-FQI on the project's map (one map, no validation; the
    /// pendulum's at n_u = 62.5), fitted to the first log of `train --data`, with mirror
    /// images where the action grid is symmetric.
    #[arg(
        long,
        value_enum,
        default_value = "thesis",
        hide_possible_values = true
    )]
    features: FeatureSet,
    /// Drive the plant with this blob's controller instead of random actions (the built-in
    /// plant standing in for yours, driven as `act --policy BLOB --explore EPS` drives it).
    #[arg(long)]
    policy: Option<PathBuf>,
    /// With --policy: at each level of the search a random child with this probability.
    #[arg(long, requires = "policy", value_parser = super::act::probability, default_value_t = 0.0)]
    explore: f64,
}

pub fn run(args: &SampleArgs) -> Result<()> {
    let (domain, out) = (args.domain, &args.out);
    let Collection { episodes, seed } = args.collection;
    let blob = args.policy.as_deref().map(load_blob).transpose()?;
    let controller = blob.as_ref().map(|(_, b)| load_controller(b)).transpose()?;
    let explorer = controller.as_ref().map(|c| (c, args.explore));
    let plant = args.actions.apply(domain.plant())?;
    let r = bas_train::import::sample_to_csv(
        domain,
        plant.as_ref(),
        episodes,
        seed,
        out,
        SpecOut {
            path: args.spec_out.as_deref(),
            features: args.features,
        },
        explorer,
    )?;
    let how = match &args.policy {
        None => "random episodes".to_string(),
        Some(p) => format!(
            "episodes of {} exploring with ε = {}",
            p.display(),
            args.explore
        ),
    };
    println!(
        "wrote {} ({episodes} {how} of the {} plant, seed {seed}, {} transitions) and its plant spec {}",
        out.display(),
        domain.plant().name(),
        r.transitions,
        r.spec.display()
    );
    Ok(())
}
