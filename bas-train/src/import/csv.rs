//! Reading the CSV of transitions, every problem located at `file:line:column`.
use std::path::Path;

use anyhow::{anyhow, bail, Result};

use super::report::Report;
use super::snap::{snap, SnapReport};
use super::spec::PlantSpec;
use crate::data::Transition;

/// At most this many problems are listed in one error.
const MAX_LISTED: usize = 10;

/// One field of a CSV line: its text and 1-based column (in characters).
struct Field {
    text: String,
    column: usize,
}

/// Split one CSV line at commas; double-quoted fields may hold commas and `""`.
fn split_line(line: &str) -> std::result::Result<Vec<Field>, (usize, String)> {
    let mut out = Vec::new();
    let chars: Vec<char> = line.chars().collect();
    let mut i = 0;
    loop {
        let start = i;
        let mut text = String::new();
        // Leading blanks, then maybe a quoted field.
        let mut j = i;
        while j < chars.len() && (chars[j] == ' ' || chars[j] == '\t') {
            j += 1;
        }
        if j < chars.len() && chars[j] == '"' {
            j += 1;
            loop {
                match chars.get(j) {
                    None => {
                        return Err((
                            start + 1,
                            "expected a closing double quote before the end of the line".into(),
                        ))
                    }
                    Some('"') if chars.get(j + 1) == Some(&'"') => {
                        text.push('"');
                        j += 2;
                    }
                    Some('"') => {
                        j += 1;
                        break;
                    }
                    Some(c) => {
                        text.push(*c);
                        j += 1;
                    }
                }
            }
            while j < chars.len() && (chars[j] == ' ' || chars[j] == '\t') {
                j += 1;
            }
            if j < chars.len() && chars[j] != ',' {
                return Err((
                    j + 1,
                    format!(
                        "expected a comma after the quoted field, found {:?}",
                        chars[j]
                    ),
                ));
            }
            i = j;
        } else {
            while i < chars.len() && chars[i] != ',' {
                text.push(chars[i]);
                i += 1;
            }
            text = text.trim().to_string();
        }
        out.push(Field {
            text,
            column: start + 1,
        });
        if i >= chars.len() {
            return Ok(out);
        }
        i += 1; // the comma
    }
}

/// Where each value of a transition comes from in the CSV.
struct Layout {
    state: Vec<usize>,
    action: Vec<usize>,
    reward: usize,
    next: Vec<usize>,
    terminal: usize,
}

fn column_of(
    header: &[Field],
    name: &str,
    what: &str,
    path: &Path,
) -> std::result::Result<usize, String> {
    header.iter().position(|f| f.text == name).ok_or_else(|| {
        let found: Vec<&str> = header.iter().map(|f| f.text.as_str()).collect();
        format!(
            "{}:1:1: expected a column {name:?} ({what}) in the header, found: {}",
            path.display(),
            found.join(", ")
        )
    })
}

fn parse_number(f: &Field, name: &str) -> std::result::Result<f64, String> {
    if f.text.is_empty() {
        return Err(format!(
            "column {name:?}: expected a number, the value is missing"
        ));
    }
    let x: f64 = f
        .text
        .parse()
        .map_err(|_| format!("column {name:?}: expected a number, found {:?}", f.text))?;
    if x.is_nan() {
        return Err(format!("column {name:?}: expected a number, found NaN"));
    }
    if x.is_infinite() {
        return Err(format!(
            "column {name:?}: expected a finite number, found {:?}",
            f.text
        ));
    }
    Ok(x)
}

fn parse_flag(f: &Field, name: &str) -> std::result::Result<bool, String> {
    match f.text.to_ascii_lowercase().as_str() {
        "1" | "true" => Ok(true),
        "0" | "false" => Ok(false),
        "" => Err(format!(
            "column {name:?}: expected a terminal flag (0, 1, true or false), the value is missing"
        )),
        other => Err(format!(
            "column {name:?}: expected a terminal flag (0, 1, true or false), found {other:?}"
        )),
    }
}

/// Problems found while reading, listed together.
struct Problems {
    list: Vec<String>,
    total: usize,
}

impl Problems {
    fn push(&mut self, p: String) {
        self.total += 1;
        if self.list.len() < MAX_LISTED {
            self.list.push(p);
        }
    }
    fn into_result(self) -> Result<()> {
        if self.total == 0 {
            return Ok(());
        }
        let mut msg = self.list.join("\n");
        if self.total > self.list.len() {
            msg.push_str(&format!(
                "\n… and {} more problems",
                self.total - self.list.len()
            ));
        }
        Err(anyhow!(msg))
    }
}

