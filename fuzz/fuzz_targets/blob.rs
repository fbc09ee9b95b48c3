//! libFuzzer target: load arbitrary bytes as a blob with three builds' capacities and run
//! whatever loads (see `bas_e2e::fuzz` for the modes and the invariants checked).
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = bas_e2e::fuzz::blob_case(data);
});
