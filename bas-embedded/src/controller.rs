//! The controller: a blob loaded once, and the one way to decide.
//!
//! A blob says how its decisions are computed: a Gaussian policy whose node tables cover
//! every level of the tree decides through them (one product per state cell and level), a
//! Gaussian policy with factor tables through those, any other policy by the general search
//! that evaluates the feature map at both children of every node. [`Controller::load`] reads
//! which, and [`Controller::decide`] takes that path and no other, so every tool that
//! decides through a `Controller` — the firmware, `bas-train act`, `firmware-sim run`, the
//! experiments, the export report — gives the same codes for the same readings.
use crate::action::{Action, ActionSpace};
use crate::error::Error;
#[cfg(feature = "f32")]
use crate::num::F32;
use crate::num::{Arith, Fixed};
use crate::policy::Policy;
use crate::tables::Tables;
use fixed::types::I16F16;

/// How a blob's decisions are computed (what [`Controller::load`] found in it).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum DecisionPath {
    /// Nothing loaded: [`Controller::decide`] refuses.
    Unloaded,
    /// The general search: the feature map at both children of every node (the thesis
    /// kernel, polynomial features, the Q formulation, the baselines).
    General,
    /// Node tables for every level of the one action dimension (the Gaussian fast path).
    NodeTables,
    /// Factor tables (and node tables for the top levels, if any) of a Gaussian grid on the
    /// search lattice.
    Factored,
}

impl DecisionPath {
    /// The bas-embedded cargo feature a build needs to take this path (a firmware built
    /// for one blob enables only that one): `general-search` for
    /// [`General`](Self::General), `kernel-gaussian` for [`NodeTables`](Self::NodeTables),
    /// `factor-tables` (with `kernel-gaussian`) for [`Factored`](Self::Factored).
    pub fn cargo_feature(self) -> &'static str {
        match self {
            DecisionPath::General | DecisionPath::Unloaded => "general-search",
            DecisionPath::NodeTables => "kernel-gaussian",
            DecisionPath::Factored => "factor-tables",
        }
    }
}

/// A policy loaded from a blob, with the tables it carries (read in place from the blob:
/// flash on a microcontroller). `S` state variables, `D` action dimensions, `F` weights at
/// most: capacities, checked against the blob's header when it loads.
///
/// The arithmetic `A` is [`Fixed`] unless said otherwise (`Controller<'a, S, D, F>`, every
/// type alias of the crate but the `…F32` ones). With the cargo feature `f32`,
/// `Controller<'a, S, D, F, F32>` (`F32Controller`) decides in IEEE
/// single precision, for a core with an FPU: it loads the same blob, checks it the same
/// way, converts the policy to f32 once (`Policy::to_f32_into`) and decides through the
/// general search, whatever tables the blob carries (they are integer tables of the
/// fixed-point arithmetic: a Gaussian blob with node tables decides in f32 by the general
/// path, [`DecisionPath::General`]).
///
/// Load it once, into a `static` on a microcontroller ([`new`](Self::new) is `const`, and
/// [`load`](Self::load) fills it in place, with no copy of the policy on the stack), then
/// call [`decide`](Self::decide) at every control step:
///
/// ```
/// use bas_embedded::{num::input_from_f32, Controller};
/// # fn blob() -> &'static [u8] { &[] }
/// let mut controller = Controller::<2, 1, 64>::new();
/// match controller.load(blob()) {
///     Ok(()) => {
///         let readings = [input_from_f32(0.05), input_from_f32(-0.2)];
///         let codes = controller.decide(&readings).map(|a| a.codes).unwrap_or_default();
///         let _pwm = codes.first().copied().unwrap_or(128);
///     }
///     Err(e) => { let _ = e; /* refuse to run on a corrupted blob */ }
/// }
/// ```
#[derive(Debug)]
pub struct Controller<'a, const S: usize, const D: usize, const F: usize, A: Arith = Fixed> {
    policy: Policy<A, S, D, F>,
    /// The blob's tables (fixed point only: empty in an f32 controller).
    tables: Tables<'a>,
    /// The listed values of the blob's dimensions (in place, in the blob). An `Option` so
    /// that an unloaded controller is all zeros: a `static` of it then sits in `.bss`, not
    /// in `.data` with an image in flash (an empty slice's pointer is not null).
    values: Option<&'a [u8]>,
    path: DecisionPath,
}

