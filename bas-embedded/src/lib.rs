//! Binary action search on a microcontroller: `no_std`, no allocator, fixed point.
//!
//! A policy trained by `bas-train` arrives as a blob (postcard, with magic, format version
//! and CRC-32, and the tables of its decision path). A [`Controller`] loads it once, in
//! place and without allocating ([`Controller::load`], into a `static` on a
//! microcontroller), and [`Controller::decide`] walks the action tree of Pazis & Lagoudakis —
//! ⌈log2 levels⌉ comparisons per action dimension — by the path the blob says
//! ([`DecisionPath`]), and returns one integer code per action dimension, what a PWM compare
//! register takes. Every decision executes the same instructions whatever the state. It is
//! the one way to decide: the firmware and every host tool go through it, so they agree bit
//! for bit.
//!
//! ```
//! use bas_embedded::{num::input_from_f32, PendulumController};
//! # fn blob() -> &'static [u8] { &[] }
//! let mut controller = PendulumController::new();
//! match controller.load(blob()) {
//!     Ok(()) => {
//!         let state = [input_from_f32(0.05), input_from_f32(-0.2)];
//!         let action = controller.decide(&state).unwrap_or_default();
//!         let _pwm = action.codes.first().copied().unwrap_or(128);
//!     }
//!     Err(e) => { let _ = e; /* refuse to run on a corrupted blob */ }
//! }
//! ```
//!
//! # Readings the controller was not trained on
//!
//! Every reading gives a defined action — never a panic, never a code outside
//! `0..=max_code` of its dimension. The rule is *saturate to the nearest representable
//! state*, in two steps:
//!
//! 1. **The reading.** [`num::input_from_f32`] and [`num::input_from_f64`] convert a reading
//!    to the I16F16 input format by saturation: a value beyond the format (|x| ≥ 32768)
//!    and ±∞ become `I16F16::MAX` / `I16F16::MIN`. NaN, which has no nearest value, reads
//!    as 0 (in the plant's units; a sensor should flag its own failures). Every I16F16 bit
//!    pattern, the integer extremes included, is a valid input.
//! 2. **The state coordinate.** Each coordinate `row · s + offset` (computed in 64-bit
//!    integers, no overflow for any input) is clamped to the blob's `limit` (the trainer
//!    uses ±8 in normalised units for the RBF maps, ±1.25 for the polynomial ones). A state
//!    far outside the trained range therefore acts like the state at the edge of it, on
//!    the same side.
//!
//! So a far-out reading gets the same action as its saturated reading, and a state beyond
//! the trained range the same action as the edge of the range. The action search then runs
//! unchanged. `tests/readings.rs` checks all of this with property tests over the input
//! space (NaN, ±∞, huge values, the I16F16 extremes, arbitrary bit patterns).
//!
//! (The trainer's `f64` twin, [`F64`], reads a NaN *coordinate* as 0; only the fixed-point
//! path above runs on the microcontroller.)
//!
//! # On a core with an FPU
//!
//! With the cargo feature `f32` the crate has a third arithmetic, `F32` (IEEE single
//! precision, module `num::f32`: its conversions from the blob, its kernels and their bounds),
//! and `F32Controller` decides in it: the same blob, the same I16F16 readings and the same
//! rule for them, bit for bit the same decisions on the host as on a Cortex-M4F, in the same
//! instruction count for every state. Fixed point stays the default (`Controller<'a, S, D,
//! F>`) and costs fewer instructions on the same core (README, "The FPU path").
#![cfg_attr(not(test), no_std)]
// Tests may panic: that is how they fail.
#![cfg_attr(
    test,
    allow(
        clippy::unwrap_used,
        clippy::expect_used,
        clippy::panic,
        clippy::indexing_slicing,
        clippy::arithmetic_side_effects
    )
)]

pub mod action;
pub mod blob;
mod controller;
mod decode;
#[cfg(feature = "embed")]
pub mod embed;
mod error;
pub mod features;
mod kernel;
pub mod num;
pub mod policy;
pub mod pwm;
pub mod quantise;
pub mod search;
mod spacing;
#[cfg(feature = "store")]
pub mod store;
// A build without the Gaussian, or without factor tables, leaves parts of the fast path unused.
#[cfg_attr(
    not(all(feature = "kernel-gaussian", feature = "factor-tables")),
    allow(dead_code)
)]
mod tables;

pub use action::{Action, ActionSpace, Dimension};
pub use controller::{Controller, DecisionPath};
pub use error::Error;
pub use features::Features;
pub use kernel::{kernel_available, Kernel};
#[cfg(feature = "f32")]
pub use num::F32;
pub use num::{Arith, Fixed, F64};
pub use policy::{Policy, PolicyParts, Search};

/// A controller for the pendulum: 2 state variables, 1 action dimension, 64 weights.
pub type PendulumController<'a> = Controller<'a, 2, 1, 64>;
/// A controller for the bicycle: 4 state variables, 2 action dimensions, 128 weights.
pub type BicycleController<'a> = Controller<'a, 4, 2, 128>;
/// A controller of generous capacity for any built-in plant (host tools): 8 state
/// variables, 4 action dimensions, 512 weights.
pub type AnyController<'a> = Controller<'a, 8, 4, 512>;
/// A controller deciding in f32 (cargo feature `f32`; for a core with an FPU): `S` state
/// variables, `D` action dimensions, `F` weights.
#[cfg(feature = "f32")]
pub type F32Controller<'a, const S: usize, const D: usize, const F: usize> =
    Controller<'a, S, D, F, F32>;
/// [`PendulumController`] in f32.
#[cfg(feature = "f32")]
pub type PendulumControllerF32<'a> = F32Controller<'a, 2, 1, 64>;
/// [`AnyController`] in f32.
#[cfg(feature = "f32")]
pub type AnyControllerF32<'a> = F32Controller<'a, 8, 4, 512>;
/// Capacity for the pendulum: 2 state variables, 1 action dimension, 64 weights.
pub type PendulumPolicy = Policy<Fixed, 2, 1, 64>;
/// Capacity for the bicycle: 4 state variables, 2 action dimensions, 128 weights.
pub type BicyclePolicy = Policy<Fixed, 4, 2, 128>;
/// A generous capacity for any built-in plant (host tools): 8 state variables,
/// 4 action dimensions, 512 weights.
pub type AnyPolicy = Policy<Fixed, 8, 4, 512>;
/// The f64 twin of [`AnyPolicy`] (what the trainer builds).
pub type AnyPolicyF64 = Policy<F64, 8, 4, 512>;
