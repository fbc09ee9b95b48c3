//! What the firmware prints, parsed; SysTick ticks turned into instructions.

use anyhow::{bail, Result};

/// What the firmware printed.
#[derive(Debug, Default)]
pub(super) struct FirmwareOutput {
    pub(super) cal: Vec<u64>,
    pub(super) load_ticks: u64,
    pub(super) decisions: Vec<(Vec<u16>, u16, u64)>,
    pub(super) stack: u64,
    pub(super) stack_decide: u64,
    pub(super) end: Option<usize>,
}

pub(super) fn parse_output(text: &str, dims: usize) -> Result<FirmwareOutput> {
    let mut out = FirmwareOutput::default();
    for line in text.lines() {
        let mut f = line.split_whitespace();
        let tag = f.next().unwrap_or("");
        // Numbers in hexadecimal (the firmware links no division routine to print decimal).
        let nums: Vec<u64> = f.filter_map(|x| u64::from_str_radix(x, 16).ok()).collect();
        match tag {
            "cal" if nums.len() == 4 => out.cal = nums,
            "load" if nums.len() == 1 => out.load_ticks = nums[0],
            "d" if nums.len() == dims + 2 => out.decisions.push((
                nums[..dims].iter().map(|&c| c as u16).collect(),
                nums[dims] as u16,
                nums[dims + 1],
            )),
            "mem" if nums.len() == 2 => {
                out.stack = nums[0];
                out.stack_decide = nums[1];
            }
            "end" if nums.len() == 1 => out.end = Some(nums[0] as usize),
            "err" => bail!("the firmware reported an error: {line}"),
            _ => {}
        }
    }
    if out.cal.len() != 4 {
        bail!("the firmware printed no calibration line; its output:\n{text}");
    }
    Ok(out)
}

/// Ticks per instruction: the calibration's ratio, snapped to the board's known SysTick clock
/// `clock_hz` (each instruction is 1.024 µs of virtual time with `-icount shift=10`) when it
/// is within 0.1 % of it, else to a whole-kHz clock when within 0.1 % of one, so that every
/// count is exact. (The spin loops' ratio is a few instructions in 10^5 off under QEMU: on a
/// 25 MHz core that is nearer 25,001 kHz than 25,000, hence the known clock.)
pub(super) fn ticks_per_instruction(cal: &[u64], clock_hz: Option<u64>) -> Result<f64> {
    let (short, long, instr) = (cal[1] as f64, cal[2] as f64, cal[3] as f64);
    if long <= short || instr <= 0.0 {
        bail!("the firmware's calibration is inconsistent: {cal:?}");
    }
    let raw = (long - short) / instr;
    if let Some(hz) = clock_hz {
        let known = hz as f64 * 1.024e-6;
        if (known - raw).abs() < raw * 1e-3 {
            return Ok(known);
        }
    }
    let khz = (raw / 1.024e-3).round();
    let snapped = khz * 1.024e-3;
    Ok(if (snapped - raw).abs() < raw * 1e-3 {
        snapped
    } else {
        raw
    })
}