impl<const S: usize, const D: usize, const F: usize, A: Arith> Controller<'_, S, D, F, A> {
    /// The path [`decide`](Self::decide) takes.
    pub fn path(&self) -> DecisionPath {
        self.path
    }

    /// The action space (ranges and resolution of the codes [`decide`](Self::decide) returns).
    pub fn action_space(&self) -> &ActionSpace<D> {
        &self.policy.action
    }

    /// Number of readings a decision takes.
    pub fn state_len(&self) -> usize {
        usize::from(self.policy.state_len)
    }

    /// The loaded policy (for inspection; decisions go through [`decide`](Self::decide)).
    pub fn policy(&self) -> &Policy<A, S, D, F> {
        &self.policy
    }

    /// Physical value of `code` of action dimension `dim`, whatever its spacing (listed
    /// values are read from the blob): what a log records and an actuator is driven to.
    /// A code past the largest reads as the largest; NaN for a dimension the blob does not
    /// have. Decisions never need it: the search works on codes.
    ///
    /// ```
    /// use bas_embedded::AnyController;
    /// let c = AnyController::new();
    /// assert!(c.action_value(0, 3).is_nan());
    /// ```
    pub fn action_value(&self, dim: usize, code: u16) -> f64 {
        match self.policy.action.dims.get(dim) {
            Some(d) if d.spacing == crate::action::Spacing::Listed => {
                f64::from(crate::blob::listed_value(
                    &self.policy.action,
                    self.values.unwrap_or(&[]),
                    dim,
                    code,
                ))
            }
            _ => self.policy.action_value(dim, code),
        }
    }
}

impl<const S: usize, const D: usize, const F: usize> Default for Controller<'_, S, D, F> {
    fn default() -> Self {
        Self::new()
    }
}

impl<'a, const S: usize, const D: usize, const F: usize> Controller<'a, S, D, F> {
    /// A controller with nothing loaded ([`decide`](Self::decide) refuses until
    /// [`load`](Self::load) succeeds).
    pub const fn new() -> Self {
        Controller {
            policy: Policy::<Fixed, S, D, F>::EMPTY,
            tables: Tables::EMPTY,
            values: None,
            path: DecisionPath::Unloaded,
        }
    }

    /// Load `blob` (made by `bas-train export`) in place: header, CRC, capacities, the
    /// policy, its consistency, and the layout of its tables. On `Err` the controller is
    /// left unloaded. Allocates nothing; the tables stay in `blob`.
    ///
    /// ```
    /// use bas_embedded::{AnyController, Error};
    /// let mut c = AnyController::new();
    /// assert_eq!(c.load(b"not a blob at all"), Err(Error::BadMagic));
    /// assert!(c.decide(&[]).is_err());
    /// ```
    pub fn load(&mut self, blob: &'a [u8]) -> Result<(), Error> {
        self.path = DecisionPath::Unloaded;
        // (Each result is returned as it is, not rebuilt from its error: on Cortex-M0 that
        // move links a memory-copy routine.)
        self.values = None;
        match self.policy.load_blob_values(blob) {
            Ok(values) => self.values = Some(values),
            Err(e) => {
                self.tables.clear();
                return Err(e);
            }
        }
        let read = self.read_tables(blob);
        if read.is_err() {
            self.path = DecisionPath::Unloaded;
            self.policy.clear();
            self.tables.clear();
        }
        read
    }

