//! `bas-train sample`: log random episodes of a built-in plant to a CSV, with the plant spec
//! that `train --data` reads.
use std::path::PathBuf;

use anyhow::Result;
use bas_train::plant::Domain;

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
    /// Where to write the transitions (CSV).
    #[arg(long)]
    out: PathBuf,
    /// Where to write the plant spec (default: --out with the extension .toml).
    #[arg(long)]
    spec_out: Option<PathBuf>,
}

pub fn run(args: &SampleArgs) -> Result<()> {
    let (domain, out) = (args.domain, &args.out);
    let Collection { episodes, seed } = args.collection;
    let r =
        bas_train::import::sample_to_csv(domain, episodes, seed, out, args.spec_out.as_deref())?;
    println!(
        "wrote {} ({episodes} random episodes of the {} plant, seed {seed}, {} transitions) and its plant spec {}",
        out.display(),
        domain.plant().name(),
        r.transitions,
        r.spec.display()
    );
    Ok(())
}
