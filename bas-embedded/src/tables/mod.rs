//! The Gaussian kernel's fast path: the RBF factorises, the action part is tabled in the blob.
//!
//! With the Gaussian, `exp(-(t_s + t_a)/2) = exp(-t_s/2) · exp(-t_a/2)`: a feature is a state
//! factor `g_i(s)` times an action factor `a_j(p)`, and
//! `V(s, p) = w_0 + Σ_i g_i(s) Σ_j w_ij a_j(p)`. The state part costs one kernel lookup per
//! state cell, *once per decision*; the action part depends only on the search point, which
//! comes from a finite set, so it is tabled when the blob is made.
//!
//! **Action factors.** The search points of an N-bit dimension are the lattice
//! `y(h) = origin + h · step`, h = 0..2^(N+1) - 2 half-codes, and when every action centre
//! of a dimension lies on that lattice (`c = y(o)`, as the thesis's equally spaced grids
//! do), `exp(-(y(h) - c)²/2) = G(|h - o|)` with one table `G(k) = exp(-(k · step)²/2)`
//! shared by the dimension's centres.
//!
//! **Node tables** (one action dimension). A level of the binary search compares the two
//! children `l`, `r` of a node; their difference is
//! `V(s, l) - V(s, r) = Σ_i g_i(s) b_i(node)` with `b_i(node) = Σ_j w_ij (G(|l - o_j|) - G(|r - o_j|))`,
//! a number per tree node and state cell. Tabled for every node, a level costs one
//! multiply-accumulate per *state* cell and nothing else: for the pendulum (5 state cells,
//! 8 bits: 255 nodes) 3.8 KB of tables, 40 products a decision. When the tables of every
//! level would not fit [`MAX_NODE_TABLE_BYTES`], the top levels are tabled and the deeper
//! ones compute `c_j(s) = Σ_i w_ij g_i(s)` once and then cost one product per action cell
//! (`Σ_j c_j (a_j(l) - a_j(r))`, the factors read from `G`).
//!
//! The exporter writes the tables as the blob's trailer (header bytes 10..12, covered by the
//! CRC); a decision reads them in place from the blob (flash on a microcontroller), no copy
//! in RAM. Trailer layout (little endian):
//! ```text
//! 0   4  magic "GLAT"
//! 4   1  action dimensions D (the policy's)
//! 5   1  flags: 1 = the action centres lie off the search lattice (one dimension, node
//!        tables of every level, no factor table, offsets zero)
//! 6   2  reserved, zero
//! 8      per dimension: u16 centres n, u16 table length K, n × i16 centre offsets o (half-codes)
//! ..     per dimension: K × i32, G(k) in Q2.30 for k = 0..K-1 (K = 0 when the node tables
//!        cover every level: the decision never reads a factor then)
//! ..     optional, one dimension only, the node tables: u16 levels L (1..=N), u16 tag 2,
//!        u16 state cells m, u16 reserved zero, L × u8 shifts q_l (one per level), then
//!        (2^L - 1) × m × i24: for every node of the top L levels in heap order (root 0,
//!        children 2i + 1 and 2i + 2), for every state cell, floor(b_i(node) / 2^q_l) with
//!        b_i summed exactly from the weights and the Q2.30 factors; q_l is the smallest
//!        shift that keeps every row's Σ|entry| of level l within 2^22
//! ```
//! [`Tables::read`] checks the layout against the policy (cheap, what a firmware calls);
//! [`Tables::verify`] recomputes every entry from the policy's weights and refuses tables
//! that are not exactly the policy's (what the host tools call, through
//! [`Tables::from_blob`]). The CRC covers the trailer either way.
//!
//! Values on this path are differences `V(l) - V(r)` (w_0 cancels), in a fixed scale per
//! blob and per kind of level: only their signs are used. Accuracy against f64 is tested
//! (`tests` below); the decisions can differ from the generic fixed-point path's, which
//! rounds differently, so the host uses this same path whenever a blob carries the tables.
use crate::action::{Action, Dimension, Node};
use crate::blob::Header;
use crate::error::Error;
use crate::features::{grid_sums, Features, MAX_AXES, MAX_CELLS, MAX_CENTRES};
use crate::kernel::Kernel;
use crate::num::{abs_masked, Arith, Fixed};
use crate::policy::{Policy, Search, StateTerms};
use crate::search::MAX_DIMS;
use fixed::types::I16F16;
use fixed::types::I2F30;
use fixed::types::I8F24;

