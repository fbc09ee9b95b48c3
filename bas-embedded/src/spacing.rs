//! How a dimension's values lie between its `min` and `max`: evenly, by a named rule, or
//! listed. (Re-exported from [`action`](crate::action), where the dimensions are.)
use serde::{Deserialize, Serialize};

/// How a dimension's values lie over its range (thesis 5.3 leaves the set open; the issue
/// of real actuators is that they rarely are even).
///
/// The search and the value function work on a code's *place* in the set whatever the
/// spacing: a node's search point is its middle code (half-codes, as for even spacing), and
/// the feature map sees that place spread evenly over `[min, max]`. Only the plant, the log
/// and the actuator see the values. So a set dense near zero gives the learner as many
/// distinctions there as it has codes, and a decision costs the same for every spacing: the
/// firmware never computes a value.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
#[non_exhaustive]
pub enum Spacing {
    /// Evenly spaced: code k is `min + k (max - min) / (n - 1)`.
    #[default]
    Even,
    /// Fine near the middle of the range, coarse near the ends:
    /// `c + r (s + s³) / 2` for the evenly spaced `s` in `[-1, 1]` (c the middle, r half the
    /// range), so the steps at the ends are 4 times those at the middle.
    Cubic,
    /// Steps that grow geometrically from the middle of the range to its ends, 4 times
    /// larger there: `c + r sinh(λ s) / sinh(λ)` with `cosh λ = 4`. (The learner sees a
    /// code's place, so a spacing bends the value function it must learn: a gentle ratio,
    /// the README shows what a steeper one does.)
    Logarithmic,
    /// Listed values, strictly increasing, `min` the first and `max` the last (gears, valve
    /// positions, an uneven set a designer chose). The blob carries them after the policy;
    /// [`Controller::action_value`](crate::Controller::action_value) reads them.
    Listed,
}

impl Spacing {
    /// The computed spacings, those a name gives ([`Listed`](Self::Listed) has none).
    pub const NAMED: [Spacing; 3] = [Spacing::Even, Spacing::Cubic, Spacing::Logarithmic];

    /// The spacing's name on a command line and in a spec: `even`, `cubic`, `logarithmic`,
    /// `listed`.
    pub fn name(self) -> &'static str {
        match self {
            Spacing::Even => "even",
            Spacing::Cubic => "cubic",
            Spacing::Logarithmic => "logarithmic",
            Spacing::Listed => "listed",
        }
    }

    /// The value of the place `t` in `[0, 1]` of a computed spacing on `[min, max]`
    /// (`None` for listed values). `t = 0` gives `min` and `t = 1` gives `max`, to the bit.
    ///
    /// ```
    /// use bas_embedded::action::Spacing;
    /// assert_eq!(Spacing::Even.value(-50.0, 50.0, 0.25), Some(-25.0));
    /// assert_eq!(Spacing::Cubic.value(-50.0, 50.0, 0.5), Some(0.0));
    /// assert_eq!(Spacing::Cubic.value(-50.0, 50.0, 1.0), Some(50.0));
    /// assert!(Spacing::Logarithmic.value(-50.0, 50.0, 0.75).unwrap() < 16.0);
    /// assert_eq!(Spacing::Listed.value(-50.0, 50.0, 0.5), None);
    /// ```
    pub fn value(self, min: f64, max: f64, t: f64) -> Option<f64> {
        let s = 2.0 * t - 1.0;
        // g maps [-1, 1] onto itself, odd and increasing; the value is min + (max - min) u
        // with u = (g + 1) / 2, so both ends are exact.
        let g = match self {
            Spacing::Even => return Some(min + (max - min) * t),
            Spacing::Cubic => (s + s * s * s) / 2.0,
            Spacing::Logarithmic => libm::sinh(LOG_LAMBDA * s) / libm::sinh(LOG_LAMBDA),
            Spacing::Listed => return None,
        };
        let u = if t >= 1.0 { 1.0 } else { (g + 1.0) / 2.0 };
        Some(min + (max - min) * u)
    }
}

/// λ of [`Spacing::Logarithmic`]: `acosh 4 = ln(4 + √15)`.
const LOG_LAMBDA: f64 = 2.063_437_068_895_560_6;

