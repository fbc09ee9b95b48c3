//! The line format of `bas-train act` (and of `firmware-sim qemu --trace`): one state per
//! line in, one answer per line out.
//!
//! A state line is numbers separated by spaces and/or commas, in the plant's units and
//! order. Every number Rust's `f64` parser reads is a reading, the non-finite ones included
//! (`NaN`, `nan`, `inf`, `-inf`, `infinity`, `1e400`, ...): the controller converts them by
//! the firmware's rule (saturation, NaN reads as 0; see `bas_embedded::num::input_from_f64`).
//! Only a field that is not a number, or a line with the wrong count, is an error.
//!
//! An answer line is the codes, then the physical values with 6 decimals, separated by
//! spaces.
use std::io::{BufRead, Write};
use std::path::Path;

use anyhow::{bail, Context, Result};
use bas_embedded::AnyController;

use rand_chacha::ChaCha8Rng;

use crate::eval::{codes_to_values, decide_codes};
use crate::explore::explore_codes;

/// What `bas-train act` does: for every line of `input`, the answer of the blob's policy
/// (decided as the firmware decides, by [`AnyController::decide`]), or
/// `error line N: ...` for a line that is not `state_len` numbers. Flushes after every line
/// (an external simulator waits for each answer). `Ok(false)` if any line was bad.
///
/// With `explore`, every answer is an exploring one ([`crate::explore`]): with probability ε
/// a random child at each level of the search, and a line whose action is not the
/// firmware's ends with the word `explored`, so that a log of the answers records it.
pub fn act(
    controller: &AnyController<'_>,
    input: impl BufRead,
    mut out: impl Write,
    mut explore: Option<Explore>,
) -> Result<bool> {
    let n = controller.state_len();
    let mut all_good = true;
    for (i, line) in input.lines().enumerate() {
        let line = line.context("cannot read the input")?;
        let reply = parse_state(&line, n)
            .map_err(anyhow::Error::msg)
            .and_then(|s| match explore.as_mut() {
                None => Ok((decide_codes(controller, &s)?, false)),
                Some(e) => explore_codes(controller, &s, e.epsilon, &mut e.rng),
            })
            .map(|(codes, explored)| {
                let a = answer_line(controller, &codes);
                if explored {
                    a + " explored"
                } else {
                    a
                }
            });
        match reply {
            Ok(answer) => writeln!(out, "{answer}")?,
            Err(e) => {
                all_good = false;
                writeln!(out, "error line {}: {e}", i + 1)?;
            }
        }
        out.flush()?;
    }
    Ok(all_good)
}

/// `act`'s exploration: the probability of a random child at each level, and the seeded
/// stream it draws from.
pub struct Explore {
    /// ε, 0 to 1.
    pub epsilon: f64,
    /// The random stream (the same seed gives the same answers).
    pub rng: ChaCha8Rng,
}

/// Parse one state line: `expected` numbers separated by spaces and/or commas. The error
/// says which field is not a number, or how many numbers the line has.
pub fn parse_state(line: &str, expected: usize) -> std::result::Result<Vec<f64>, String> {
    let fields: Vec<&str> = line
        .split(|c: char| c == ',' || c.is_whitespace())
        .filter(|f| !f.is_empty())
        .collect();
    if fields.len() != expected {
        return Err(format!("expected {expected} numbers, got {}", fields.len()));
    }
    fields
        .iter()
        .enumerate()
        .map(|(i, f)| {
            f.parse::<f64>()
                .map_err(|_| format!("field {}: {f:?} is not a number", i + 1))
        })
        .collect()
}

/// Every state of a file in the format of [`parse_state`], one per line; the first bad line
/// is an error naming `file:line` and the field.
pub fn read_states(path: &Path, expected: usize) -> Result<Vec<Vec<f64>>> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read the trace {}", path.display()))?;
    let states = text
        .lines()
        .enumerate()
        .map(|(i, line)| {
            parse_state(line, expected)
                .map_err(|e| anyhow::anyhow!("{}:{}: {e}", path.display(), i + 1))
        })
        .collect::<Result<Vec<_>>>()?;
    if states.is_empty() {
        bail!("{}: no states in the trace", path.display());
    }
    Ok(states)
}

/// The answer line of a decision: the codes, then their physical values with 6 decimals.
pub fn answer_line(controller: &AnyController<'_>, codes: &[u16]) -> String {
    let codes_text: Vec<String> = codes.iter().map(u16::to_string).collect();
    let values: Vec<String> = codes_to_values(controller, codes)
        .iter()
        .map(|v| format!("{v:.6}"))
        .collect();
    format!("{} {}", codes_text.join(" "), values.join(" "))
}

#[cfg(test)]
mod tests {
    use super::parse_state;

    #[test]
    fn state_lines_parse_or_say_why() {
        assert_eq!(parse_state("0.1 -0.2", 2), Ok(vec![0.1, -0.2]));
        assert_eq!(parse_state(" 0.1, -0.2 ", 2), Ok(vec![0.1, -0.2]));
        assert_eq!(parse_state("0.1,,-0.2", 2), Ok(vec![0.1, -0.2]));
        assert!(parse_state("0.1", 2)
            .unwrap_err()
            .contains("expected 2 numbers, got 1"));
        assert!(parse_state("0.1 x", 2).unwrap_err().contains("field 2"));
        assert!(parse_state("", 2).unwrap_err().contains("got 0"));
        assert!(parse_state("0x10 1", 2).unwrap_err().contains("field 1"));
    }

    #[test]
    fn non_finite_readings_are_readings() {
        let s = parse_state("NaN nan -inf inf infinity 1e308 -1e308 5e-324 1e400", 9).unwrap();
        assert!(s[0].is_nan() && s[1].is_nan());
        assert_eq!(s[2], f64::NEG_INFINITY);
        assert_eq!(s[3], f64::INFINITY);
        assert_eq!(s[4], f64::INFINITY);
        assert_eq!(&s[5..8], &[1e308, -1e308, 5e-324]);
        assert_eq!(s[8], f64::INFINITY);
    }
}
