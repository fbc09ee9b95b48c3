//! Running an ELF under qemu-system-arm with semihosting, with a timeout.
use std::io::Read;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Context, Result};

use super::*;

/// Run QEMU on `elf` in `dir` (which holds `trace.bin`); returns its standard output.
pub(super) fn run_qemu(
    elf: &Path,
    dir: &Path,
    target: Target,
    timeout: Duration,
) -> Result<String> {
    let (machine, cpu) = target.machine();
    let mut child = Command::new("qemu-system-arm")
        .current_dir(dir)
        .args(["-cpu", cpu, "-machine", machine, "-nographic"])
        .args(["-semihosting-config", "enable=on,target=native"])
        .args(["-icount", "shift=10", "-monitor", "none", "-serial", "none"])
        .arg("-kernel")
        .arg(elf)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .context("cannot start qemu-system-arm")?;
    let mut stdout = child
        .stdout
        .take()
        .ok_or_else(|| anyhow!("no QEMU stdout"))?;
    let reader = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = stdout.read_to_string(&mut s);
        s
    });
    let start = Instant::now();
    let status = loop {
        if let Some(st) = child.try_wait()? {
            break st;
        }
        if start.elapsed() > timeout {
            let _ = child.kill();
            let _ = child.wait();
            bail!("QEMU did not finish within {} s", timeout.as_secs());
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let text = reader.join().unwrap_or_default();
    if !status.success() {
        let mut err = String::new();
        if let Some(mut e) = child.stderr.take() {
            let _ = e.read_to_string(&mut err);
        }
        bail!(
            "QEMU exited with {status}; the firmware printed:\n{}\n{err}",
            text.lines().rev().take(5).collect::<Vec<_>>().join("\n")
        );
    }
    Ok(text)
}
