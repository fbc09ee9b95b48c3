//! Every \[DEFAULT\] choice of the plant specification as a named command-line option, with
//! the specification's default; the chosen values are recorded in the model's provenance.
use super::bicycle::{Bicycle, BicycleIntegrator, BicycleStart};
use super::double_integrator::{Discretisation, DoubleIntegrator, RewardConvention, ViolationRule};
use super::pendulum::{Pendulum, PendulumNoise};
use super::{check_levels, ActionVariable, Domain, Plant, Relevelled};
use bas_embedded::action::{Schedule, Spacing};

/// How the double integrator treats a next state outside |p| ≤ 1, |v| ≤ 1.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Violation {
    /// Terminal, with the `--di-penalty` reward (default).
    Terminate,
    /// Clip p and v to [-1, 1], no termination.
    Clip,
}

/// Plant options shared by `bas-train train` and `firmware-sim run`.
#[derive(Clone, Debug, PartialEq, clap::Args)]
pub struct PlantOptions {
    /// Pendulum: force noise distribution.
    #[arg(long, value_enum, default_value = "uniform")]
    pub pendulum_noise: PendulumNoise,
    /// Pendulum: noise magnitude in N (half-width if uniform, σ if Gaussian).
    #[arg(long, default_value_t = 10.0)]
    pub pendulum_noise_magnitude: f64,
    /// Double integrator: discretisation of the dynamics.
    #[arg(long, value_enum, default_value = "exact-zoh")]
    pub di_discretisation: Discretisation,
    /// Double integrator: which position the reward −(p² + a²) uses.
    #[arg(long, value_enum, default_value = "current-position")]
    pub di_reward: RewardConvention,
    /// Double integrator: what leaving |p| ≤ 1, |v| ≤ 1 does.
    #[arg(long, value_enum, default_value = "terminate")]
    pub di_violation: Violation,
    /// Double integrator: the reward of a violating (terminal) transition.
    #[arg(long, default_value_t = -50.0, allow_negative_numbers = true)]
    pub di_penalty: f64,
    /// Bicycle: integrator (semi-implicit as Randløv and LSPI, or explicit as Ernst).
    #[arg(long, value_enum, default_value = "semi-implicit")]
    pub bicycle_integrator: BicycleIntegrator,
    /// Bicycle: half-width of the uniform noise on the rider's displacement, in m.
    #[arg(long, default_value_t = 0.02)]
    pub bicycle_noise: f64,
    /// Bicycle: start distribution.
    #[arg(long, value_enum, default_value = "perturbed")]
    pub bicycle_start: BicycleStart,
}

/// The action grid of a built-in plant: `train`, `sample` and `experiment` take it.
#[derive(Clone, Debug, Default, PartialEq, clap::Args)]
pub struct ActionOptions {
    /// Levels of each action variable, 2 to 65,536 (one count for every variable, or one
    /// per variable, comma-separated); codes run 0 … levels − 1 over the plant's range.
    /// Default: the thesis's 256.
    #[arg(long, value_delimiter = ',', num_args = 1..)]
    pub levels: Vec<u32>,
    /// How the levels lie over the range: even, cubic (4x finer at the middle than at the
    /// ends; the steps grow with the square of the distance from the middle) or logarithmic
    /// (4x, growing geometrically); one for every variable, or one per variable.
    #[arg(long, value_delimiter = ',', num_args = 1..)]
    pub spacing: Vec<Spacing>,
    /// The levels as values, strictly increasing, comma-separated; one list per action
    /// variable, the lists separated by `;` (e.g. `--values=-50,-12,0,12,50`). Instead of
    /// `--levels` and `--spacing`.
    #[arg(long, allow_hyphen_values = true)]
    pub values: Option<String>,
    /// The order of the search's comparisons over several action variables: sequential
    /// (every level of the first, then the next) or interleaved (one level of each in turn).
    #[arg(long, default_value = "sequential")]
    pub schedule: Schedule,
}

impl ActionOptions {
    /// `plant` with this grid and schedule (itself when they are the defaults).
    pub fn apply(&self, plant: Box<dyn Plant>) -> anyhow::Result<Box<dyn Plant>> {
        if *self == ActionOptions::default() {
            return Ok(plant);
        }
        let actions = self.variables(plant.as_ref()).map_err(anyhow::Error::msg)?;
        Ok(Box::new(Relevelled {
            inner: plant,
            actions,
            schedule: self.schedule,
        }))
    }

