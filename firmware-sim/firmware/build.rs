//! Build script of the firmware: the board's memory layout and the embedded policy blob.
//!
//! - `memory.x`: from `BAS_MEMORY_X` (a path) if set, else the QEMU board of the target
//!   (thumbv7m: lm3s6965evb, thumbv6m: microbit, thumbv7em: mps2-an386).
//! - The arithmetic: fixed point, or f32 with the feature `arith-f32` (the controller type
//!   the embedding source names; an f32 controller decides every blob by the general search).
//! - The policy: `BAS_POLICY` names a blob made by `bas-train export`. Its header (read by
//!   bas-embedded's own `Header::read`) gives the capacities the firmware is built with
//!   (state variables, action dimensions, weights), so the controller takes no more RAM than
//!   it needs; the build refuses a blob whose decision path or kernel the enabled features
//!   leave out, naming the feature.
use std::{env, fs, path::PathBuf, process};

fn fail(msg: &str) -> ! {
    eprintln!("error: {msg}");
    process::exit(1);
}

fn main() {
    let out = PathBuf::from(env::var("OUT_DIR").unwrap_or_else(|_| fail("no OUT_DIR")));
    let target = env::var("TARGET").unwrap_or_default();
    println!("cargo:rerun-if-changed=build.rs");
    println!("cargo:rerun-if-env-changed=BAS_POLICY");
    println!("cargo:rerun-if-env-changed=BAS_MEMORY_X");

    let memory = match env::var_os("BAS_MEMORY_X") {
        Some(p) => {
            println!("cargo:rerun-if-changed={}", PathBuf::from(&p).display());
            fs::read_to_string(&p).unwrap_or_else(|e| {
                fail(&format!(
                    "BAS_MEMORY_X={}: {e}",
                    PathBuf::from(&p).display()
                ))
            })
        }
        None if target.starts_with("thumbv6m") => {
            // QEMU microbit (nRF51822): 256 KiB flash; QEMU locks up with more than 16 KiB RAM.
            "MEMORY\n{\n  FLASH : ORIGIN = 0x00000000, LENGTH = 256K\n  RAM : ORIGIN = 0x20000000, LENGTH = 16K\n}\n".to_string()
        }
        None if target.starts_with("thumbv7em") => {
            // QEMU mps2-an386 (Cortex-M4F, hw/arm/mps2.c): ZBT SSRAM1, 4 MiB at 0x0, holds the
            // code; ZBT SSRAM 2&3, 4 MiB at 0x20000000, the data. The firmware takes 64 KiB
            // of the latter (the stack is painted and scanned at every run).
            "MEMORY\n{\n  FLASH : ORIGIN = 0x00000000, LENGTH = 4M\n  RAM : ORIGIN = 0x20000000, LENGTH = 64K\n}\n".to_string()
        }
        None => {
            // QEMU lm3s6965evb (LM3S6965): 256 KiB flash, 64 KiB RAM.
            "MEMORY\n{\n  FLASH : ORIGIN = 0x00000000, LENGTH = 256K\n  RAM : ORIGIN = 0x20000000, LENGTH = 64K\n}\n".to_string()
        }
    };
    fs::write(out.join("memory.x"), memory).unwrap_or_else(|e| fail(&format!("memory.x: {e}")));
    // cortex-m-rt's `device` feature: the device's interrupt handlers come from `device.x`;
    // the firmware enables no interrupt, so its vector table stops after the 16 core entries.
    fs::write(out.join("device.x"), "/* no device interrupts */\n")
        .unwrap_or_else(|e| fail(&format!("device.x: {e}")));
    println!("cargo:rustc-link-search={}", out.display());
    println!("cargo:rustc-link-arg-bins=-Tlink.x");

    let Some(path) = env::var_os("BAS_POLICY").map(PathBuf::from) else {
        fail(
            "set BAS_POLICY to a policy blob made by `bas-train export` \
             (e.g. BAS_POLICY=/tmp/x/pendulum.bas cargo build --release), \
             or let `firmware-sim qemu --policy FILE` build the firmware",
        )
    };
    println!("cargo:rerun-if-changed={}", path.display());
    let blob =
        fs::read(&path).unwrap_or_else(|e| fail(&format!("BAS_POLICY={}: {e}", path.display())));
    // An older format version is written again in the current one (the firmware reads only
    // that one: no decoder of older layouts in its flash).
    let mut buf = vec![0u8; 64 * 1024];
    let blob = bas_embedded::embed::current(&blob, &mut buf)
        .unwrap_or_else(|e| fail(&format!("BAS_POLICY={}: {e}", path.display())))
        .to_vec();
    // The blob's sizes, decision path and features, read by bas-embedded itself.
    let e = bas_embedded::embed::Embedding::of(&blob)
        .unwrap_or_else(|e| fail(&format!("BAS_POLICY={}: {e}", path.display())));
    // In f32 (feature `arith-f32`) every blob decides by the general search.
    let e = if env::var_os("CARGO_FEATURE_ARITH_F32").is_some() {
        e.in_f32()
    } else {
        e
    };
    let enabled = |f: &str| {
        let var = format!("CARGO_FEATURE_{}", f.to_uppercase().replace('-', "_"));
        env::var_os(var).is_some()
    };
    if let Some(feature) = e.missing_feature(enabled) {
        fail(&format!(
            "BAS_POLICY={}: this blob decides by the {:?} path and needs the firmware feature \
             `{feature}` (build with --features {feature}, or let `firmware-sim qemu` pick)",
            path.display(),
            e.path
        ));
    }
    fs::write(out.join("policy.bas"), &blob).unwrap_or_else(|e| fail(&format!("policy.bas: {e}")));
    let src = e.source("FwController", "policy.bas").to_string();
    fs::write(out.join("policy.rs"), src).unwrap_or_else(|e| fail(&format!("policy.rs: {e}")));
}