/// Read the transitions of a CSV `text` (named `path` in errors) as `spec` describes them.
pub fn read_transitions(
    text: &str,
    path: &Path,
    spec: &PlantSpec,
) -> Result<(Vec<Transition>, Report)> {
    // A byte-order mark (spreadsheets write one) is not part of the first column's name.
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut lines = text.split('\n').enumerate().map(|(i, l)| {
        let l = l.strip_suffix('\r').unwrap_or(l);
        (i + 1, l)
    });
    let at = |line: usize, col: usize, msg: &str| format!("{}:{line}:{col}: {msg}", path.display());
    // The header is the first line that is not blank or a comment.
    let (header_line, header) = loop {
        match lines.next() {
            None => bail!(
                "{}:1:1: expected a header row naming the columns, the file is empty",
                path.display()
            ),
            Some((_, l)) if l.trim().is_empty() || l.trim_start().starts_with('#') => continue,
            Some((n, l)) => break (n, split_line(l).map_err(|(c, m)| anyhow!(at(n, c, &m)))?),
        }
    };
    let fix_line = |e: String| {
        // column_of reports line 1; the header may be further down.
        e.replacen(":1:1:", &format!(":{header_line}:1:"), 1)
    };
    for (i, f) in header.iter().enumerate() {
        if f.text.is_empty() {
            bail!(at(
                header_line,
                f.column,
                "expected a column name, found an empty one"
            ));
        }
        if header[..i].iter().any(|g| g.text == f.text) {
            bail!(at(
                header_line,
                f.column,
                &format!("column {:?} appears twice in the header", f.text)
            ));
        }
    }
    let states = spec.state.get_ref();
    let actions = spec.action.get_ref();
    let col = |name: &str, what: String| {
        column_of(&header, name, &what, path).map_err(|e| anyhow!(fix_line(e)))
    };
    let layout = Layout {
        state: states
            .iter()
            .map(|s| col(&s.column, format!("state variable {:?}", s.name)))
            .collect::<Result<_>>()?,
        action: actions
            .iter()
            .map(|a| col(&a.column, format!("action {:?}", a.name)))
            .collect::<Result<_>>()?,
        reward: col(&spec.columns.reward, "the reward".into())?,
        next: states
            .iter()
            .map(|s| col(&s.next_column(), format!("next state of {:?}", s.name)))
            .collect::<Result<_>>()?,
        terminal: col(&spec.columns.terminal, "the terminal flag".into())?,
    };
    let used: Vec<usize> = layout
        .state
        .iter()
        .chain(&layout.action)
        .chain(&layout.next)
        .copied()
        .chain([layout.reward, layout.terminal])
        .collect();
    let ignored_columns = header
        .iter()
        .enumerate()
        .filter(|(i, _)| !used.contains(i))
        .map(|(_, f)| f.text.clone())
        .collect();
    let vars = spec.action_variables();
    let mut snapped: Vec<SnapReport> = actions.iter().map(|a| SnapReport::new(&a.name)).collect();
    let mut problems = Problems {
        list: Vec::new(),
        total: 0,
    };
    let mut data = Vec::new();
    for (n, line) in lines {
        if line.trim().is_empty() || line.trim_start().starts_with('#') {
            continue;
        }
        let fields = match split_line(line) {
            Ok(f) => f,
            Err((c, m)) => {
                problems.push(at(n, c, &m));
                continue;
            }
        };
        if fields.len() != header.len() {
            let c = if fields.len() > header.len() {
                fields[header.len()].column
            } else {
                line.chars().count() + 1
            };
            problems.push(at(
                n,
                c,
                &format!(
                    "expected {} fields (as in the header), found {}",
                    header.len(),
                    fields.len()
                ),
            ));
            continue;
        }
        let mut ok = true;
        let mut num = |i: usize| match parse_number(&fields[i], &header[i].text) {
            Ok(x) => x,
            Err(m) => {
                problems.push(at(n, fields[i].column, &m));
                ok = false;
                f64::NAN
            }
        };
        let state: Vec<f64> = layout.state.iter().map(|&i| num(i)).collect();
        let values: Vec<f64> = layout.action.iter().map(|&i| num(i)).collect();
        let reward = num(layout.reward);
        let next: Vec<f64> = layout.next.iter().map(|&i| num(i)).collect();
        let terminal = match parse_flag(&fields[layout.terminal], &header[layout.terminal].text) {
            Ok(t) => t,
            Err(m) => {
                problems.push(at(n, fields[layout.terminal].column, &m));
                ok = false;
                false
            }
        };
        let mut codes = Vec::with_capacity(vars.len());
        for ((j, v), &x) in vars.iter().enumerate().zip(&values) {
            if x.is_nan() {
                continue; // already reported
            }
            let f = &fields[layout.action[j]];
            let Some(s) = snap(v, x) else {
                problems.push(at(
                    n,
                    f.column,
                    &format!(
                        "column {:?}: expected an action in [{}, {}] (the spec's range for {:?}), found {x}",
                        header[layout.action[j]].text, v.min, v.max, v.name
                    ),
                ));
                ok = false;
                continue;
            };
            snapped[j].record(&s, || {
                at(n, f.column, "").trim_end_matches(": ").to_string()
            });
            codes.push(s.code);
        }
        if ok {
            data.push(Transition {
                state,
                codes,
                reward,
                next,
                terminal,
            });
        }
    }
    problems.into_result()?;
    if data.is_empty() {
        bail!(
            "{}:{}:1: expected transitions after the header, found none",
            path.display(),
            header_line + 1
        );
    }
    let episodes = data
        .iter()
        .enumerate()
        .filter(|(i, t)| {
            *i == 0 || {
                let prev = &data[i - 1];
                prev.terminal || prev.next != t.state
            }
        })
        .count();
    let report = Report {
        transitions: data.len(),
        terminal: data.iter().filter(|t| t.terminal).count(),
        episodes,
        ignored_columns,
        snapped,
    };
    Ok((data, report))
}