    /// The plant's action variables on this grid, checked.
    pub fn variables(&self, plant: &dyn Plant) -> Result<Vec<ActionVariable>, String> {
        let vars = plant.action_variables();
        let n = vars.len();
        let per = |what: &str, given: usize| -> Result<(), String> {
            if given > 1 && given != n {
                return Err(format!(
                    "--{what}: {given} given for the {} plant's {n} action variables (give one, or one per variable)",
                    plant.name()
                ));
            }
            Ok(())
        };
        per("levels", self.levels.len())?;
        per("spacing", self.spacing.len())?;
        for &l in &self.levels {
            check_levels(l).map_err(|e| format!("--{e}"))?;
        }
        if let Some(text) = &self.values {
            if !self.levels.is_empty() || !self.spacing.is_empty() {
                return Err(
                    "--values lists every level: give no --levels or --spacing with it".into(),
                );
            }
            let lists: Vec<&str> = text.split(';').collect();
            if lists.len() != n {
                return Err(format!(
                    "--values: {} list(s) for the {} plant's {n} action variables (one per variable, separated by `;`)",
                    lists.len(),
                    plant.name()
                ));
            }
            return vars
                .iter()
                .zip(lists)
                .enumerate()
                .map(|(j, (v, list))| {
                    let values = list
                        .split(',')
                        .enumerate()
                        .map(|(i, x)| {
                            x.trim().parse::<f64>().map_err(|_| {
                                format!(
                                    "--values: list {}, entry {i}: {x:?} is not a number",
                                    j + 1
                                )
                            })
                        })
                        .collect::<Result<Vec<f64>, String>>()?;
                    ActionVariable::listed(&v.name, values)
                        .map_err(|e| format!("--values: list {}: {e}", j + 1))
                })
                .collect();
        }
        // One entry serves every variable, one per variable serves its own, none keeps the
        // plant's.
        fn pick<T: Copy>(xs: &[T], j: usize) -> Option<T> {
            xs.get(j).or(xs.first()).copied()
        }
        Ok(vars
            .into_iter()
            .enumerate()
            .map(|(j, v)| ActionVariable {
                levels: pick(&self.levels, j).unwrap_or(v.levels),
                spacing: pick(&self.spacing, j).unwrap_or(v.spacing),
                ..v
            })
            .collect())
    }

    /// The grid in a file name: `-levels-1000`, `-cubic`, `-values-5`, `-interleaved`
    /// (empty for the thesis's grid).
    pub fn file_suffix(&self) -> String {
        let mut name = String::new();
        if !self.levels.is_empty() {
            let l: Vec<String> = self.levels.iter().map(u32::to_string).collect();
            name.push_str(&format!("-levels-{}", l.join("x")));
        }
        for s in &self.spacing {
            name.push_str(&format!("-{}", s.name()));
        }
        if let Some(v) = &self.values {
            let counts: Vec<String> = v
                .split(';')
                .map(|l| l.split(',').count().to_string())
                .collect();
            name.push_str(&format!("-values-{}", counts.join("x")));
        }
        if self.schedule != Schedule::Sequential {
            name.push_str(&format!("-{}", self.schedule.name()));
        }
        name
    }
}

impl Default for PlantOptions {
    fn default() -> Self {
        PlantOptions {
            pendulum_noise: PendulumNoise::Uniform,
            pendulum_noise_magnitude: 10.0,
            di_discretisation: Discretisation::ExactZoh,
            di_reward: RewardConvention::CurrentPosition,
            di_violation: Violation::Terminate,
            di_penalty: -50.0,
            bicycle_integrator: BicycleIntegrator::SemiImplicit,
            bicycle_noise: 0.02,
            bicycle_start: BicycleStart::Perturbed,
        }
    }
}

impl PlantOptions {
    /// The plant with these options.
    pub fn build(&self, domain: Domain) -> Box<dyn Plant> {
        match domain {
            Domain::Pendulum => Box::new(Pendulum {
                noise: self.pendulum_noise,
                noise_magnitude: self.pendulum_noise_magnitude,
            }),
            Domain::DoubleIntegrator => Box::new(DoubleIntegrator {
                discretisation: self.di_discretisation,
                reward: self.di_reward,
                violation: match self.di_violation {
                    Violation::Terminate => ViolationRule::Terminate {
                        penalty: self.di_penalty,
                    },
                    Violation::Clip => ViolationRule::Clip,
                },
            }),
            Domain::Bicycle => Box::new(Bicycle {
                integrator: self.bicycle_integrator,
                noise_magnitude: self.bicycle_noise,
                start: self.bicycle_start,
            }),
        }
    }

    /// The options that apply to `domain`, as `name=value` for the model's provenance.
    pub fn describe(&self, domain: Domain) -> Vec<String> {
        match domain {
            Domain::Pendulum => vec![
                format!("pendulum-noise={:?}", self.pendulum_noise),
                format!("pendulum-noise-magnitude={}", self.pendulum_noise_magnitude),
            ],
            Domain::DoubleIntegrator => vec![
                format!("di-discretisation={:?}", self.di_discretisation),
                format!("di-reward={:?}", self.di_reward),
                format!("di-violation={:?}", self.di_violation),
                format!("di-penalty={}", self.di_penalty),
            ],
            Domain::Bicycle => vec![
                format!("bicycle-integrator={:?}", self.bicycle_integrator),
                format!("bicycle-noise={}", self.bicycle_noise),
                format!("bicycle-start={:?}", self.bicycle_start),
            ],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_the_specs() {
        let o = PlantOptions::default();
        for d in [Domain::Pendulum, Domain::DoubleIntegrator, Domain::Bicycle] {
            let a = o.build(d);
            let b = d.plant();
            let mut r1 = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(3);
            let mut r2 = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(3);
            let s = a.training_start(&mut r1);
            assert_eq!(s, b.training_start(&mut r2));
            let act: Vec<f64> = a.action_variables().iter().map(|v| v.max * 0.3).collect();
            assert_eq!(
                a.step(&s, &act, &mut r1),
                b.step(&s, &act, &mut r2),
                "{d:?}"
            );
        }
    }
}
