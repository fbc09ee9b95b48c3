//! `bas-train`: train, export, inspect and run binary-action-search controllers.
use std::process::ExitCode;

mod cli;

/// The trainer allocates and frees matrices of a few megabytes every iteration; glibc's
/// allocator maps each afresh (page faults and zeroing), mimalloc keeps them (the README's
/// "Training cost" has the measurement). Arithmetic and results are unchanged.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> ExitCode {
    match cli::run() {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}
