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

pub mod bicycle;
pub mod double_integrator;
pub mod options;
pub mod pendulum;

use bas_embedded::action::Schedule;
use rand_chacha::ChaCha8Rng;

/// One action variable of a plant: its name, physical range and number of levels.
///
/// Models written before levels existed give `bits` (2^bits levels); they still read.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(try_from = "ActionVariableRecord")]
pub struct ActionVariable {
    /// Name with unit, e.g. `"force \[N\]"`.
    pub name: String,
    /// Smallest value (code 0).
    pub min: f64,
    /// Largest value (code `levels - 1`).
    pub max: f64,
    /// Number of evenly spaced values, codes 0 … levels − 1 (the thesis uses 256).
    pub levels: u32,
}

/// An action variable as a model file spells it: `levels`, or the older `bits`.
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
}

impl TryFrom<ActionVariableRecord> for ActionVariable {
    type Error = String;
    fn try_from(r: ActionVariableRecord) -> Result<Self, String> {
        let levels =
            levels_of(r.levels, r.bits).map_err(|e| format!("action {:?}: {e}", r.name))?;
        Ok(ActionVariable {
            name: r.name,
            min: r.min,
            max: r.max,
            levels,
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
    use bas_embedded::action::{MAX_LEVELS, MIN_LEVELS};
    if (MIN_LEVELS..=MAX_LEVELS).contains(&levels) {
        Ok(())
    } else {
        Err(format!(
            "levels: expected {MIN_LEVELS} to {MAX_LEVELS}, found {levels}"
        ))
    }
}

impl ActionVariable {
    /// A variable named `name` on `[min, max]` with `levels` evenly spaced values.
    pub fn new(name: &str, min: f64, max: f64, levels: u32) -> ActionVariable {
        ActionVariable {
            name: name.into(),
            min,
            max,
            levels,
        }
    }
    /// Largest code, `levels - 1`.
    pub fn max_code(&self) -> u16 {
        (self.levels - 1) as u16
    }
}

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

/// A plant with its action variables' number of levels or its schedule changed
/// (`--levels`, `--schedule`): the same dynamics, a finer or coarser action grid over the
/// same ranges, searched in the given order.
pub struct Relevelled {
    /// The plant.
    pub inner: Box<dyn Plant>,
    /// Levels of each action variable; one entry serves every variable, none keeps the
    /// plant's.
    pub levels: Vec<u32>,
    /// The search's schedule.
    pub schedule: Schedule,
}

impl Relevelled {
    /// `inner` with `levels` (one count, or one per action variable; none keeps the
    /// plant's) and `schedule`, checked.
    pub fn new(
        inner: Box<dyn Plant>,
        levels: Vec<u32>,
        schedule: Schedule,
    ) -> Result<Relevelled, String> {
        let n = inner.action_variables().len();
        if levels.len() > 1 && levels.len() != n {
            return Err(format!(
                "--levels: {} counts for the {} plant's {n} action variables (give one, or one per variable)",
                levels.len(),
                inner.name()
            ));
        }
        for &l in &levels {
            check_levels(l).map_err(|e| format!("--{e}"))?;
        }
        Ok(Relevelled {
            inner,
            levels,
            schedule,
        })
    }
}

impl Plant for Relevelled {
    fn name(&self) -> &'static str {
        self.inner.name()
    }
    fn state_names(&self) -> Vec<String> {
        self.inner.state_names()
    }
    fn action_variables(&self) -> Vec<ActionVariable> {
        let one = self.levels.first().copied();
        self.inner
            .action_variables()
            .into_iter()
            .enumerate()
            .map(|(j, v)| ActionVariable {
                levels: self.levels.get(j).copied().or(one).unwrap_or(v.levels),
                ..v
            })
            .collect()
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
}
