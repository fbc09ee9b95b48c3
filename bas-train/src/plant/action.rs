//! A plant's action variables: range, number of levels, and how the levels lie (evenly, a
//! named spacing, or listed values).
use bas_embedded::action::{spaced_value, Dimension, Spacing, MAX_LEVELS, MIN_LEVELS};

/// One action variable of a plant: its name, physical range, number of levels and their
/// spacing.
///
/// Models written before levels existed give `bits` (2^bits levels); they still read.
/// Listed values (`values`, with `spacing = "listed"`) set the levels and the range: `min`
/// is the first value and `max` the last.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(try_from = "ActionVariableRecord")]
pub struct ActionVariable {
    /// Name with unit, e.g. `"force \[N\]"`.
    pub name: String,
    /// Smallest value (code 0).
    pub min: f64,
    /// Largest value (code `levels - 1`).
    pub max: f64,
    /// Number of values, codes 0 … levels − 1 (the thesis uses 256).
    pub levels: u32,
    /// How the values lie between `min` and `max`.
    #[serde(default, skip_serializing_if = "is_even")]
    pub spacing: Spacing,
    /// The values, for [`Spacing::Listed`] (empty otherwise).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub values: Vec<f64>,
}

fn is_even(s: &Spacing) -> bool {
    *s == Spacing::Even
}

/// An action variable as a model file spells it: `levels`, or the older `bits`; or the
/// listed `values`.
#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct ActionVariableRecord {
    name: String,
    min: f64,
    max: f64,
    #[serde(default)]
    levels: Option<u32>,
    #[serde(default)]
    bits: Option<u8>,
    #[serde(default)]
    spacing: Spacing,
    #[serde(default)]
    values: Vec<f64>,
}

impl TryFrom<ActionVariableRecord> for ActionVariable {
    type Error = String;
    fn try_from(r: ActionVariableRecord) -> Result<Self, String> {
        let name = r.name;
        let at = |e: String| format!("action {name:?}: {e}");
        if r.spacing == Spacing::Listed || !r.values.is_empty() {
            let v = ActionVariable::listed(&name, r.values).map_err(|e| at(e.message))?;
            if r.spacing != Spacing::Listed || (v.min, v.max) != (r.min, r.max) {
                return Err(at("listed values disagree with spacing, min or max".into()));
            }
            return Ok(v);
        }
        let levels = levels_of(r.levels, r.bits).map_err(|e| at(e.to_string()))?;
        Ok(ActionVariable {
            spacing: r.spacing,
            ..ActionVariable::new(&name, r.min, r.max, levels)
        })
    }
}

/// Why an action variable's `levels` (or older `bits`) do not give a number of levels.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum LevelsError {
    /// `levels` out of range (the message says how).
    Levels(String),
    /// `bits` out of 1 to 16.
    Bits(u8),
    /// Both given.
    Both,
    /// Neither given.
    Missing,
}

impl std::fmt::Display for LevelsError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            LevelsError::Levels(e) => f.write_str(e),
            LevelsError::Bits(b) => write!(f, "bits: expected 1 to 16, found {b}"),
            LevelsError::Both => f.write_str("give `levels` or `bits`, not both"),
            LevelsError::Missing => f.write_str("missing `levels = N` (2 to 65536)"),
        }
    }
}

/// The number of levels an action variable's `levels` or older `bits` (2^bits) give: the
/// one rule of model files and plant specs.
pub fn levels_of(levels: Option<u32>, bits: Option<u8>) -> Result<u32, LevelsError> {
    match (levels, bits) {
        (Some(n), None) => check_levels(n).map(|()| n).map_err(LevelsError::Levels),
        (None, Some(b)) if (1..=16).contains(&b) => Ok(1u32 << b),
        (None, Some(b)) => Err(LevelsError::Bits(b)),
        (Some(_), Some(_)) => Err(LevelsError::Both),
        (None, None) => Err(LevelsError::Missing),
    }
}