/// First bytes of a lattice trailer.
pub(crate) const TABLES_MAGIC: [u8; 4] = *b"GLAT";
/// Largest trailer the exporter writes (bytes): beyond it the blob has no fast path.
pub(crate) const MAX_TABLE_BYTES: usize = 16 * 1024;
/// Most bytes the exporter spends on node tables: the levels beyond are computed from the
/// factor tables.
pub(crate) const MAX_NODE_TABLE_BYTES: usize = 8 * 1024;
/// Trailer flag (byte 5): the action centres lie off the search lattice, so the factors are
/// not a function of |h - o| and only node tables of every level serve (one dimension).
pub(super) const FREE_CENTRES: u8 = 1;
/// The tag after the node tables' level count (earlier layouts had 0 and 1 there).
pub(super) const NODE_TAG: u16 = 2;
/// Largest `Σ_i |entry|` of a node table row (entries are 24-bit): the exporter's per-level
/// shift and the reader both hold to it, so that an entry's rounding is at most 2^-22 of its
/// level's largest row, far below the state factors' error.
pub(super) const NODE_ROW_LIMIT: u64 = 1 << 22;
/// Bytes of a node table entry: an i24 `e = h · 2^16 + l`, stored as its low half `l` (u16)
/// and, in a second array, its high byte `h` (i8), so that the entries are read without a
/// division by 3 and the Cortex-M0's products by halves ([`dot_k16_halves`]) get both halves
/// as they are.
pub(super) const NODE_ENTRY: usize = 3;
/// A node table entry from its halves.
#[inline(always)]
pub(super) fn entry24(lo: [u8; 2], hi: u8) -> i32 {
    i32::from(hi as i8)
        .wrapping_mul(1 << 16)
        .wrapping_add(i32::from(u16::from_le_bytes(lo)))
}

/// Where one dimension's table lies in the trailer.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
struct DimTable<'a> {
    centres: usize,
    /// The centres' offsets (half-codes), read once.
    offsets: [i16; MAX_CENTRES],
    /// The table's entries (4 little-endian bytes each), in place in the blob; empty when
    /// the node tables cover every level.
    table: Option<&'a [[u8; 4]]>,
}

/// The action-factor and node tables of a blob, read in place.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Tables<'a> {
    dims: [DimTable<'a>; MAX_DIMS],
    n_dims: usize,
    /// Right shift of the `c_j` (fixed per blob).
    shift: u32,
    /// Levels of the (one) dimension whose comparisons are tabled per state cell.
    node_levels: u32,
    /// State cells per node.
    node_cells: usize,
    /// The node tables' shift `q` per level (what [`verify`](Self::verify) recomputes them
    /// with).
    node_shifts: [u8; crate::action::MAX_DEPTH as usize],
    /// The node tables' low halves: tree nodes in heap order, `node_cells` entries each, in
    /// place.
    node_lo: Option<&'a [[u8; 2]]>,
    /// Their high bytes, in the same order.
    node_hi: Option<&'a [u8]>,
    /// The action centres are off the search lattice (flag [`FREE_CENTRES`]): every level
    /// is tabled, the offsets are unused.
    free: bool,
}

pub(super) use crate::blob::le16;

/// Bits needed for `x` (a loop, at load time: a 64-bit count of leading zeros links a
/// library routine on Cortex-M0; the opaque step keeps the compiler from turning the loop
/// back into one).
pub(super) fn bit_len(mut x: u64) -> u32 {
    let mut n = 0u32;
    while x != 0 {
        x = core::hint::black_box(x >> 1);
        n = n.wrapping_add(1);
    }
    n
}

/// `G(k) = exp(-(k · step)²/2)` in Q2.30, as the exporter tables it (f64 through `libm`,
/// which computes the same bits on every platform).
pub(super) fn factor_q30(k: usize, step: f64) -> i32 {
    let x = k as f64 * step;
    libm::round(libm::exp(-x * x / 2.0) * f64::from(1u32 << 30)) as i32
}

/// The state cells of an RBF grid: the product of the state axes' centre counts.
pub(super) fn state_cells(
    centres: &[heapless::Vec<I8F24, MAX_CENTRES>],
    state_axes: usize,
) -> usize {
    crate::features::cells(centres.get(..state_axes).unwrap_or(centres))
}

