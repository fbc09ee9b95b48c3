//! The plants of the thesis's chapter 6 behind one trait, so that sampling, learning and
//! evaluation are written once and a new plant is a new implementation of [`Plant`].

/// A plant's named choice (noise, integrator, start distribution...): a command-line value
/// (kebab-case) recorded in the model's provenance, with the specification's default.
macro_rules! plant_choice {
    ($(#[$meta:meta])* pub enum $name:ident { $($body:tt)* }) => {
        $(#[$meta])*
        #[derive(
            Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum, serde::Serialize,
            serde::Deserialize,
        )]
        #[serde(rename_all = "kebab-case")]
        pub enum $name { $($body)* }
    };
}

mod action;
pub mod bicycle;
pub mod double_integrator;
pub mod options;
pub mod pendulum;

pub use action::{
    check_levels, check_values, comparisons, levels_of, ActionVariable, LevelsError, ValuesError,
};
use bas_embedded::action::Schedule;
use rand_chacha::ChaCha8Rng;

/// The outcome of one control interval.
#[derive(Clone, Debug, PartialEq)]
pub struct Step {
    /// State at the end of the interval.
    pub next: Vec<f64>,
    /// Reward of the transition.
    pub reward: f64,
    /// The next state is absorbing (value 0). Hitting a step limit is *not* terminal.
    pub terminal: bool,
}

impl Step {
    /// The step to `next`: a fall (`terminal`) earns 0, any other step `reward()` (the
    /// pendulum's and the bicycle's rule).
    pub fn falls_or(next: &[f64], terminal: bool, reward: impl FnOnce() -> f64) -> Step {
        Step {
            next: next.to_vec(),
            reward: if terminal { 0.0 } else { reward() },
            terminal,
        }
    }
}

/// A simulated plant: dynamics, noise, reward, termination and start distributions.
///
/// Every random draw goes through the `rng` the caller passes, so a seed fixes the bits.
pub trait Plant: Send + Sync {
    /// Short name used on the command line, e.g. `"pendulum"`.
    fn name(&self) -> &'static str;
    /// Names (with units) of the state variables, in order.
    fn state_names(&self) -> Vec<String>;
    /// The action variables, in code order.
    fn action_variables(&self) -> Vec<ActionVariable>;
    /// The order of the search's comparisons over the action variables.
    fn schedule(&self) -> Schedule {
        Schedule::Sequential
    }
    /// Discount factor the thesis uses for this plant.
    fn gamma(&self) -> f64;
    /// Start state of a training episode (random-policy sample collection).
    fn training_start(&self, rng: &mut ChaCha8Rng) -> Vec<f64>;
    /// Start state of a test episode.
    fn test_start(&self, rng: &mut ChaCha8Rng) -> Vec<f64>;
    /// Step limit of a training episode (truncation, not absorption).
    fn training_horizon(&self) -> usize;
    /// Step limit of a test episode (truncation, not absorption).
    fn test_horizon(&self) -> usize;
    /// Advance one control interval under the chosen physical `action` (noise, if the plant
    /// has any, is drawn from `rng` and added inside).
    fn step(&self, state: &[f64], action: &[f64], rng: &mut ChaCha8Rng) -> Step;
    /// The next state without noise (for linearisation and model-based references).
    fn nominal_next(&self, state: &[f64], action: &[f64]) -> Vec<f64>;
    /// Whether negating state and action maps the plant onto itself: dynamics, noise
    /// distribution, reward, termination and start distributions are the same under
    /// x ↦ −x, so a transition's mirror image is an equally likely transition (what
    /// `--features full` learns from too: [`crate::data::with_mirror_images`]). The three
    /// built-in plants are (tested): the cart-pole, the double integrator and the bicycle
    /// are left–right symmetric.
    fn mirror_symmetric(&self) -> bool;
}

/// Component `i` of a state or action, or NaN if the slice is too short (no panics on any
/// input: a plant stepped with too few numbers falls, it does not crash).
fn component(xs: &[f64], i: usize) -> f64 {
    xs.get(i).copied().unwrap_or(f64::NAN)
}

/// The seeded generator of the plants' tests.
#[cfg(test)]
fn test_rng(seed: u64) -> ChaCha8Rng {
    rand::SeedableRng::seed_from_u64(seed)
}

/// The sign function with `sgn(0) = 0` (Rust's `f64::signum(0.0)` is `1.0`).
pub fn sgn(x: f64) -> f64 {
    if x > 0.0 {
        1.0
    } else if x < 0.0 {
        -1.0
    } else {
        0.0
    }
}