#[cfg(test)]
mod tests {
    use crate::import::fixtures::{read, HEADER};

    #[test]
    fn csv_errors_have_locations() {
        let e = format!(
            "{:#}",
            read(&format!(
                "{HEADER}\n0.1,0.2,50,1,0.1,0.2,0\n0.1,x,50,1,0.1,0.2,0\n"
            ))
            .unwrap_err()
        );
        assert_eq!(
            e,
            "d.csv:3:5: column \"theta_dot\": expected a number, found \"x\""
        );
        let e = format!(
            "{:#}",
            read(&format!("{HEADER}\n0.1,,50,1,0.1,0.2,0\n")).unwrap_err()
        );
        assert_eq!(
            e,
            "d.csv:2:5: column \"theta_dot\": expected a number, the value is missing"
        );
        let e = format!(
            "{:#}",
            read(&format!("{HEADER}\n0.1,NaN,50,1,0.1,0.2,0\n")).unwrap_err()
        );
        assert_eq!(
            e,
            "d.csv:2:5: column \"theta_dot\": expected a number, found NaN"
        );
        let e = format!(
            "{:#}",
            read(&format!("{HEADER}\n0.1,0.2,50,1,0.1,0.2\n")).unwrap_err()
        );
        assert_eq!(
            e,
            "d.csv:2:21: expected 7 fields (as in the header), found 6"
        );
        let e = format!(
            "{:#}",
            read(&format!("{HEADER}\n0.1,0.2,50,1,0.1,0.2,maybe\n")).unwrap_err()
        );
        assert!(
            e.starts_with("d.csv:2:22: column \"terminal\": expected a terminal flag"),
            "{e}"
        );
        let e = format!(
            "{:#}",
            read(&format!("{HEADER}\n0.1,0.2,60,1,0.1,0.2,0\n")).unwrap_err()
        );
        assert!(
            e.starts_with("d.csv:2:9: column \"force\": expected an action in [-50, 50]"),
            "{e}"
        );
        let e = format!("{:#}", read("theta,force\n1,2\n").unwrap_err());
        assert!(e.starts_with("d.csv:1:1: expected a column \"theta_dot\" (state variable \"theta_dot [rad/s]\") in the header, found: theta, force"), "{e}");
        let e = format!("{:#}", read(&format!("{HEADER}\n")).unwrap_err());
        assert_eq!(
            e,
            "d.csv:2:1: expected transitions after the header, found none"
        );
        let e = format!("{:#}", read("").unwrap_err());
        assert!(e.starts_with("d.csv:1:1: expected a header row"), "{e}");
        // Every bad line is listed, up to ten, then counted.
        let bad: String = (0..15).map(|_| "0.1,0.2,50,1,0.1,inf,0\n").collect();
        let e = format!("{:#}", read(&format!("{HEADER}\n{bad}")).unwrap_err());
        assert!(e.contains("d.csv:11:") && !e.contains("d.csv:12:"), "{e}");
        assert!(e.ends_with("… and 5 more problems"), "{e}");
        assert!(e.contains("expected a finite number, found \"inf\""), "{e}");
    }
}