/// Every node of the top `levels` levels of `dim`'s search tree in heap order (root first,
/// then its children left before right, level by level): `f(left child's point, right
/// child's point)` (half-codes). Below a leaf that lies above the bottom level, a node is
/// the leaf itself and both points are its own.
pub(super) fn for_each_node(dim: &Dimension, levels: u32, mut f: impl FnMut(u32, u32)) {
    for level in 1..=levels.min(dim.depth()) {
        for p in 0..1u32 << (level.wrapping_sub(1) & 31) {
            // The node: the path's choices from the root, first level highest (1 = right).
            let mut node = Node::root(dim);
            for k in 1..level {
                let right = (p >> (level.wrapping_sub(1).wrapping_sub(k) & 31)) & 1 == 1;
                node = node.choose(if right { 0 } else { u32::MAX });
            }
            let (l, r) = node.children();
            f(l.point(), r.point());
        }
    }
}

/// The level (0-based) of tree node `node` in heap order.
pub(super) fn node_level(node: usize) -> usize {
    usize::BITS
        .wrapping_sub(node.wrapping_add(1).leading_zeros())
        .saturating_sub(1) as usize
}

mod decide;
mod read;
#[cfg(test)]
mod tests;
#[cfg(any(test, feature = "host"))]
mod verify;
mod write;

impl DimTable<'_> {
    /// The factor table (empty when there is none). (The tables are options so that an empty
    /// reader is all zeros: a `static` of it then costs no flash.)
    #[inline(always)]
    pub(super) fn table(&self) -> &[[u8; 4]] {
        self.table.unwrap_or(&[])
    }
}

impl<'a> Tables<'a> {
    /// The node tables' low halves (empty when there are none).
    #[inline(always)]
    pub(super) fn node_lo(&self) -> &'a [[u8; 2]] {
        self.node_lo.unwrap_or(&[])
    }
    /// The node tables' high bytes.
    #[inline(always)]
    pub(super) fn node_hi(&self) -> &'a [u8] {
        self.node_hi.unwrap_or(&[])
    }

    /// No tables: what [`read`](Self::read) fills.
    pub(crate) const EMPTY: Tables<'static> = Tables {
        dims: [DimTable {
            centres: 0,
            offsets: [0; MAX_CENTRES],
            table: None,
        }; MAX_DIMS],
        n_dims: 0,
        shift: 0,
        node_levels: 0,
        node_cells: 0,
        node_shifts: [0; crate::action::MAX_DEPTH as usize],
        node_lo: None,
        node_hi: None,
        free: false,
    };
    /// Back to [`EMPTY`](Self::EMPTY), field by field (an assignment of the constant would
    /// copy it with a library routine on Cortex-M). Not inlined: four callers.
    #[inline(never)]
    pub(crate) fn clear(&mut self) {
        for d in self.dims.iter_mut() {
            d.centres = 0;
            d.offsets = [0; MAX_CENTRES];
            d.table = None;
        }
        self.n_dims = 0;
        self.shift = 0;
        self.node_levels = 0;
        self.node_cells = 0;
        self.node_shifts = [0; crate::action::MAX_DEPTH as usize];
        self.node_lo = None;
        self.node_hi = None;
        self.free = false;
    }

    /// Whether the node tables cover every level of the policy's (one) dimension: then
    /// [`Policy::decide_node_tables`] applies.
    pub(crate) fn tables_every_level(&self, dim: &Dimension) -> bool {
        self.n_dims == 1 && self.node_levels == dim.depth()
    }
    /// The action factor of a centre at offset `o` at half-code `h`, Q2.30.
    #[inline(always)]
    pub(super) fn factor(table: &[[u8; 4]], o: i16, h: u32) -> i32 {
        let k = abs_masked((h as i32).wrapping_sub(i32::from(o))) as usize;
        // In range for every search point (checked when the tables were read).
        table.get(k).map_or(0, |b| i32::from_le_bytes(*b))
    }
}

/// What the tables hold, e.g. "node tables for 8 of 8 levels, 5 state cells a node (3825
/// bytes); dimension 0: 6 centres, no factor table (not needed)".
impl core::fmt::Display for Tables<'_> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        if self.node_levels > 0 {
            write!(
                f,
                "node tables for the top {} level(s), {} state cell(s) a node ({} bytes); ",
                self.node_levels,
                self.node_cells,
                self.node_lo().len().saturating_mul(NODE_ENTRY)
            )?;
        }
        for (j, d) in self.dims.iter().enumerate().take(self.n_dims) {
            if j > 0 {
                f.write_str("; ")?;
            }
            write!(f, "dimension {j}: {} centres, ", d.centres)?;
            match d.table().len() {
                0 => f.write_str("no factor table (not needed)")?,
                n => write!(f, "factor table of {n} entries")?,
            }
        }
        Ok(())
    }
}
