//! An RBF map's coordinates within the firmware's range: bas-embedded keeps them in kernel
//! units (normalised units over σ², or over σ for the Gaussian, so that its kernel tables
//! need no parameter) within ±64, where a difference of two is exact in 32 bits.
use bas_embedded::{Arith, Kernel, F64};

use super::spec::PlantSpec;
use crate::model::{action_axis, FeatureSpec, MAX_KERNEL_UNITS};

/// `x` to six significant digits, then moved a digit at a time (up or down) until `fits`
/// holds, so that a suggested value is one the check accepts (100, not 99.99999999999999).
fn suggest(x: f64, up: bool, fits: impl Fn(f64) -> bool) -> f64 {
    let mut v: f64 = format!("{x:.5e}").parse().unwrap_or(x);
    let ulp = 10f64.powi(x.abs().log10().floor() as i32 - 5);
    for _ in 0..10 {
        if fits(v) {
            break;
        }
        v += if up { ulp } else { -ulp };
    }
    v
}

impl PlantSpec {
    /// An RBF map's coordinates in kernel units within the firmware's ±64, checked as
    /// bas-embedded checks the blob: the state's saturation `limit`, every action's first and
    /// last search point, every centre (given by count or by position). Each refusal names
    /// the field and what to give instead.
    pub(super) fn within_kernel_units(
        &self,
        sigma: f64,
        kernel: Kernel,
        limit: f64,
    ) -> std::result::Result<(), String> {
        let ks = FeatureSpec::kernel_units(sigma, kernel);
        let ok = |x: f64| F64::coord_ok(x);
        let name = match kernel {
            Kernel::Thesis => "thesis",
            Kernel::Gaussian => "gaussian",
        };
        let unit = format!(
            "with sigma = {sigma} and the {name} kernel, 1 normalised unit is {} kernel units, and the firmware takes at most ±{MAX_KERNEL_UNITS}",
            suggest(ks, false, |_| true)
        );
        let widest = MAX_KERNEL_UNITS / ks;
        if !ok(limit * ks) {
            return Err(format!(
                "limit: {limit} is beyond the firmware's range ({unit}): give limit = {} or less, or a larger sigma",
                suggest(widest, false, |v| ok(v * ks))
            ));
        }
        for (a, norm) in self.action_variables().iter().zip(self.action_norms()) {
            // The first and last search points with the action norm `n`.
            let fits = |n: f64| {
                let axis = action_axis(a, n, ks);
                let last = F64::point(axis.origin, axis.step, 2 * u32::from(a.max_code()));
                ok(axis.origin) && ok(last)
            };
            if !fits(norm) {
                let reach = a.min.abs().max(a.max.abs());
                return Err(format!(
                    "action_norm: action {:?} reaches ±{} in normalised units (n_u = {norm}), beyond the firmware's range ({unit}): give action_norm = {} or more for it, or a larger sigma",
                    a.name,
                    suggest(reach / norm, false, |_| true),
                    suggest(reach / widest, true, fits)
                ));
            }
        }
        for (field, axes) in [
            ("state_centres", self.state_centres()),
            ("action_centres", self.action_centres()),
        ] {
            for (i, centres) in axes.iter().enumerate() {
                if let Some(x) = centres.iter().find(|&&c| !ok(c * ks)) {
                    return Err(format!(
                        "{field}[{i}]: a centre at {} is beyond the firmware's range ({unit}): give centres within ±{}, or a larger sigma",
                        suggest(*x, false, |_| true),
                        suggest(widest, false, |v| ok(v * ks))
                    ));
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use super::*;
    use crate::import::fixtures::{pendulum_spec, spec_error as err};

    /// Whether `text` parses and its map (fitted to two states) compiles: what the spec
    /// check lets through, the firmware must take.
    fn compiles(text: &str) -> Result<(), String> {
        let spec = PlantSpec::parse(text, Path::new("p.toml")).map_err(|e| format!("{e:#}"))?;
        let map = spec
            .feature_spec(&[vec![0.1, -0.2], vec![-0.3, 0.5]])
            .map_err(|e| format!("{e:#}"))?;
        let sk = spec.skeleton(map.clone(), crate::model::Provenance::default());
        let model = crate::model::Model {
            weights: vec![0.0; map.len()],
            ..sk
        };
        model.compile().map(|_| ()).map_err(|e| format!("{e:#}"))
    }

    /// An RBF map's coordinates beyond the firmware's ±64 kernel units are refused at the
    /// spec, each with the field and a value to give that the check then accepts, not at
    /// compile time; what the check accepts compiles; an RBF map without `limit` saturates
    /// at 8 or where the firmware's range ends.
    #[test]
    fn kernel_units_are_checked() {
        let good = pendulum_spec();
        let with = |sigma: &str, rest: &[(&str, &str)]| {
            let mut t = good.replace("sigma = 1.0", &format!("sigma = {sigma}"));
            for (from, to) in rest {
                assert!(t.contains(from), "{from}");
                t = t.replace(from, to);
            }
            t
        };
        let no_limit = ("limit = 8.0\n", "");
        // The state's limit, and the suggested one accepted (rounded down, not up).
        let e = err(&with("0.1", &[]));
        assert!(
            e.contains("[features]: limit: 8 is beyond the firmware's range (with sigma = 0.1 and the thesis kernel, 1 normalised unit is 100 kernel units, and the firmware takes at most ±64): give limit = 0.64 or less"),
            "{e}"
        );
        let e = err(&with("0.1234", &[]));
        let given = e
            .split("give limit = ")
            .nth(1)
            .unwrap()
            .split(' ')
            .next()
            .unwrap();
        let fixed = with(
            "0.1234",
            &[
                ("limit = 8.0", &format!("limit = {given}")),
                ("action_norm = [50.0]", "action_norm = [60.0]"),
                ("state_centres = [5]", "state_centres = [[-0.9, 0, 0.9]]"),
            ],
        );
        assert_eq!(compiles(&fixed), Ok(()), "{given}");
        // Exactly at the edge: σ = 0.5 (4 kernel units a unit) takes limit 16, not more.
        assert!(compiles(&with("0.5", &[("limit = 8.0", "limit = 16.0")])).is_ok());
        let e = err(&with("0.5", &[("limit = 8.0", "limit = 16.0001")]));
        assert!(e.contains("give limit = 16 or less"), "{e}");
        // The action's search points: refused, then the suggested n_u accepted.
        let e = err(&with("0.1", &[no_limit]));
        assert!(
            e.contains("action_norm: action \"force [N]\" reaches ±1 in normalised units (n_u = 50), beyond the firmware's range"),
            "{e}"
        );
        let n = e
            .split("give action_norm = ")
            .nth(1)
            .unwrap()
            .split(' ')
            .next()
            .unwrap();
        assert_eq!(n, "78.125");
        let e = err(&with(
            "0.1",
            &[
                no_limit,
                ("action_norm = [50.0]", &format!("action_norm = [{n}]")),
            ],
        ));
        // Then the state grid's ends (a count of 5 on [−1, 1]) are the next refusal.
        assert!(
            e.contains("state_centres[0]: a centre at -1 is beyond the firmware's range"),
            "{e}"
        );
        assert!(e.contains("give centres within ±0.64"), "{e}");
        let ok = with(
            "0.1",
            &[
                no_limit,
                ("action_norm = [50.0]", &format!("action_norm = [{n}]")),
                ("state_centres = [5]", "state_centres = [[-0.64, 0, 0.64]]"),
                ("action_centres = [6]", "action_centres = [[-0.5, 0, 0.5]]"),
            ],
        );
        assert_eq!(compiles(&ok), Ok(()));
        // Listed centres in kernel units, and the Gaussian's (units of σ).
        let e = err(&with(
            "0.5",
            &[("state_centres = [5]", "state_centres = [[-20, 0, 20]]")],
        ));
        assert!(e.contains("state_centres[0]: a centre at -20 is beyond the firmware's range (with sigma = 0.5 and the thesis kernel, 1 normalised unit is 4 kernel units"), "{e}");
        let gauss = |sigma: &str| with(sigma, &[("kernel = \"thesis\"", "kernel = \"gaussian\"")]);
        assert!(compiles(&gauss("0.125")).is_ok(), "8 units of 0.125: 64");
        let e = err(&gauss("0.12"));
        assert!(
            e.contains("the gaussian kernel, 1 normalised unit is 8.33333 kernel units"),
            "{e}"
        );
        // Without a limit: 8 where σ is wide, the firmware's edge where it is narrow.
        let limit = |t: &str| {
            PlantSpec::parse(t, Path::new("p.toml"))
                .unwrap()
                .features
                .get_ref()
                .coordinates()
                .limit
        };
        assert_eq!(limit(&with("1.0", &[no_limit])), 8.0);
        let narrow = with("0.15", &[no_limit]);
        assert!((limit(&narrow) - 64.0 * 0.15 * 0.15).abs() < 1e-12);
        assert_eq!(compiles(&narrow), Ok(()));
        // A bad σ is reported as σ, not as the limit computed from it.
        let e = err(&with("0", &[no_limit]));
        assert!(
            e.contains("sigma: expected a positive number, found 0"),
            "{e}"
        );
    }
}
