//! End-to-end tests live in `tests/`; [`fuzz`] is the blob loader's fuzz harness, shared
//! by the libFuzzer target in `fuzz/` and the short run in `cargo test`; [`corrupt`] says
//! which check of the loader must refuse a corrupted blob.
// The harness panics on purpose: a broken invariant is how a fuzzer reports.
#![allow(clippy::panic, clippy::unwrap_used, clippy::expect_used)]

pub mod corrupt;
pub mod fuzz;
