// Build script of every board crate (`boards/build.rs`, included by each crate's own):
// the chip's memory layout, the linker scripts, the embedded policy blob and the control
// period.
//
// - `memory.x` (this crate's, for the chip) goes where cortex-m-rt's `link.x` finds it.
// - The policy: `BAS_POLICY` names a blob made by `bas-train export`; unset, the
//   repository's default pendulum blob `boards/pendulum.bas`. Its header (read by
//   bas-embedded's own `Header::read`) sizes the controller (state variables, action
//   dimensions, weights), and the build refuses a blob whose decision path or kernel the
//   enabled cargo features leave out, naming the features to build with.
// - The control period: `BAS_PERIOD_MS` (default 100, the pendulum's 0.1 s; the blob does
//   not carry its plant's period).
use std::fmt::Write as _;
use std::{env, fs, path::PathBuf, process};

fn fail(msg: &str) -> ! {
    eprintln!("error: {msg}");
    process::exit(1);
}

/// The cargo feature name `f` is enabled in this build.
fn enabled(f: &str) -> bool {
    let var = format!("CARGO_FEATURE_{}", f.to_uppercase().replace('-', "_"));
    env::var_os(var).is_some()
}

fn main() {
    let out = PathBuf::from(env::var("OUT_DIR").unwrap_or_else(|_| fail("no OUT_DIR")));
    let dir = PathBuf::from(
        env::var("CARGO_MANIFEST_DIR").unwrap_or_else(|_| fail("no CARGO_MANIFEST_DIR")),
    );
    println!("cargo:rerun-if-changed=build.rs");
    println!("cargo:rerun-if-changed=memory.x");
    println!("cargo:rerun-if-env-changed=BAS_POLICY");
    println!("cargo:rerun-if-env-changed=BAS_PERIOD_MS");

    // The chip's memory map and the linker scripts (defmt's only with the `defmt` feature).
    fs::copy(dir.join("memory.x"), out.join("memory.x"))
        .unwrap_or_else(|e| fail(&format!("memory.x: {e}")));
    println!("cargo:rustc-link-search={}", out.display());
    println!("cargo:rustc-link-arg-bins=--nmagic");
    println!("cargo:rustc-link-arg-bins=-Tlink.x");
    if enabled("defmt") {
        println!("cargo:rustc-link-arg-bins=-Tdefmt.x");
    }

    let path = env::var_os("BAS_POLICY")
        .filter(|p| !p.is_empty())
        .map(PathBuf::from)
        .unwrap_or_else(|| dir.join("../pendulum.bas"));
    println!("cargo:rerun-if-changed={}", path.display());
    let name = path.display();
    let blob = fs::read(&path).unwrap_or_else(|e| fail(&format!("BAS_POLICY={name}: {e}")));
    // An older format version is written again in the current one (the firmware reads only
    // that one: no decoder of older layouts in its flash).
    let mut buf = vec![0u8; 64 * 1024];
    let blob = bas_embedded::embed::current(&blob, &mut buf)
        .unwrap_or_else(|e| fail(&format!("BAS_POLICY={name}: {e}")))
        .to_vec();
    // The blob's sizes, decision path and features, read by bas-embedded itself.
    let e = bas_embedded::embed::Embedding::of(&blob)
        .unwrap_or_else(|e| fail(&format!("BAS_POLICY={name}: {e}")));
    if let Some(feature) = e.missing_feature(enabled) {
        let mut all: Vec<&str> = e.features.to_vec();
        all.dedup();
        if enabled("defmt") {
            all.insert(0, "defmt");
        }
        fail(&format!(
            "BAS_POLICY={name}: this blob decides by the {:?} path and needs the feature \
             `{feature}` (build with --no-default-features --features {})",
            e.path,
            all.join(",")
        ));
    }

    let period_ms: u32 = match env::var("BAS_PERIOD_MS") {
        Ok(s) => s
            .trim()
            .parse()
            .ok()
            .filter(|p| (1..=6_000).contains(p))
            .unwrap_or_else(|| fail(&format!("BAS_PERIOD_MS={s}: expected 1 to 6000 (ms)"))),
        Err(_) => 100,
    };

    fs::write(out.join("policy.bas"), &blob).unwrap_or_else(|e| fail(&format!("policy.bas: {e}")));
    let mut src = e.source("BoardController", "policy.bas").to_string();
    let _ = writeln!(
        src,
        "/// The control period in milliseconds (`BAS_PERIOD_MS`)."
    );
    let _ = writeln!(src, "pub const PERIOD_MS: u32 = {period_ms};");
    fs::write(out.join("policy.rs"), src).unwrap_or_else(|e| fail(&format!("policy.rs: {e}")));
}
