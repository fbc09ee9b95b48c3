//! The stable-Rust fuzz run of the blob loader: a coverage-free mutational loop seeded with
//! real blobs (see `bas_e2e::fuzz`). The coverage-guided run is the libFuzzer target in
//! `fuzz/` (nightly); this one needs nothing but stable Rust.
//!
//!     cargo run --release -p bas-e2e --example fuzz_blobs -- [SEEDS_DIR] [CASES] [SEED]
//!
//! Defaults: `fuzz/seeds`, 10^7 cases, seed 1. A case that breaks an invariant is written
//! to `fuzz-blob-crash.bin` and the run exits with status 1.
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use bas_e2e::fuzz::{blob_case, Mutator, Stats};

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let dir = PathBuf::from(args.first().map(String::as_str).unwrap_or("fuzz/seeds"));
    let cases: u64 = args
        .get(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(10_000_000);
    let seed: u64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(1);
    let mut seeds = Vec::new();
    match std::fs::read_dir(&dir) {
        Ok(entries) => {
            for e in entries.flatten() {
                let p = e.path();
                if p.extension().is_some_and(|x| x == "bas") {
                    match std::fs::read(&p) {
                        Ok(b) => seeds.push(b),
                        Err(err) => eprintln!("skipping {}: {err}", p.display()),
                    }
                }
            }
        }
        Err(e) => {
            eprintln!("error: cannot read seed directory {}: {e}", dir.display());
            return ExitCode::from(2);
        }
    }
    if seeds.is_empty() {
        eprintln!("error: no *.bas seed blobs in {}", dir.display());
        return ExitCode::from(2);
    }
    let mut m = Mutator::new(seed);
    let mut total = Stats::default();
    let t0 = Instant::now();
    for i in 0..cases {
        let case = m.case(&seeds);
        match catch_unwind(AssertUnwindSafe(|| blob_case(&case))) {
            Ok(s) => total.add(s),
            Err(_) => {
                let _ = std::fs::write("fuzz-blob-crash.bin", &case);
                eprintln!("case {i} broke an invariant; written to fuzz-blob-crash.bin");
                return ExitCode::from(1);
            }
        }
        if (i + 1) % 1_000_000 == 0 {
            eprintln!(
                "{} cases, {:.0} s, {:.0} cases/s",
                i + 1,
                t0.elapsed().as_secs_f64(),
                (i + 1) as f64 / t0.elapsed().as_secs_f64()
            );
        }
    }
    let secs = t0.elapsed().as_secs_f64();
    println!(
        "{cases} cases from {} seeds in {secs:.1} s ({:.0} cases/s): {} loads refused, {} accepted \
         (each checked: validate, re-encode, decide), {} decisions, {} exhaustive policies too large to decide, {} tables accepted (decided through)",
        seeds.len(),
        cases as f64 / secs,
        total.refused,
        total.loaded,
        total.decisions,
        total.slow,
        total.lattices
    );
    ExitCode::SUCCESS
}