/// Refuse a number of levels the search cannot take (2 to 65,536).
pub fn check_levels(levels: u32) -> Result<(), String> {
    if (MIN_LEVELS..=MAX_LEVELS).contains(&levels) {
        Ok(())
    } else {
        Err(format!(
            "levels: expected {MIN_LEVELS} to {MAX_LEVELS}, found {levels}"
        ))
    }
}

/// Why listed values were refused: the message, and the entry (0-based) it is about.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ValuesError {
    /// The offending entry, when one is.
    pub entry: Option<usize>,
    /// What is wrong, e.g. "values: not strictly increasing: entry 2 (1) after 2".
    pub message: String,
}

impl std::fmt::Display for ValuesError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.message)
    }
}

/// Refuse listed values the search cannot take: 2 to 65,536 of them, finite, within
/// ±1e30 (the blob keeps values in f32), strictly increasing, and still distinct in f32.
pub fn check_values(values: &[f64]) -> Result<(), ValuesError> {
    let n = values.len();
    let err = |entry, message| Err(ValuesError { entry, message });
    if !(MIN_LEVELS as usize..=MAX_LEVELS as usize).contains(&n) {
        return err(
            None,
            format!("values: expected {MIN_LEVELS} to {MAX_LEVELS} values, found {n}"),
        );
    }
    for (i, &v) in values.iter().enumerate() {
        if !v.is_finite() || v.abs() > 1e30 {
            return err(
                Some(i),
                format!("values: entry {i} is {v}, not a finite number within ±1e30"),
            );
        }
        if i > 0 {
            let u = values[i - 1];
            if v <= u {
                return err(
                    Some(i),
                    format!("values: not strictly increasing: entry {i} ({v}) after {u}"),
                );
            }
            if v as f32 <= u as f32 {
                return err(
                    Some(i),
                    format!(
                        "values: entries {} and {i} ({u} and {v}) are the same in the blob's f32",
                        i - 1
                    ),
                );
            }
        }
    }
    Ok(())
}

/// Comparisons of one decision over `vars`: the sum of their dimensions' depths.
pub fn comparisons(vars: &[ActionVariable]) -> u32 {
    vars.iter().map(|v| v.dimension().depth()).sum()
}