/// The built-in plants, by command-line name.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "kebab-case")]
pub enum Domain {
    /// Inverted pendulum on a cart, regulation variant (thesis 6.1).
    Pendulum,
    /// Double integrator with constraints (thesis 6.2).
    DoubleIntegrator,
    /// Bicycle balancing, two action variables (thesis 6.3).
    Bicycle,
}

impl Domain {
    /// The plant with the spec's default options.
    pub fn plant(self) -> Box<dyn Plant> {
        match self {
            Domain::Pendulum => Box::new(pendulum::Pendulum::default()),
            Domain::DoubleIntegrator => Box::new(double_integrator::DoubleIntegrator::default()),
            Domain::Bicycle => Box::new(bicycle::Bicycle::default()),
        }
    }
}

/// A plant with its action grid or its schedule changed (`--levels`, `--spacing`,
/// `--values`, `--schedule`: [`options::ActionOptions::apply`]): the same dynamics, other
/// action variables, searched in the given order.
pub struct Relevelled {
    /// The plant.
    pub inner: Box<dyn Plant>,
    /// The action variables, one per variable of the plant's.
    pub actions: Vec<ActionVariable>,
    /// The search's schedule.
    pub schedule: Schedule,
}

impl Plant for Relevelled {
    fn name(&self) -> &'static str {
        self.inner.name()
    }
    fn state_names(&self) -> Vec<String> {
        self.inner.state_names()
    }
    fn action_variables(&self) -> Vec<ActionVariable> {
        self.actions.clone()
    }
    fn schedule(&self) -> Schedule {
        self.schedule
    }
    fn gamma(&self) -> f64 {
        self.inner.gamma()
    }
    fn training_start(&self, rng: &mut ChaCha8Rng) -> Vec<f64> {
        self.inner.training_start(rng)
    }
    fn test_start(&self, rng: &mut ChaCha8Rng) -> Vec<f64> {
        self.inner.test_start(rng)
    }
    fn training_horizon(&self) -> usize {
        self.inner.training_horizon()
    }
    fn test_horizon(&self) -> usize {
        self.inner.test_horizon()
    }
    fn step(&self, state: &[f64], action: &[f64], rng: &mut ChaCha8Rng) -> Step {
        self.inner.step(state, action, rng)
    }
    fn nominal_next(&self, state: &[f64], action: &[f64]) -> Vec<f64> {
        self.inner.nominal_next(state, action)
    }
    fn mirror_symmetric(&self) -> bool {
        self.inner.mirror_symmetric()
    }
}

#[cfg(test)]
mod symmetry_tests {
    use super::*;
    use rand::Rng;

    /// Each built-in plant without its noise: stepping the mirrored state with the mirrored
    /// action gives the mirrored next state, the same reward and the same termination.
    #[test]
    fn built_in_plants_are_mirror_symmetric() {
        let plants: Vec<Box<dyn Plant>> = vec![
            Box::new(pendulum::Pendulum {
                noise: pendulum::PendulumNoise::None,
                ..pendulum::Pendulum::default()
            }),
            Box::new(double_integrator::DoubleIntegrator::default()),
            Box::new(bicycle::Bicycle {
                noise_magnitude: 0.0,
                ..bicycle::Bicycle::default()
            }),
        ];
        let mut rng = test_rng(5);
        for p in &plants {
            assert!(p.mirror_symmetric(), "{}", p.name());
            let vars = p.action_variables();
            for _ in 0..200 {
                let s = p.training_start(&mut rng);
                let a: Vec<f64> = vars
                    .iter()
                    .map(|v| v.value(rng.gen_range(0..=v.max_code())))
                    .collect();
                let neg = |x: &[f64]| x.iter().map(|v| -v).collect::<Vec<_>>();
                let (one, two) = (
                    p.step(&s, &a, &mut test_rng(1)),
                    p.step(&neg(&s), &neg(&a), &mut test_rng(1)),
                );
                assert_eq!(one.reward, two.reward, "{}", p.name());
                assert_eq!(one.terminal, two.terminal, "{}", p.name());
                for (x, y) in one.next.iter().zip(&two.next) {
                    assert!(
                        (x + y).abs() <= 1e-12 * x.abs().max(1.0),
                        "{}: {x} {y}",
                        p.name()
                    );
                }
            }
        }
    }
}
