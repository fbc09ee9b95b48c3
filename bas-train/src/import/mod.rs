//! Your own plant: train from logged transitions (a CSV) described by a plant spec (TOML).
//!
//! The CSV has a header row and one transition per line: the state columns, the action
//! columns, the reward, the next-state columns and a terminal flag (other columns are
//! allowed and ignored). The spec names those columns and describes the plant: state
//! variables, action dimensions (range and number of levels), γ, the feature map, the
//! formulation and the learner. Learning reuses [`crate::train::fit`] — the same code that
//! trains the built-in plants — so a log of a built-in plant with the spec `sample` writes
//! (`--features thesis`, its default) gives the same model, bit for bit, as training on the
//! plant directly. (`sample --features full` writes the project's map without the
//! validation among candidate maps that `train --domain --features full` runs on the plant.)
//!
//! ```toml
//! name = "pendulum"
//! gamma = 0.98
//! method = "bas-lspi"        # bas-lspi | bas-fqi
//! formulation = "v"          # v | q
//! mirror = true              # optional, before the first table: the plant is symmetric
//!                            # under x -> -x; learn each transition's mirror image too
//!
//! [columns]                  # the defaults
//! reward = "reward"
//! terminal = "terminal"      # 0/1 or true/false
//!
//! [[state]]
//! name = "theta [rad]"
//! column = "theta"
//! next = "next_theta"        # default: "next_" + column
//!
//! [[state]]
//! name = "theta_dot [rad/s]"
//! column = "theta_dot"
//!
//! [[action]]
//! name = "force [N]"
//! column = "force"
//! min = -50.0
//! max = 50.0
//! levels = 256             # evenly spaced values, 2 to 65536 (older specs: bits = 8)
//!
//! [features]
//! fit = "all"                # all | first-file: the logs of --data the projection is fitted to
//! family = "rbf"             # rbf | polynomial
//! projection = "pca"         # pca | identity
//! zscore = true              # standardise each state variable first
//! components = 1             # principal components kept
//! state_norm = 1.5           # n_pc: coordinate = pc / n_pc (one number, or one per coordinate)
//! state_centres = 5          # per coordinate: a count (grid on [-1, 1]) or a list of positions
//! action_norm = [50.0]       # n_u per action: coordinate = u / n_u
//! action_centres = [6]       # per action: a count (spread over the action's range) or positions
//! sigma = 1.0
//! kernel = "thesis"          # thesis: exp(-|x-c|/2σ²) | gaussian: exp(-|x-c|²/2σ²)
//! limit = 8.0                # state coordinates saturate at ± this (normalised units;
//!                            # default 8, nearer where σ is narrow: see below)
//! ```
//!
//! A `polynomial` feature map takes `terms` (exponents per coordinate, state coordinates then
//! actions, e.g. `[[0, 0, 0], [1, 0, 0], [0, 0, 2]]`) or `degree` (every monomial up to it),
//! defaults to `projection = "identity"`, `zscore = false` and `limit = 1.25` (the most the
//! fixed-point format takes). An optional `[learn]` table sets `epsilon`, `max_iterations`
//! and `ridge` of the learner (a fixed ridge instead of the one chosen from the data).
//!
//! An RBF map's coordinates are kept in kernel units on the microcontroller (normalised units
//! over σ², or over σ for the Gaussian), within ±64 there: a `limit`, an action's extreme
//! or a centre beyond that is refused with the value to give instead, and without `limit`
//! the state saturates at 8 or at the firmware's edge, whichever is nearer.
//!
//! `mirror = true` is refused unless every action's values are symmetric about 0 (code k's
//! value the negative of code L − 1 − k's). `fit = "first-file"` keeps the map where the
//! first log (a random one) puts it when later logs come from an exploring controller near
//! its operating point, whose states would otherwise swing the principal component to them.
//!
//! Every error names the file, line and column and says what was expected; NaN, infinite
//! and missing values are errors, never dropped. Logged actions are snapped to the nearest
//! code of the action grid; how many were off the grid, and by how much, is reported.
//!
//! The parts, one per file: `spec` (the schema serde reads), `check` (its located checks),
//! `config` (spec → training configuration and feature map), `monomials`, `range` (an RBF
//! map's coordinates within the firmware's), `csv` (reading
//! the transitions), `snap` (logged actions → codes, and how far off they were), `report`,
//! `train` (the entry points) and `write` (a built-in plant's spec and transitions, for
//! `bas-train sample`).

mod check;
mod config;
mod csv;
#[cfg(test)]
mod fixtures;
mod monomials;
mod preflight;
mod range;
mod report;
mod snap;
mod spec;
mod train;
mod write;

pub use check::{line_col, MAX_ACTIONS, MAX_STATES};
pub use csv::read_transitions;
pub use monomials::monomials;
pub use preflight::{
    preflight, LinearModel, Preflight, MIN_INDEPENDENT, PREFLIGHT_EPISODES, PREFLIGHT_STEPS,
};
pub use report::Report;
pub use snap::{SnapReport, ON_GRID};
pub use spec::{
    ActionSpec, CentreAxis, Centres, Columns, FeaturesSpec, FitStates, LearnSpec, PerAxis,
    PlantSpec, ProjectionKind, SpecFormulation, SpecKernel, SpecMethod, StateSpec,
};
pub use train::{train_from_files, train_spec};
pub use write::{
    column_name, default_spec_path, sample_to_csv, spec_for_domain, transitions_csv, SampleReport,
    SpecOut,
};