impl ActionVariable {
    /// The action-space dimension bas-embedded searches (listed values stay in the model;
    /// the blob carries them separately).
    pub fn dimension(&self) -> Dimension {
        Dimension {
            min: self.min as f32,
            max: self.max as f32,
            levels: self.levels,
            spacing: self.spacing,
        }
    }
    /// A variable named `name` on `[min, max]` with `levels` evenly spaced values.
    pub fn new(name: &str, min: f64, max: f64, levels: u32) -> ActionVariable {
        ActionVariable {
            name: name.into(),
            min,
            max,
            levels,
            spacing: Spacing::Even,
            values: Vec::new(),
        }
    }
    /// A variable named `name` with the listed `values` (checked: [`check_values`]).
    pub fn listed(name: &str, values: Vec<f64>) -> Result<ActionVariable, ValuesError> {
        check_values(&values)?;
        Ok(ActionVariable {
            name: name.into(),
            min: values[0],
            max: values[values.len() - 1],
            levels: values.len() as u32,
            spacing: Spacing::Listed,
            values,
        })
    }
    /// Largest code, `levels - 1`.
    pub fn max_code(&self) -> u16 {
        self.dimension().max_code()
    }
    /// Physical value of `code` (the largest code for one beyond it).
    pub fn value(&self, code: u16) -> f64 {
        let code = code.min(self.max_code());
        match self.spacing {
            Spacing::Listed => self.values[usize::from(code)],
            s => spaced_value(s, self.min, self.max, self.max_code(), 2 * u32::from(code))
                .unwrap_or(f64::NAN),
        }
    }
    /// The code whose value is nearest `x` (ties to the lower code; below the range code 0,
    /// above it the largest). `None` for NaN.
    pub fn nearest_code(&self, x: f64) -> Option<u16> {
        if x.is_nan() {
            return None;
        }
        // Values increase with the code: the first code at or above x, or the one before.
        let n = u32::from(self.max_code()) + 1;
        let (mut lo, mut hi) = (0u32, n);
        while lo < hi {
            let mid = (lo + hi) / 2;
            if self.value(mid as u16) < x {
                lo = mid + 1;
            } else {
                hi = mid;
            }
        }
        let above = lo.min(n - 1) as u16;
        if above == 0 {
            return Some(0);
        }
        let below = above - 1;
        let closer_below = (x - self.value(below)).abs() <= (self.value(above) - x).abs();
        Some(if closer_below { below } else { above })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn listed_values_and_their_nearest_codes() {
        let v = ActionVariable::listed("force [N]", vec![-50.0, -12.0, 0.0, 12.0, 50.0]).unwrap();
        assert_eq!((v.min, v.max, v.levels), (-50.0, 50.0, 5));
        let got: Vec<u16> = [-80.0, -31.0, -30.0, -6.0, 0.1, 11.0, 31.5, 1e9]
            .iter()
            .map(|&x| v.nearest_code(x).unwrap())
            .collect();
        assert_eq!(got, [0, 0, 1, 1, 2, 3, 4, 4]);
        assert_eq!(v.nearest_code(f64::NAN), None);
        for k in 0..5 {
            assert_eq!(v.nearest_code(v.value(k)), Some(k));
        }
    }

    #[test]
    fn every_spacing_snaps_its_own_values_back() {
        for spacing in [Spacing::Even, Spacing::Cubic, Spacing::Logarithmic] {
            let v = ActionVariable {
                spacing,
                ..ActionVariable::new("u", -2.0, 2.0, 1000)
            };
            for k in (0..1000).step_by(7) {
                assert_eq!(v.nearest_code(v.value(k)), Some(k), "{spacing:?}");
            }
        }
    }

    #[test]
    fn bad_values_are_refused_by_index() {
        let e = |v: &[f64]| check_values(v).unwrap_err().message;
        assert_eq!(e(&[1.0]), "values: expected 2 to 65536 values, found 1");
        assert_eq!(
            e(&[0.0, 2.0, 1.0]),
            "values: not strictly increasing: entry 2 (1) after 2"
        );
        assert_eq!(
            e(&[0.0, 0.0]),
            "values: not strictly increasing: entry 1 (0) after 0"
        );
        assert_eq!(
            e(&[0.0, f64::NAN]),
            "values: entry 1 is NaN, not a finite number within ±1e30"
        );
        assert_eq!(
            e(&[f64::INFINITY, 1.0]),
            "values: entry 0 is inf, not a finite number within ±1e30"
        );
        assert!(e(&[1.0, 1.0 + 1e-12]).contains("same in the blob's f32"));
        assert!(check_values(&[-50.0, -12.0, 0.0, 12.0, 50.0]).is_ok());
    }

    /// A model file's variable: listed values round-trip; values with a range that is not
    /// theirs are refused.
    #[test]
    fn model_files_keep_listed_values() {
        let v = ActionVariable::listed("gear", vec![1.0, 2.0, 3.0, 4.0, 5.0]).unwrap();
        let json = serde_json::to_string(&v).unwrap();
        assert_eq!(serde_json::from_str::<ActionVariable>(&json).unwrap(), v);
        let bad = json.replace("\"max\":5.0", "\"max\":6.0");
        let e = serde_json::from_str::<ActionVariable>(&bad)
            .unwrap_err()
            .to_string();
        assert!(e.contains("disagree"), "{e}");
        let even = ActionVariable::new("u", -1.0, 1.0, 256);
        let json = serde_json::to_string(&even).unwrap();
        assert!(
            !json.contains("spacing") && !json.contains("values"),
            "{json}"
        );
    }
}
