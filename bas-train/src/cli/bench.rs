//! `bas-train bench`: benchmarks that print a table.
use anyhow::Result;

#[derive(clap::Args)]
pub struct BenchArgs {
    /// Which benchmark.
    #[arg(value_enum)]
    what: BenchKind,
    /// Training episodes per controller.
    #[arg(long, default_value_t = 100)]
    episodes: usize,
    /// Seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum BenchKind {
    /// Training and decision time against the number of actions, 2^4 to 2^16.
    Scaling,
    /// The pendulum's best achievable return (value iteration on a dense grid) beside the
    /// least-force law and the tuned linear feedback, under the bound on any controller, on
    /// 20 test episodes from seed 7 (`--episodes`, `--seed` are
    /// for `scaling`).
    Optimum,
}

pub fn run(args: &BenchArgs) -> Result<()> {
    match args.what {
        BenchKind::Scaling => print!(
            "{}",
            bas_train::study::bench::scaling(args.episodes, args.seed)?
        ),
        BenchKind::Optimum => print!(
            "{}",
            bas_train::study::optimum::report(Default::default(), 20, 7)?
        ),
    }
    Ok(())
}
