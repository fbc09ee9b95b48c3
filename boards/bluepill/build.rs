//! Build script of a board crate (identical in every `boards/*/` crate; `./test.sh` checks):
//! the chip's memory layout, the linker scripts, the embedded policy blob and the control
//! period.
//!
//! - `memory.x` (this crate's, for the chip) goes where cortex-m-rt's `link.x` finds it.
//! - The policy: `BAS_POLICY` names a blob made by `bas-train export`; unset, the
//!   repository's default pendulum blob `boards/pendulum.bas`. Its header (read by
//!   bas-embedded's own `Header::read`) sizes the controller (state variables, action
//!   dimensions, weights), and the build refuses a blob whose decision path or kernel the
//!   enabled cargo features leave out, naming the features to build with.
//! - The control period: `BAS_PERIOD_MS` (default 100, the pendulum's 0.1 s; the blob does
//!   not carry its plant's period).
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
    let header = bas_embedded::blob::Header::read(&blob)
        .unwrap_or_else(|e| fail(&format!("BAS_POLICY={name}: {e}")));
    let controller = bas_embedded::AnyController::from_blob(&blob)
        .unwrap_or_else(|e| fail(&format!("BAS_POLICY={name}: {e}")));
    // The features this blob needs: its decision path's and its kernel's (or polynomials').
    let kernel = match controller.policy().features() {
        bas_embedded::Features::Rbf {
            kernel: bas_embedded::Kernel::Thesis,
            ..
        } => "kernel-thesis",
        bas_embedded::Features::Rbf { .. } => "kernel-gaussian",
        bas_embedded::Features::Poly { .. } => "poly",
    };
    let mut needed = vec![controller.path().cargo_feature(), kernel];
    needed.dedup();
    let missing: Vec<&str> = needed.iter().copied().filter(|f| !enabled(f)).collect();
    if !missing.is_empty() {
        let mut all = needed.clone();
        if enabled("defmt") {
            all.insert(0, "defmt");
        }
        fail(&format!(
            "BAS_POLICY={name}: this blob decides by the {:?} path and needs the feature(s) {} \
             (build with --no-default-features --features {})",
            controller.path(),
            missing.join(", "),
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
    let mut src = String::new();
    let _ = writeln!(src, "/// State variables of the embedded policy.");
    let _ = writeln!(src, "pub const STATE_LEN: usize = {};", header.state_len);
    let _ = writeln!(src, "/// Action dimensions of the embedded policy.");
    let _ = writeln!(src, "pub const DIMS: usize = {};", header.action_dims);
    let _ = writeln!(src, "/// Weights of the embedded policy.");
    let _ = writeln!(src, "pub const WEIGHTS: usize = {};", header.weights);
    let _ = writeln!(
        src,
        "/// The control period in milliseconds (`BAS_PERIOD_MS`)."
    );
    let _ = writeln!(src, "pub const PERIOD_MS: u32 = {period_ms};");
    let _ = writeln!(src, "/// The controller type, sized exactly for the blob.");
    let _ = writeln!(
        src,
        "pub type BoardController = bas_embedded::Controller<'static, STATE_LEN, DIMS, WEIGHTS>;"
    );
    let _ = writeln!(src, "/// The blob, in flash, 4-byte aligned.");
    let _ = writeln!(
        src,
        "pub static BLOB: &crate::Aligned<[u8; {}]> = &crate::Aligned(*include_bytes!(concat!(env!(\"OUT_DIR\"), \"/policy.bas\")));",
        blob.len()
    );
    fs::write(out.join("policy.rs"), src).unwrap_or_else(|e| fail(&format!("policy.rs: {e}")));
}
