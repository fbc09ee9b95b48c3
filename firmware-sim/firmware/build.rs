//! Build script of the firmware: the board's memory layout and the embedded policy blob.
//!
//! - `memory.x`: from `BAS_MEMORY_X` (a path) if set, else the QEMU board of the target
//!   (thumbv7m: lm3s6965evb, thumbv6m: microbit).
//! - The policy: `BAS_POLICY` names a blob made by `bas-train export`. Its header gives the
//!   capacities the firmware is built with (state variables, action dimensions, weights),
//!   so the decoded policy takes no more RAM than it needs.
use std::fmt::Write as _;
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
    if blob.len() < 20 || &blob[0..4] != b"BASC" {
        fail(&format!(
            "BAS_POLICY={}: not a policy blob (no BASC header)",
            path.display()
        ));
    }
    let state_len = usize::from(blob[6]);
    let dims = usize::from(blob[7]);
    let weights = usize::from(u16::from_le_bytes([blob[8], blob[9]]));
    // Header bytes 10..12: the trailer's length (lattice tables of the Gaussian fast path).
    let trailer_len = usize::from(u16::from_le_bytes([blob[10], blob[11]]));
    let has_lattice = trailer_len != 0;
    // Node tables for every level (one dimension): its factor table's length K, at trailer
    // bytes 10..12, is 0 (see bas_embedded::separable). The loader checks it again.
    let payload_len = u32::from_le_bytes([blob[12], blob[13], blob[14], blob[15]]) as usize;
    let trailer_at = 16 + payload_len;
    let all_tabled = has_lattice
        && dims == 1
        && blob
            .get(trailer_at + 10..trailer_at + 12)
            .is_some_and(|k| k == [0, 0]);
    if state_len == 0 || dims == 0 || weights == 0 {
        fail(&format!(
            "BAS_POLICY={}: empty header counts",
            path.display()
        ));
    }
    fs::write(out.join("policy.bas"), &blob).unwrap_or_else(|e| fail(&format!("policy.bas: {e}")));
    let mut src = String::new();
    let _ = writeln!(src, "/// State variables of the embedded policy.");
    let _ = writeln!(src, "pub const STATE_LEN: usize = {state_len};");
    let _ = writeln!(src, "/// Action dimensions of the embedded policy.");
    let _ = writeln!(src, "pub const DIMS: usize = {dims};");
    let _ = writeln!(src, "/// Weights of the embedded policy.");
    let _ = writeln!(src, "pub const WEIGHTS: usize = {weights};");
    let _ = writeln!(
        src,
        "/// Whether the blob carries lattice tables (else the fast path is not linked)."
    );
    let _ = writeln!(src, "pub const HAS_LATTICE: bool = {has_lattice};");
    let _ = writeln!(
        src,
        "/// Whether its node tables cover every level (then only that decision path is linked)."
    );
    let _ = writeln!(src, "pub const ALL_TABLED: bool = {all_tabled};");
    let _ = writeln!(src, "/// The policy type, sized exactly for the blob.");
    let _ = writeln!(
        src,
        "pub type FwPolicy = bas_embedded::Policy<bas_embedded::Fixed, STATE_LEN, DIMS, WEIGHTS>;"
    );
    let _ = writeln!(src, "/// The blob, in flash, 4-byte aligned.");
    let _ = writeln!(
        src,
        "pub static BLOB: &crate::Aligned<[u8; {}]> = &crate::Aligned(*include_bytes!(concat!(env!(\"OUT_DIR\"), \"/policy.bas\")));",
        blob.len()
    );
    fs::write(out.join("policy.rs"), src).unwrap_or_else(|e| fail(&format!("policy.rs: {e}")));
}
