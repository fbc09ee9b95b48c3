//! Logged actions onto the code grid: the nearest code, and how far off the values were.
use crate::data::code_value;
use crate::plant::ActionVariable;
use bas_embedded::action::Spacing;

/// A logged action within this fraction of a code step of a grid point counts as on the grid.
pub const ON_GRID: f64 = 1e-6;

/// How the logged actions of one dimension met the code grid.
#[derive(Clone, Debug, PartialEq)]
pub struct SnapReport {
    /// Action name.
    pub name: String,
    /// Logged values more than [`ON_GRID`] code steps from a grid point.
    pub off_grid: usize,
    /// Largest distance to the nearest code, in code steps (≤ 0.5 inside the range).
    pub max_steps: f64,
    /// The same in the action's units.
    pub max_distance: f64,
    /// `file:line:column` of the farthest value.
    pub worst_at: Option<String>,
}

/// A logged action value on the grid of its dimension.
pub(super) struct Snap {
    /// The nearest code.
    pub(super) code: u16,
    /// Distance to the code's value, in the action's units.
    pub(super) distance: f64,
    /// The same in code steps.
    pub(super) steps: f64,
}

/// The nearest code of `x` on the grid of `v`, or `None` if `x` is outside the range by
/// more than half a code step (NaN). A code step is the distance to the neighbouring code
/// on `x`'s side (on an uneven grid steps differ).
pub(super) fn snap(v: &ActionVariable, x: f64) -> Option<Snap> {
    let code = if v.spacing == Spacing::Even {
        // The even grid's own rounding (ties away from zero, as logs were always read).
        let max_code = f64::from(v.max_code());
        let k = ((x - v.min) / ((v.max - v.min) / max_code)).round();
        if !(0.0..=max_code).contains(&k) {
            return None;
        }
        k as u16
    } else {
        v.nearest_code(x)?
    };
    let value = code_value(v, code);
    let up = (code < v.max_code()).then(|| code + 1);
    let down = code.checked_sub(1);
    let neighbour = if x >= value { up.or(down) } else { down.or(up) }?;
    let step = (code_value(v, neighbour) - value).abs();
    let distance = (x - value).abs();
    let steps = distance / step;
    if steps > 0.5 + ON_GRID {
        return None;
    }
    Some(Snap {
        code,
        distance,
        steps,
    })
}

impl SnapReport {
    /// Nothing snapped yet, for the action dimension `name`.
    pub(super) fn new(name: &str) -> SnapReport {
        SnapReport {
            name: name.to_string(),
            off_grid: 0,
            max_steps: 0.0,
            max_distance: 0.0,
            worst_at: None,
        }
    }

    /// Count one logged value; `at` (its `file:line:column`) is asked for only if the value
    /// is the farthest from the grid so far.
    pub(super) fn record(&mut self, s: &Snap, at: impl FnOnce() -> String) {
        if s.steps > ON_GRID {
            self.off_grid += 1;
        }
        if s.steps > self.max_steps {
            self.max_steps = s.steps;
            self.max_distance = s.distance;
            self.worst_at = Some(at());
        }
    }
}

#[cfg(test)]
mod tests {
    use crate::import::fixtures::{read, HEADER};

    #[test]
    fn off_grid_actions_are_snapped_and_counted() {
        let csv = format!(
            "{HEADER},note\n0.1,0.2,50,1,0.1,0.2,0,\"a, b\"\n0.1,0.2,0.1,1,0.1,0.2,1,x\n 0.1 , 0.2 ,-50,1,0.1,0.2,true,y\n"
        );
        let (data, report) = read(&csv).unwrap();
        assert_eq!(data.len(), 3);
        assert_eq!(data[0].codes, vec![255]);
        // 0.1 N is nearest to code 128 (0.196 N): 0.245 code steps away.
        assert_eq!(data[1].codes, vec![128]);
        assert_eq!(data[2].codes, vec![0]);
        assert!(data[2].terminal && data[1].terminal && !data[0].terminal);
        assert_eq!(report.ignored_columns, vec!["note".to_string()]);
        let s = &report.snapped[0];
        assert_eq!(s.off_grid, 1);
        assert!((s.max_steps - 0.245).abs() < 1e-3, "{s:?}");
        assert_eq!(s.worst_at.as_deref(), Some("d.csv:3:9"));
        assert!(report
            .to_string()
            .contains("1 of 3 logged values were off the code grid"));
    }
}