    /// Which tables the blob carries, and so which path its decisions take (into
    /// `self.path`); refuses a blob whose path this build leaves out.
    fn read_tables(&mut self, blob: &'a [u8]) -> Result<(), Error> {
        #[cfg(feature = "kernel-gaussian")]
        if self.tables.read(blob, &self.policy)? {
            let every = self
                .policy
                .action
                .dims
                .first()
                .is_some_and(|d| self.tables.tables_every_level(d));
            if !every && !cfg!(feature = "factor-tables") {
                return Err(Error::Invalid(
                    "trailer: factor tables, which this build leaves out (feature factor-tables)",
                ));
            }
            self.path = if every {
                DecisionPath::NodeTables
            } else {
                DecisionPath::Factored
            };
            return Ok(());
        }
        #[cfg(not(feature = "kernel-gaussian"))]
        // (The header was checked by the policy's loader: its trailer length is bytes 10..12,
        // read without checking the CRC a second time.)
        if crate::blob::le16(blob, 10).unwrap_or(0) != 0 {
            return Err(Error::Invalid(
                "trailer: this build leaves the tabled paths out (feature kernel-gaussian)",
            ));
        }
        if cfg!(feature = "general-search") {
            self.path = DecisionPath::General;
            Ok(())
        } else {
            Err(Error::Invalid(
                "blob: needs the general search, which this build leaves out \
                 (feature general-search)",
            ))
        }
    }

    /// The controller loaded from `blob` (by value: on a host; a microcontroller loads into
    /// a `static` with [`load`](Self::load)).
    pub fn from_blob(blob: &'a [u8]) -> Result<Self, Error> {
        let mut c = Self::new();
        c.load(blob)?;
        Ok(c)
    }

