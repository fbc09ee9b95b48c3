//! What reading a CSV found, as the CLI prints it.
use std::fmt;

use super::snap::SnapReport;

/// What reading and training did.
#[derive(Clone, Debug, PartialEq)]
pub struct Report {
    /// Transitions read.
    pub transitions: usize,
    /// Of which terminal.
    pub terminal: usize,
    /// Episodes (runs of transitions where each state is the previous next state).
    pub episodes: usize,
    /// CSV columns the spec does not use.
    pub ignored_columns: Vec<String>,
    /// Snapping, per action dimension.
    pub snapped: Vec<SnapReport>,
}

impl fmt::Display for Report {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "read {} transitions ({} terminal, {} episodes)",
            self.transitions, self.terminal, self.episodes
        )?;
        if !self.ignored_columns.is_empty() {
            write!(f, "; ignored columns: {}", self.ignored_columns.join(", "))?;
        }
        for s in &self.snapped {
            if s.off_grid == 0 {
                write!(
                    f,
                    "\naction {:?}: every logged value is on the code grid",
                    s.name
                )?;
            } else {
                write!(
                    f,
                    "\naction {:?}: {} of {} logged values were off the code grid and were snapped to the nearest code (largest distance {:.3} code steps = {:.3e}{})",
                    s.name,
                    s.off_grid,
                    self.transitions,
                    s.max_steps,
                    s.max_distance,
                    s.worst_at.as_ref().map(|w| format!(", at {w}")).unwrap_or_default()
                )?;
            }
        }
        Ok(())
    }
}
