//! An RBF map's coordinates within the firmware's range: bas-embedded keeps them in kernel
//! units (normalised units over σ², or over σ for the Gaussian, so that its kernel tables
//! need no parameter) within ±64, where a difference of two is exact in 32 bits.
use super::spec::{CentreAxis, Centres, FeaturesSpec, PerAxis, PlantSpec};

impl PlantSpec {
    /// An RBF map's coordinates in kernel units (normalised units over σ², or σ for the
    /// Gaussian) within the firmware's ±64: the state's saturation `limit`, the actions'
    /// extremes and any centre given by position. Each refusal says what to change.
    pub(super) fn within_kernel_units(
        &self,
        sigma: f64,
        kernel: bas_embedded::Kernel,
        limit: f64,
    ) -> std::result::Result<(), String> {
        use crate::model::{FeatureSpec, MAX_KERNEL_UNITS};
        let ks = FeatureSpec::kernel_units(sigma, kernel);
        let name = match kernel {
            bas_embedded::Kernel::Thesis => "thesis",
            bas_embedded::Kernel::Gaussian => "gaussian",
        };
        // Six significant digits: 100, not 99.99999999999999.
        let sig = |x: f64| -> f64 { format!("{x:.5e}").parse().unwrap_or(x) };
        let unit = format!(
            "with sigma = {sigma} and the {name} kernel, 1 normalised unit is {} kernel units, and the firmware takes at most ±{MAX_KERNEL_UNITS}",
            sig(ks)
        );
        if limit * ks > MAX_KERNEL_UNITS {
            return Err(format!(
                "limit: {limit} is beyond the firmware's range ({unit}): give limit = {} or less, or a larger sigma",
                sig(MAX_KERNEL_UNITS / ks)
            ));
        }
        let c = self.features.get_ref().coordinates();
        let vars = self.action_variables();
        for (j, v) in vars.iter().enumerate() {
            let norm = match c.action_norm {
                Some(PerAxis::All(n)) => *n,
                Some(PerAxis::Each(ns)) => ns.get(j).copied().unwrap_or(f64::NAN),
                None => (v.max - v.min) / 2.0,
            };
            let reach = v.value(0).abs().max(v.value(v.max_code()).abs()) / norm;
            if reach * ks > MAX_KERNEL_UNITS {
                return Err(format!(
                    "action_norm: action {:?} reaches ±{} in normalised units, beyond the firmware's range ({unit}): give a larger action_norm or sigma",
                    v.name,
                    sig(reach)
                ));
            }
        }
        if let FeaturesSpec::Rbf {
            state_centres,
            action_centres,
            ..
        } = self.features.get_ref()
        {
            for (field, centres) in [
                ("state_centres", state_centres),
                ("action_centres", action_centres),
            ] {
                if let Centres::Each(axes) = centres {
                    for (i, a) in axes.iter().enumerate() {
                        if let CentreAxis::At(xs) = a {
                            if let Some(x) = xs.iter().find(|x| x.abs() * ks > MAX_KERNEL_UNITS) {
                                return Err(format!(
                                    "{field}[{i}]: a centre at {x} is beyond the firmware's range ({unit})"
                                ));
                            }
                        }
                    }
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

    /// An RBF map's coordinates beyond the firmware's ±64 kernel units are refused at the
    /// spec, with the field and what to give instead, not at compile time; an RBF map
    /// without `limit` saturates where the firmware's range ends.
    #[test]
    fn kernel_units_are_checked() {
        let good = pendulum_spec();
        let small = good.replace("sigma = 1.0", "sigma = 0.1");
        let e = err(&small);
        assert!(
            e.contains("[features]: limit: 8 is beyond the firmware's range (with sigma = 0.1 and the thesis kernel, 1 normalised unit is 100 kernel units, and the firmware takes at most ±64): give limit = 0.64 or less"),
            "{e}"
        );
        let e = err(&small.replace("limit = 8.0\n", ""));
        assert!(
            e.contains("action_norm: action \"force [N]\" reaches ±1 in normalised units, beyond the firmware's range"),
            "{e}"
        );
        let e = err(&good
            .replace("sigma = 1.0", "sigma = 0.5")
            .replace("state_centres = [5]", "state_centres = [[-20, 0, 20]]"));
        assert!(e.contains("state_centres[0]: a centre at -20 is beyond the firmware's range (with sigma = 0.5 and the thesis kernel, 1 normalised unit is 4 kernel units"), "{e}");
        let narrow = good
            .replace("sigma = 1.0", "sigma = 0.15")
            .replace("limit = 8.0\n", "");
        let spec = PlantSpec::parse(&narrow, Path::new("p.toml")).unwrap();
        let limit = spec.features.get_ref().coordinates().limit;
        assert!((limit - 64.0 * 0.15 * 0.15).abs() < 1e-12, "{limit}");
    }
}