    /// The action for one set of readings (`state_len` of them, I16F16 in the plant's units:
    /// [`input_from_f32`](crate::num::input_from_f32) converts a reading by the crate's rule
    /// for readings out of range): one code per action dimension, each within
    /// `0..=max_code`. Every call executes the same instructions whatever the readings.
    ///
    /// `Err(StateLength)` when the count is wrong, `Err(Invalid)` when nothing is loaded.
    #[inline(never)]
    // A build with no decision path (`--no-default-features`, e.g. only `store`) refuses.
    #[cfg_attr(
        not(any(feature = "kernel-gaussian", feature = "general-search")),
        allow(unused_variables)
    )]
    pub fn decide(&self, readings: &[I16F16]) -> Result<Action<D>, Error> {
        match self.path {
            #[cfg(feature = "kernel-gaussian")]
            DecisionPath::NodeTables => self.policy.decide_node_tables(&self.tables, readings),
            #[cfg(all(feature = "kernel-gaussian", feature = "factor-tables"))]
            DecisionPath::Factored => self.policy.decide_factored(&self.tables, readings),
            #[cfg(feature = "general-search")]
            DecisionPath::General => self.policy.decide_general(readings),
            _ => Err(Error::Invalid("controller: no blob loaded")),
        }
    }

    /// What the blob's tables hold, e.g. "node tables for the top 8 level(s), …" (empty
    /// when it has none).
    pub fn tables(&self) -> impl core::fmt::Display + '_ {
        &self.tables
    }

    /// Recompute every table entry from the policy's weights and refuse tables that are not
    /// exactly the policy's (a blob altered with a valid CRC). Evaluates `exp` in f64 for
    /// every entry: what host tools do after [`load`](Self::load); a firmware relies on the
    /// CRC.
    #[cfg(feature = "host")]
    pub fn verify(&self) -> Result<(), Error> {
        match self.path {
            DecisionPath::NodeTables | DecisionPath::Factored => self.tables.verify(&self.policy),
            _ => Ok(()),
        }
    }

    /// The largest error of one comparison of the search, dimension `dim` at its level
    /// `level` (1-based), against f64 arithmetic on the same weights (the blob's,
    /// dequantised) and the same readings, in value units: a comparison whose f64 margin
    /// `|V(left) - V(right)|` exceeds it is decided as in f64. What the export report
    /// classifies disagreements by.
    ///
    /// Node-table levels: the entries' rounding and the state factors' error times the
    /// level's largest row (see the tables). Other levels: `2 ε Σ|w|` over the weights of
    /// features other than the constant (which is exact), with ε the largest
    /// error of one feature: the kernel table's (tested in `num`), the coordinates'
    /// rounding times the kernel's steepest slope, and the squared distances' truncation.
    #[cfg(feature = "host")]
    pub fn comparison_bound(&self, dim: usize, level: u32) -> f64 {
        use crate::features::Features;
        use crate::kernel::{GAUSSIAN_KERNEL_ERROR, THESIS_KERNEL_ERROR};
        use crate::Kernel;
        let p = &self.policy;
        let scale = libm::exp2(-f64::from(p.weight_exp));
        let sum_w: f64 = p
            .weights
            .iter()
            .enumerate()
            .filter(|(i, _)| !p.is_constant_weight(*i))
            .map(|(_, w)| f64::from(w.unsigned_abs()))
            .sum::<f64>()
            * scale;
        let Rounding { state_dx, dx, dt } = self.rounding();
        let gaussian_slope = libm::exp(-0.5);
        let feature_error = match &p.features {
            Features::Rbf {
                kernel: Kernel::Gaussian,
                ..
            } => GAUSSIAN_KERNEL_ERROR + gaussian_slope * dx + 0.5 * dt,
            // exp(-√t/2): slope 1/2 in the distance, and √dt / 2 from the truncation of t
            // (the worst case, at t = 0).
            Features::Rbf { .. } => THESIS_KERNEL_ERROR + 0.5 * dx + 0.5 * libm::sqrt(dt),
            // Monomials of degree ≤ 4 of coordinates ≤ 1.25: the products' truncation and
            // the coordinates' rounding times the steepest slope, 4 · 1.25³.
            Features::Poly { .. } => 4.0 * libm::exp2(-30.0) + 4.0 * 1.953_125 * dx,
        };
        if dim == 0
            && (self.path == DecisionPath::NodeTables || self.path == DecisionPath::Factored)
        {
            let factor_error = GAUSSIAN_KERNEL_ERROR
                + gaussian_slope * p.state_axes.len() as f64 * state_dx
                + 0.5 * dt;
            if let Some(b) = self
                .tables
                .node_level_bound(level, p.weight_exp, factor_error)
            {
                return b;
            }
        }
        2.0 * feature_error * sum_w
    }

    /// The largest error of one RBF feature of the general search against f64 (same
    /// weights, same readings), given the feature's f64 value `phi` at the node: the kernel
    /// table's error, the coordinates' rounding times the kernel's slope, and the squared
    /// distance's truncation `δt` through the kernel's slope at that distance (for the
    /// thesis kernel `½ min(√δt, δt / 2√t)`, finite at t = 0). What the export report
    /// bounds a general-search comparison with, feature by feature:
    /// `Σ_i |w_i| (e(φ_i(left)) + e(φ_i(right)))`. `None` for polynomial features.
    #[cfg(feature = "host")]
    pub fn feature_error(&self, phi: f64) -> Option<f64> {
        use crate::features::Features;
        use crate::kernel::{GAUSSIAN_KERNEL_ERROR, THESIS_KERNEL_ERROR};
        use crate::Kernel;
        let p = &self.policy;
        let Rounding { dx, dt, .. } = self.rounding();
        // A distance whose square reaches 128 (the saturation of one axis's square) may be
        // computed as 128: the kernel's value there bounds the difference.
        let Features::Rbf { kernel, .. } = &p.features else {
            return None;
        };
        let ln = if phi > 0.0 {
            (-2.0 * libm::log(phi)).max(0.0)
        } else {
            f64::INFINITY
        };
        Some(match kernel {
            Kernel::Thesis => {
                // k = exp(-r/2), r = √t = -2 ln k.
                let r = ln;
                let trunc = 0.5 * libm::sqrt(dt).min(dt / (2.0 * r));
                let sat = if r * r >= 128.0 {
                    libm::exp(-libm::sqrt(128.0) / 2.0)
                } else {
                    0.0
                };
                THESIS_KERNEL_ERROR + 0.5 * dx + trunc + sat
            }
            Kernel::Gaussian => {
                // k = exp(-t/2), t = -2 ln k.
                let sat = if ln >= 128.0 { libm::exp(-64.0) } else { 0.0 };
                GAUSSIAN_KERNEL_ERROR + libm::exp(-0.5) * dx + 0.5 * dt + sat
            }
        })
    }

    /// What fixed point rounds before a kernel sees it (see [`Rounding`]).
    #[cfg(feature = "host")]
    fn rounding(&self) -> Rounding {
        let p = &self.policy;
        let unit = libm::exp2(-24.0);
        let state_dx = f64::from(p.state_len) * unit;
        Rounding {
            state_dx,
            dx: p.state_axes.len() as f64 * state_dx + p.action_axes.len() as f64 * unit,
            dt: p.state_axes.len().saturating_add(p.action_axes.len()) as f64 * unit,
        }
    }
}

