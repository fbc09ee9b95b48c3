//! `bas-train`: train, export, inspect and run binary-action-search controllers.
use std::process::ExitCode;

mod cli;

/// The trainer allocates and frees matrices of a few megabytes every iteration; glibc's
/// allocator maps each afresh (page faults and zeroing), mimalloc keeps them (the README's
/// "Training cost" has the measurement). Arithmetic and results are unchanged.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// mimalloc's `mi_option_purge_delay` (its header's `mi_option_e`; the Rust binding names
/// the options on either side of it, 14 and 16, but not this one).
const MI_OPTION_PURGE_DELAY: libmimalloc_sys::mi_option_t = 15;

fn main() -> ExitCode {
    // Keep freed memory rather than return it to the system after mimalloc's purge delay
    // (a second by default): a learner frees its sample matrices (hundreds of megabytes for
    // the exhaustive baseline) and the next fit asks for as much again, which the kernel
    // would otherwise fault in and zero afresh.
    // The process's peak footprint is the same either way.
    // SAFETY: set before any other thread exists (the option table is not synchronised).
    unsafe { libmimalloc_sys::mi_option_set(MI_OPTION_PURGE_DELAY, -1) };
    match cli::run() {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}