impl core::str::FromStr for Spacing {
    type Err = &'static str;
    /// A [`name`](Spacing::name) of a computed spacing (listed values are given as values).
    ///
    /// ```
    /// use bas_embedded::action::Spacing;
    /// assert_eq!("cubic".parse(), Ok(Spacing::Cubic));
    /// assert!("listed".parse::<Spacing>().is_err());
    /// ```
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Spacing::NAMED
            .into_iter()
            .find(|x| x.name() == s)
            .ok_or("expected `even`, `cubic` or `logarithmic`")
    }
}

/// The physical value of the search point `h` (half-codes) of a dimension on `[min, max]`
/// whose largest code is `max_code`: `min + (max - min) · h / (2 · max_code)`, so code k
/// (h = 2k) is `min + (max - min) · k / max_code` to the bit: the even case of
/// [`spaced_value`].
///
/// ```
/// use bas_embedded::action::point_value;
/// assert_eq!(point_value(-50.0, 50.0, 255, 0), -50.0);
/// assert_eq!(point_value(-50.0, 50.0, 255, 255), 0.0);
/// assert_eq!(point_value(-50.0, 50.0, 255, 510), 50.0);
/// ```
pub fn point_value(min: f64, max: f64, max_code: u16, h: u32) -> f64 {
    min + (max - min) * f64::from(h) / (2.0 * f64::from(max_code.max(1)))
}

/// The physical value of the search point `h` (half-codes) of a dimension with a computed
/// `spacing` on `[min, max]` whose largest code is `max_code` ([`point_value`] when even;
/// `None` for listed values). The one definition for the policy's dimensions and the
/// trainer's action variables alike.
///
/// ```
/// use bas_embedded::action::{spaced_value, Spacing};
/// assert_eq!(spaced_value(Spacing::Cubic, -50.0, 50.0, 4, 0), Some(-50.0));
/// assert_eq!(spaced_value(Spacing::Cubic, -50.0, 50.0, 4, 6), Some(50.0 * (0.5 + 0.125) / 2.0));
/// ```
pub fn spaced_value(spacing: Spacing, min: f64, max: f64, max_code: u16, h: u32) -> Option<f64> {
    match spacing {
        // The even grid keeps its own formula (the same bits as before spacings).
        Spacing::Even => Some(point_value(min, max, max_code, h)),
        s => s.value(min, max, f64::from(h) / (2.0 * f64::from(max_code.max(1)))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::action::Dimension;

    fn dim(levels: u32) -> Dimension {
        Dimension::even(-50.0, 50.0, levels)
    }

    /// The computed spacings: strictly increasing over every code, exact ends, odd about the
    /// middle of a symmetric range, and the step ratios their documentation states.
    #[test]
    fn computed_spacings() {
        for spacing in [Spacing::Cubic, Spacing::Logarithmic] {
            for n in [2u32, 3, 5, 256, 1000, 3600, 65_536] {
                let d = Dimension { spacing, ..dim(n) };
                let v: std::vec::Vec<f64> = (0..n).map(|k| d.value(k as u16).unwrap()).collect();
                assert_eq!((v[0], v[n as usize - 1]), (-50.0, 50.0), "{spacing:?} {n}");
                assert!(v.windows(2).all(|w| w[0] < w[1]), "{spacing:?} {n}");
                for k in 0..n as usize {
                    assert!(
                        (v[k] + v[n as usize - 1 - k]).abs() < 1e-9,
                        "{spacing:?} {n} {k}"
                    );
                }
                if n == 1000 {
                    let (mid, end) = (v[500] - v[499], v[999] - v[998]);
                    let want = 4.0;
                    assert!(
                        (end / mid / want - 1.0).abs() < 0.02,
                        "{spacing:?} {}",
                        end / mid
                    );
                }
            }
        }
        // Even spacing through the rule is the grid's own formula.
        let d = dim(1000);
        for k in 0..1000u16 {
            let t = f64::from(k) / 999.0;
            let rule = Spacing::Even.value(-50.0, 50.0, t).unwrap();
            assert!((rule - d.value(k).unwrap()).abs() < 1e-9);
        }
        assert_eq!(
            Dimension {
                spacing: Spacing::Listed,
                ..d
            }
            .value(3),
            None
        );
    }
}