#[cfg(feature = "f32")]
impl<const S: usize, const D: usize, const F: usize> Default for Controller<'_, S, D, F, F32> {
    fn default() -> Self {
        Self::new()
    }
}

#[cfg(feature = "f32")]
impl<'a, const S: usize, const D: usize, const F: usize> Controller<'a, S, D, F, F32> {
    /// An f32 controller with nothing loaded ([`decide`](Self::decide) refuses until
    /// [`load`](Self::load) succeeds).
    pub const fn new() -> Self {
        Controller {
            policy: Policy::<F32, S, D, F>::EMPTY,
            tables: Tables::EMPTY,
            values: None,
            path: DecisionPath::Unloaded,
        }
    }

    /// Load `blob` as the fixed-point controller does (header, CRC, capacities, the policy
    /// and its consistency), then convert the policy to f32 into `self`
    /// ([`Policy::to_f32_into`]). The blob's tables are not read (the CRC covers them; an
    /// f32 decision does not use them). The fixed-point policy is decoded on the stack,
    /// once. On `Err` the controller is left unloaded.
    ///
    /// ```
    /// use bas_embedded::{AnyControllerF32, Error};
    /// let mut c = AnyControllerF32::new();
    /// assert_eq!(c.load(b"not a blob at all"), Err(Error::BadMagic));
    /// assert!(c.decide(&[]).is_err());
    /// ```
    pub fn load(&mut self, blob: &'a [u8]) -> Result<(), Error> {
        self.path = DecisionPath::Unloaded;
        let mut fixed = Policy::<Fixed, S, D, F>::EMPTY;
        let values = fixed.load_blob_values(blob)?;
        if !cfg!(feature = "general-search") {
            return Err(Error::Invalid(
                "blob: an f32 controller decides by the general search, which this build \
                 leaves out (feature general-search)",
            ));
        }
        fixed.to_f32_into(&mut self.policy);
        self.values = Some(values);
        self.path = DecisionPath::General;
        Ok(())
    }

    /// The f32 controller loaded from `blob` (by value: on a host).
    pub fn from_blob(blob: &'a [u8]) -> Result<Self, Error> {
        let mut c = Self::new();
        c.load(blob)?;
        Ok(c)
    }

    /// The action for one set of readings, as the fixed-point controller's
    /// [`decide`](Controller::decide) takes them (I16F16, converted to f32 as
    /// [`reading_f32`](crate::num::reading_f32) says), decided in f32 through the general
    /// search. Every call executes the same instructions whatever the readings (on a core
    /// with an FPU: without one each f32 operation is a library call).
    ///
    /// `Err(StateLength)` when the count is wrong, `Err(Invalid)` when nothing is loaded.
    #[inline(never)]
    pub fn decide(&self, readings: &[I16F16]) -> Result<Action<D>, Error> {
        match self.path {
            #[cfg(feature = "general-search")]
            DecisionPath::General => self.policy.decide_general(readings),
            _ => Err(Error::Invalid("controller: no blob loaded")),
        }
    }
}

/// The rounding of a feature's inputs in fixed point, the terms of the error bounds.
#[cfg(feature = "host")]
struct Rounding {
    /// One state coordinate's: a 2^-24 truncation per product of its projection.
    state_dx: f64,
    /// All coordinates' together: the state axes', plus 2^-24 per search point (action axis).
    dx: f64,
    /// A squared distance's: 2^-24 per axis, summed over the axes.
    dt: f64,
}
