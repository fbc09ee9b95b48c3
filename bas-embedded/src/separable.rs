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
//! [`Lattice::read`] checks the layout against the policy (cheap, what a firmware calls);
//! [`Lattice::verify`] recomputes every entry from the policy's weights and refuses tables
//! that are not exactly the policy's (what the host tools call, through
//! [`Lattice::from_blob`]). The CRC covers the trailer either way.
//!
//! Values on this path are differences `V(l) - V(r)` (w_0 cancels), in a fixed scale per
//! blob and per kind of level: only their signs are used. Accuracy against f64 is tested
//! (`tests` below); the decisions can differ from the generic fixed-point path's, which
//! rounds differently, so the host uses this same path whenever a blob carries the tables.
use crate::action::{Action, Dimension};
use crate::blob::Header;
use crate::error::Error;
use crate::features::{grid_sums, Features, Kernel, MAX_AXES, MAX_CELLS, MAX_CENTRES};
use crate::num::{abs_masked, Arith, Fixed};
use crate::policy::{Policy, Search, StateTerms};
use crate::search::MAX_DIMS;
use fixed::types::I16F16;
use fixed::types::I2F30;
use fixed::types::I8F24;

/// First bytes of a lattice trailer.
pub const LATTICE_MAGIC: [u8; 4] = *b"GLAT";
/// Largest trailer the exporter writes (bytes): beyond it the blob has no fast path.
pub const MAX_LATTICE_BYTES: usize = 16 * 1024;
/// Most bytes the exporter spends on node tables: the levels beyond are computed from the
/// factor tables.
pub const MAX_NODE_TABLE_BYTES: usize = 8 * 1024;
/// Trailer flag (byte 5): the action centres lie off the search lattice, so the factors are
/// not a function of |h - o| and only node tables of every level serve (one dimension).
const FREE_CENTRES: u8 = 1;
/// The tag after the node tables' level count (earlier layouts had 0 and 1 there).
const NODE_TAG: u16 = 2;
/// Largest `Σ_i |entry|` of a node table row (entries are 24-bit): the exporter's per-level
/// shift and the reader both hold to it, so that an entry's rounding is at most 2^-22 of its
/// level's largest row, far below the state factors' error.
const NODE_ROW_LIMIT: u64 = 1 << 22;
/// Bytes of a node table entry: an i24 `e = h · 2^16 + l`, stored as its low half `l` (u16)
/// and, in a second array, its high byte `h` (i8), so that the entries are read without a
/// division by 3 and the Cortex-M0's products by halves ([`dot_k16_halves`]) get both halves
/// as they are.
const NODE_ENTRY: usize = 3;
/// A node table entry from its halves.
#[inline(always)]
fn entry24(lo: [u8; 2], hi: u8) -> i32 {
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
pub struct Lattice<'a> {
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
    node_shifts: [u8; crate::action::MAX_BITS as usize],
    /// The node tables' low halves: tree nodes in heap order, `node_cells` entries each, in
    /// place.
    node_lo: Option<&'a [[u8; 2]]>,
    /// Their high bytes, in the same order.
    node_hi: Option<&'a [u8]>,
    /// The action centres are off the search lattice (flag [`FREE_CENTRES`]): every level
    /// is tabled, the offsets are unused.
    free: bool,
}

fn rd16(b: &[u8], at: usize) -> Option<u16> {
    let x = b.get(at..at.checked_add(2)?)?;
    Some(u16::from_le_bytes(<[u8; 2]>::try_from(x).ok()?))
}

/// Bits needed for `x` (a loop, at load time: a 64-bit count of leading zeros links a
/// library routine on Cortex-M0; the opaque step keeps the compiler from turning the loop
/// back into one).
fn bit_len(mut x: u64) -> u32 {
    let mut n = 0u32;
    while x != 0 {
        x = core::hint::black_box(x >> 1);
        n = n.wrapping_add(1);
    }
    n
}

/// `G(k) = exp(-(k · step)²/2)` in Q2.30, as the exporter tables it (f64 through `libm`,
/// which computes the same bits on every platform).
fn factor_q30(k: usize, step: f64) -> i32 {
    let x = k as f64 * step;
    libm::round(libm::exp(-x * x / 2.0) * f64::from(1u32 << 30)) as i32
}

/// The state cells of an RBF grid (the product of the state axes' centre counts) and its
/// action cells (the product of the rest).
fn cells(centres: &[heapless::Vec<I8F24, MAX_CENTRES>], state_axes: usize) -> (usize, usize) {
    let (s, a) = centres.split_at(state_axes.min(centres.len()));
    let product = |c: &[heapless::Vec<I8F24, MAX_CENTRES>]| {
        c.iter().fold(1usize, |n, x| n.saturating_mul(x.len()))
    };
    (product(s), product(a))
}

/// Every node of the top `levels` levels of `dim`'s search tree in heap order (root first,
/// then its children left before right, level by level): `f(search point, half-step to the
/// children)`.
fn for_each_node(dim: &Dimension, levels: u32, mut f: impl FnMut(u32, u32)) {
    let n = u32::from(dim.bits);
    for level in 1..=levels.min(n) {
        let step = 1u32 << (n.wrapping_sub(level) & 31);
        for p in 0..1u32 << (level.wrapping_sub(1) & 31) {
            // The node's search point: the path's choices, first level highest (1 = right).
            let mut here = dim.middle();
            for k in 1..level {
                let s = 1u32 << (n.wrapping_sub(k) & 31);
                here = if (p >> (level.wrapping_sub(1).wrapping_sub(k) & 31)) & 1 == 1 {
                    here.wrapping_add(s)
                } else {
                    here.wrapping_sub(s)
                };
            }
            f(here, step);
        }
    }
}

/// The level (0-based) of tree node `node` in heap order.
fn node_level(node: usize) -> usize {
    usize::BITS
        .wrapping_sub(node.wrapping_add(1).leading_zeros())
        .saturating_sub(1) as usize
}

/// The exact node-table sums `b_i(node) = Σ_j w_ij (a_j(l) - a_j(r))` of the
/// one-dimensional `policy` (nodes in heap order, state cells innermost), with `na` action
/// centres whose factor at half-code `h` is `factor(h, j)` (Q2.30). `None` when the policy is
/// not of that shape.
fn node_sums<const S: usize, const D: usize, const F: usize>(
    policy: &Policy<Fixed, S, D, F>,
    na: usize,
    factor: impl Fn(u32, usize) -> i128,
    levels: u32,
    mut f: impl FnMut(i128),
) -> Option<()> {
    let dim = policy.action.dims.first()?;
    if na == 0 || na > MAX_CENTRES {
        return None;
    }
    let w = policy.weights.get(1..)?;
    for_each_node(dim, levels, |here, s| {
        let mut d = [0i128; MAX_CENTRES];
        for (j, dj) in d.iter_mut().enumerate().take(na) {
            *dj = factor(here.wrapping_sub(s), j).wrapping_sub(factor(here.wrapping_add(s), j));
        }
        for row in w.chunks_exact(na) {
            let x = row.iter().zip(&d).fold(0i128, |acc, (wi, dj)| {
                acc.wrapping_add(i128::from(*wi).wrapping_mul(*dj))
            });
            f(x);
        }
    });
    Some(())
}

/// A node-table entry: the exact sum `x` in units of 2^q, rounded to nearest (so that the
/// entries' rounding errors have no common sign that would bias every comparison one way).
fn node_entry(x: i128, q: u8) -> i128 {
    match q {
        0 => x,
        q => x.wrapping_add(1i128 << (q.wrapping_sub(1) & 127)) >> (q & 127),
    }
}

/// The action factor `G(|h - o|)` of a centre on the search lattice at offset `o`, Q2.30.
fn lattice_factor(h: u32, o: i16, step: f64) -> i128 {
    let k = (i64::from(h).wrapping_sub(i64::from(o))).unsigned_abs() as usize;
    i128::from(factor_q30(k, step))
}

/// The action factor `exp(-(y(h) - c)²/2)` of centre `c` anywhere (off the lattice) at
/// half-code `h` of `axis`, Q2.30, from the fixed-point policy's own numbers (f64 through
/// `libm`: the same bits on every platform).
fn free_factor(axis: &crate::policy::ActionAxis<Fixed>, c: I8F24, h: u32) -> i128 {
    let x =
        axis.origin.to_num::<f64>() + f64::from(h) * axis.step.to_num::<f64>() - c.to_num::<f64>();
    i128::from(libm::round(libm::exp(-x * x / 2.0) * f64::from(1u32 << 30)) as i32)
}

impl DimTable<'_> {
    /// The factor table (empty when there is none). (The tables are options so that an empty
    /// reader is all zeros: a `static` of it then costs no flash.)
    #[inline(always)]
    fn table(&self) -> &[[u8; 4]] {
        self.table.unwrap_or(&[])
    }
}

impl<'a> Lattice<'a> {
    /// The node tables' low halves (empty when there are none).
    #[inline(always)]
    fn node_lo(&self) -> &'a [[u8; 2]] {
        self.node_lo.unwrap_or(&[])
    }
    /// The node tables' high bytes.
    #[inline(always)]
    fn node_hi(&self) -> &'a [u8] {
        self.node_hi.unwrap_or(&[])
    }

    /// No tables: what [`read`](Self::read) fills.
    pub const EMPTY: Lattice<'static> = Lattice {
        dims: [DimTable {
            centres: 0,
            offsets: [0; MAX_CENTRES],
            table: None,
        }; MAX_DIMS],
        n_dims: 0,
        shift: 0,
        node_levels: 0,
        node_cells: 0,
        node_shifts: [0; crate::action::MAX_BITS as usize],
        node_lo: None,
        node_hi: None,
        free: false,
    };

    /// The tables of `blob` (already loaded into `policy`), or `None` when the blob has none:
    /// [`read`](Self::read), then [`verify`](Self::verify). What the host tools call.
    pub fn from_blob<const S: usize, const D: usize, const F: usize>(
        blob: &'a [u8],
        policy: &Policy<Fixed, S, D, F>,
    ) -> Result<Option<Self>, Error> {
        let mut lat = Lattice::EMPTY;
        if !lat.read(blob, policy)? {
            return Ok(None);
        }
        lat.verify(policy)?;
        Ok(Some(lat))
    }

    /// The tables of `blob` into `self`, in place (a firmware keeps the reader in one place
    /// instead of moving it, which would link a memory-copy routine); `Ok(false)` when the
    /// blob has no tables (`self` is then [`EMPTY`](Self::EMPTY)). Checks the layout against
    /// the policy, not the values (see [`verify`](Self::verify)).
    pub fn read<const S: usize, const D: usize, const F: usize>(
        &mut self,
        blob: &'a [u8],
        policy: &Policy<Fixed, S, D, F>,
    ) -> Result<bool, Error> {
        let r = self.fill(blob, policy);
        if !matches!(r, Ok(true)) {
            self.clear();
        }
        r
    }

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
        self.node_shifts = [0; crate::action::MAX_BITS as usize];
        self.node_lo = None;
        self.node_hi = None;
        self.free = false;
    }

    /// Whether the node tables cover every level of the policy's (one) dimension: then
    /// [`Policy::decide_tabled`] applies.
    pub fn tables_every_level(&self, dim: &Dimension) -> bool {
        self.n_dims == 1 && self.node_levels == u32::from(dim.bits)
    }

    /// The body of [`read`](Self::read) (leaves `self` partly filled on an error).
    fn fill<const S: usize, const D: usize, const F: usize>(
        &mut self,
        blob: &'a [u8],
        policy: &Policy<Fixed, S, D, F>,
    ) -> Result<bool, Error> {
        self.clear();
        let lat = self;
        let header = Header::read(blob)?;
        let t = header.trailer(blob);
        if t.is_empty() {
            return Ok(false);
        }
        let bad = Error::Invalid("trailer: lattice tables do not fit the policy");
        if t.get(0..4) != Some(&LATTICE_MAGIC[..]) {
            return Err(Error::Invalid("trailer: not lattice tables"));
        }
        let Features::Rbf {
            kernel: Kernel::Gaussian,
            centres,
        } = &policy.features
        else {
            return Err(bad);
        };
        let nd = policy.action.dims.len();
        let flags = t.get(5).copied().unwrap_or(0);
        if policy.search != Search::BinaryV
            || usize::from(t.get(4).copied().unwrap_or(0)) != nd
            || nd > MAX_DIMS
            || flags & !FREE_CENTRES != 0
            || t.get(6..8) != Some(&[0, 0][..])
        {
            return Err(bad);
        }
        lat.free = flags & FREE_CENTRES != 0;
        let action_centres = centres.get(policy.state_axes.len()..).unwrap_or(&[]);
        lat.n_dims = nd;
        // Where each dimension's offsets lie and how long its table is (parsing only).
        let mut offsets_at = [0usize; MAX_DIMS];
        let mut lens = [0usize; MAX_DIMS];
        let mut at = 8usize;
        for (j, ((slot, off), len_slot)) in lat
            .dims
            .iter_mut()
            .zip(offsets_at.iter_mut())
            .zip(lens.iter_mut())
            .enumerate()
            .take(nd)
        {
            let n = usize::from(rd16(t, at).ok_or(bad)?);
            let len = usize::from(rd16(t, at.saturating_add(2)).ok_or(bad)?);
            let cs = action_centres.get(j).ok_or(bad)?;
            if n != cs.len() || n == 0 || n > MAX_CENTRES {
                return Err(bad);
            }
            slot.centres = n;
            *len_slot = len;
            *off = at.saturating_add(4);
            at = at.saturating_add(4).saturating_add(n.saturating_mul(2));
        }
        for (j, ((slot, off), len)) in lat
            .dims
            .iter_mut()
            .zip(offsets_at)
            .zip(lens)
            .enumerate()
            .take(nd)
        {
            let table_at = at;
            at = at.saturating_add(len.saturating_mul(4));
            let (entries, rest) = t.get(table_at..at).ok_or(bad)?.as_chunks::<4>();
            if !rest.is_empty() || entries.len() != len {
                return Err(bad);
            }
            slot.table = Some(entries);
            // Every search point of the dimension must find its distance in the table.
            let top = i32::from(policy.action.dims.get(j).ok_or(bad)?.max_code()).saturating_mul(2);
            for c in 0..slot.centres {
                let o = rd16(t, off.saturating_add(c.saturating_mul(2))).ok_or(bad)? as i16;
                let reach = i32::from(o).max(top.saturating_sub(i32::from(o)));
                if reach < 0 || (len > 0 && reach as usize >= len) {
                    return Err(bad);
                }
                *slot.offsets.get_mut(c).ok_or(bad)? = o;
            }
        }
        if at < t.len() {
            // The node tables (one dimension).
            let (Some(dim), 1) = (policy.action.dims.first(), nd) else {
                return Err(bad);
            };
            let levels = u32::from(rd16(t, at).ok_or(bad)?);
            if rd16(t, at.saturating_add(2)) != Some(NODE_TAG) {
                return Err(Error::Invalid(
                    "trailer: lattice tables of another layout (export the model again)",
                ));
            }
            let m = usize::from(rd16(t, at.saturating_add(4)).ok_or(bad)?);
            let (state_cells, _) = cells(centres, policy.state_axes.len());
            if levels == 0
                || levels > u32::from(dim.bits)
                || m != state_cells
                || t.get(at.saturating_add(6)..at.saturating_add(8)) != Some(&[0, 0][..])
            {
                return Err(bad);
            }
            let shifts_at = at.saturating_add(8);
            let start = shifts_at.saturating_add(levels as usize);
            for (slot, q) in lat
                .node_shifts
                .iter_mut()
                .zip(t.get(shifts_at..start).ok_or(bad)?)
            {
                if *q > 100 {
                    return Err(bad);
                }
                *slot = *q;
            }
            let count = ((1usize << levels).wrapping_sub(1)).saturating_mul(m);
            let hi_at = start.saturating_add(count.saturating_mul(2));
            at = hi_at.saturating_add(count);
            let (lo, rest) = t.get(start..hi_at).ok_or(bad)?.as_chunks::<2>();
            let hi = t.get(hi_at..at).ok_or(bad)?;
            if !rest.is_empty() || lo.len() != count || hi.len() != count {
                return Err(bad);
            }
            // Every row's Σ|entry| within the limit (a running sum, reset every m entries: a
            // zip of two `chunks` would divide, a library call on Cortex-M0).
            let (mut sum, mut i) = (0u64, 0usize);
            for (l, h) in lo.iter().zip(hi) {
                sum = sum.saturating_add(u64::from(entry24(*l, *h).unsigned_abs()));
                i = i.wrapping_add(1);
                if sum > NODE_ROW_LIMIT {
                    return Err(bad);
                }
                if i == m {
                    (sum, i) = (0, 0);
                }
            }
            lat.node_levels = levels;
            lat.node_cells = m;
            lat.node_lo = Some(lo);
            lat.node_hi = Some(hi);
        }
        if at != t.len() {
            return Err(bad);
        }
        // A dimension without its factor table needs the node tables of every level.
        let every = policy
            .action
            .dims
            .first()
            .is_some_and(|d| lat.tables_every_level(d));
        if (lat.free || lat.dims.iter().take(nd).any(|d| d.table().is_empty())) && !every {
            return Err(bad);
        }
        if lat.free && lat.dims.iter().take(nd).any(|d| !d.table().is_empty()) {
            return Err(bad);
        }
        // c_j = Σ_i w_ij g_i with g ≤ 2^30: |c_j| ≤ Σ|w| · 2^30; shift so that Σ_j |c_j| < 2^31.
        let total: u64 = policy
            .weights
            .iter()
            .skip(1)
            .map(|w| u64::from(w.unsigned_abs()))
            .fold(0u64, u64::saturating_add);
        let shift = bit_len(total).saturating_add(30).saturating_sub(31);
        lat.shift = shift;
        Ok(true)
    }

    /// Check every entry against what the exporter computes from `policy` (the one read
    /// with): each factor `G(k)`, and each node table entry summed again from the weights.
    /// Refuses tables that are not exactly the policy's, so that a blob whose tables were
    /// altered (with a valid CRC) cannot decide otherwise than its weights say. It evaluates
    /// `exp` in f64 for every entry: cheap on a host, slow on a microcontroller without a
    /// floating-point unit (a firmware may skip it: the CRC still covers the tables).
    pub fn verify<const S: usize, const D: usize, const F: usize>(
        &self,
        policy: &Policy<Fixed, S, D, F>,
    ) -> Result<(), Error> {
        let bad = Error::Invalid("trailer: lattice tables are not the policy's");
        for (d, axis) in self.dims.iter().zip(&policy.action_axes).take(self.n_dims) {
            let step = axis.step.to_num::<f64>();
            for (k, e) in d.table().iter().enumerate() {
                if i32::from_le_bytes(*e) != factor_q30(k, step) {
                    return Err(bad);
                }
            }
        }
        if self.node_levels > 0 {
            let d = self.dims.first().ok_or(bad)?;
            let mut want = self.node_lo().iter().zip(self.node_hi());
            let mut ok = true;
            let factor = policy.action_factor(self.free, &d.offsets).ok_or(bad)?;
            let mut k = 0usize;
            node_sums(policy, d.centres, factor, self.node_levels, |x| {
                let q = self
                    .node_shifts
                    .get(node_level(k.checked_div(self.node_cells).unwrap_or(0)))
                    .copied();
                k = k.wrapping_add(1);
                let e = want.next().map(|(l, h)| i128::from(entry24(*l, *h)));
                ok &= e.is_some() && e == q.map(|q| node_entry(x, q));
            })
            .ok_or(bad)?;
            if !ok || want.next().is_some() {
                return Err(bad);
            }
        }
        Ok(())
    }

    /// The largest error of a node-table comparison at tree level `level` (1-based) against
    /// f64 arithmetic on the same weights and readings, in value units: each entry's
    /// rounding (half a unit of the level, times a state factor ≤ 1, per state cell) plus
    /// the state factors' error `factor_error` times the level's largest row Σ_i |e_i|.
    /// `None` for a level without node tables.
    #[cfg(feature = "host")]
    pub(crate) fn node_level_bound(
        &self,
        level: u32,
        weight_exp: i8,
        factor_error: f64,
    ) -> Option<f64> {
        if level == 0 || level > self.node_levels {
            return None;
        }
        let q = *self.node_shifts.get((level as usize).wrapping_sub(1))?;
        // An entry's unit in value units: 2^q raw weights times a Q2.30 factor difference.
        let unit = libm::exp2(f64::from(q) - 30.0 - f64::from(weight_exp));
        let m = self.node_cells;
        let width = 1usize << (level.wrapping_sub(1) & 31);
        let first = width.wrapping_sub(1);
        let mut row_max = 0u64;
        for node in first..first.wrapping_add(width) {
            let at = node.wrapping_mul(m);
            let end = at.wrapping_add(m);
            let row: u64 = self
                .node_lo()
                .get(at..end)?
                .iter()
                .zip(self.node_hi().get(at..end)?)
                .map(|(l, h)| u64::from(entry24(*l, *h).unsigned_abs()))
                .fold(0, u64::saturating_add);
            row_max = row_max.max(row);
        }
        Some(unit * (0.5 * m as f64 + row_max as f64 * factor_error))
    }

    /// The action factor of a centre at offset `o` at half-code `h`, Q2.30.
    #[inline(always)]
    fn factor(table: &[[u8; 4]], o: i16, h: u32) -> i32 {
        let k = abs_masked((h as i32).wrapping_sub(i32::from(o))) as usize;
        // In range for every search point (checked when the tables were read).
        table.get(k).map_or(0, |b| i32::from_le_bytes(*b))
    }

    /// `V(l) - V(r)` of tree node `node` from its node table: `Σ_i k_i b_i(node)` over the
    /// state factors `k`, the Gaussian's Q10.22 (raw bits, 0..=2^22), exact.
    #[inline(always)]
    fn node_diff(&self, node: usize, k: &[I8F24]) -> i64 {
        let m = self.node_cells;
        let at = node.wrapping_mul(m);
        // Cortex-M3: from the node on (the zip with k stops after m; its length test is a
        // conditional move). Cortex-M0 has no conditional moves, so there the exact range,
        // whose length is the same for every node.
        #[cfg(not(any(armv6m, armv8m_base)))]
        let (lo, hi) = (
            self.node_lo().get(at..).unwrap_or(&[]),
            self.node_hi().get(at..).unwrap_or(&[]),
        );
        #[cfg(any(armv6m, armv8m_base))]
        let (lo, hi) = (
            self.node_lo().get(at..at.wrapping_add(m)).unwrap_or(&[]),
            self.node_hi().get(at..at.wrapping_add(m)).unwrap_or(&[]),
        );
        let k = k.get(..m).unwrap_or(&[]);
        #[cfg(not(any(armv6m, armv8m_base)))]
        {
            dot_long(lo, hi, k)
        }
        #[cfg(any(armv6m, armv8m_base))]
        {
            dot_halves(lo, hi, k)
        }
    }
}

/// `Σ e_i k_i` over table entries `e` (24-bit) and state factors `k` (the Gaussian's
/// Q10.22, 0..=2^22), exact, with long multiplies (Cortex-M3, hosts).
#[inline(always)]
#[cfg_attr(any(armv6m, armv8m_base), allow(dead_code))]
fn dot_long(lo: &[[u8; 2]], hi: &[u8], k: &[I8F24]) -> i64 {
    let mut acc = 0i64;
    for ((l, h), ki) in lo.iter().zip(hi).zip(k) {
        let p = i64::from(entry24(*l, *h)).wrapping_mul(i64::from(ki.to_bits()));
        acc = acc.wrapping_add(p);
    }
    acc
}

/// [`dot_long`] without a long multiply (ARMv6-M), three 32-bit products a term: with
/// e = eh · 2^16 + el (eh signed) and k = kh · 2^11 + kl (0 ≤ k ≤ 2^22),
/// e · k = (eh · k) · 2^16 + (el · kh) · 2^11 + el · kl. The high products sum in an i32: a
/// row's entries sum to at most [`NODE_ROW_LIMIT`] in magnitude (checked when the tables are
/// read), so `Σ |eh · k| ≤ (2^6 + m) · 2^22 < 2^31`; the others are below 2^28 each and sum
/// in u64s. Tested equal to the long product on the host.
#[inline(always)]
#[cfg_attr(not(any(armv6m, armv8m_base)), allow(dead_code))]
fn dot_halves(lo: &[[u8; 2]], hi: &[u8], k: &[I8F24]) -> i64 {
    let (mut acc_hi, mut acc_mid, mut acc_lo) = (0i32, 0u64, 0u64);
    for ((l, h), ki) in lo.iter().zip(hi).zip(k) {
        let ki = ki.to_bits();
        let el = u32::from(u16::from_le_bytes(*l));
        acc_hi = acc_hi.wrapping_add(i32::from(*h as i8).wrapping_mul(ki));
        acc_mid = acc_mid.wrapping_add(u64::from(el.wrapping_mul((ki as u32) >> 11)));
        acc_lo = acc_lo.wrapping_add(u64::from(el.wrapping_mul((ki as u32) & 0x7FF)));
    }
    // Opaque: seen through, the shifts (and the comparison's negation) become calls to the
    // library's 64-bit multiply.
    let hi = core::hint::black_box(i64::from(acc_hi) << 16);
    let mid = core::hint::black_box(acc_mid << 11);
    hi.wrapping_add(mid as i64).wrapping_add(acc_lo as i64)
}

/// What the tables hold, e.g. "node tables for 8 of 8 levels, 5 state cells a node (3825
/// bytes); dimension 0: 6 centres, no factor table (not needed)".
impl core::fmt::Display for Lattice<'_> {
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

/// `c_j = (Σ_i w_ij g_i) >> shift` for `na ≤ MAX_CENTRES` action cells from the state factors
/// `g` (Q2.30) and the weights after `w_0`, row by row (one state cell's weights at a time):
/// exact sums, shifted so that each fits an i32.
#[inline(always)]
fn coefficients(
    w: &[i32],
    g: impl Iterator<Item = i32>,
    na: usize,
    shift: u32,
) -> [i32; MAX_CENTRES] {
    let mut acc = [0i64; MAX_CENTRES];
    let mut start = 0usize;
    for gi in g {
        let Some(row) = w.get(start..start.wrapping_add(na)) else {
            break;
        };
        start = start.wrapping_add(na);
        let gi = fixed::types::I2F30::from_bits(gi);
        for (a, wi) in acc.iter_mut().zip(row) {
            *a = Fixed::mac(*a, *wi, gi);
        }
    }
    let mut c = [0i32; MAX_CENTRES];
    for (cj, a) in c.iter_mut().zip(&acc).take(na) {
        *cj = (a >> shift) as i32;
    }
    c
}

/// The next search point and tree node after a level's comparison: `diff > 0` goes left
/// (to `here - step`, child `2 node + 1`), else right (ties go right), without a branch.
#[inline(always)]
fn descend(here: u32, node: usize, step: u32, diff: i64) -> (u32, usize) {
    let mask = Fixed::left_mask(diff, 0);
    let right = (mask.wrapping_add(1) & 1) as usize;
    (
        here.wrapping_add(step).wrapping_sub((step << 1) & mask),
        node.wrapping_mul(2).wrapping_add(1).wrapping_add(right),
    )
}

impl<const S: usize, const D: usize, const F: usize> Policy<Fixed, S, D, F> {
    /// Decide through the blob's lattice tables when it has them, else as [`decide`](Self::decide).
    /// Both host and firmware call this, so they decide alike.
    pub fn decide_with_lattice(
        &self,
        lattice: Option<&Lattice<'_>>,
        state: &[I16F16],
    ) -> Result<Action<D>, Error> {
        match lattice {
            // Without the Gaussian's table in the build no policy with lattice tables loads.
            #[cfg(feature = "kernel-gaussian")]
            Some(l) => self.decide_separable(l, state),
            _ => self.decide(state),
        }
    }

    /// Binary action search with the factorised Gaussian (see the module docs):
    /// [`decide_tabled`](Self::decide_tabled) when the node tables cover every level, else
    /// the path for any shape.
    #[inline(never)]
    pub fn decide_separable(
        &self,
        lat: &Lattice<'_>,
        state: &[I16F16],
    ) -> Result<Action<D>, Error> {
        if self
            .action
            .dims
            .first()
            .is_some_and(|d| lat.tables_every_level(d))
        {
            return self.decide_tabled(lat, state);
        }
        self.check_state_len(state.len())?;
        let nd = self.action.dims.len().min(D).min(lat.n_dims);
        Ok(self.decide_lattice_general(lat, nd, state))
    }

    /// The state factors `g_i` of `state` in Q10.22, in the sums of `terms` (raw bits).
    #[inline(always)]
    fn state_factors(&self, terms: &mut StateTerms<Fixed, F>, state: &[I16F16]) {
        self.fill_state_terms(terms, state);
        let ns = terms.n_sums;
        for s in terms.sums.iter_mut().take(ns) {
            // The Gaussian's Q2.30 is its Q10.22 shifted up by 8 (exactly).
            *s = I8F24::from_bits(Fixed::kernel(Kernel::Gaussian, *s).to_bits() >> 8);
        }
    }

    /// The decision when the node tables cover every level of the one action dimension
    /// (what [`decide_separable`](Self::decide_separable) calls then; a firmware built for
    /// such a blob calls it directly, so that no other decision path is linked): per level
    /// one product per state cell, nothing else. Refuses a lattice that does not table
    /// every level.
    ///
    /// ```
    /// use bas_embedded::separable::Lattice;
    /// # use bas_embedded::{AnyPolicy, Error};
    /// # fn run(blob: &[u8], policy: &AnyPolicy, state: &[fixed::types::I16F16]) -> Result<(), Error> {
    /// if let Some(lattice) = Lattice::from_blob(blob, policy)? {
    ///     let action = policy.decide_tabled(&lattice, state)?;
    ///     assert!(action.codes[0] <= policy.action.dims[0].max_code());
    /// }
    /// # Ok(()) }
    /// ```
    #[inline(never)]
    pub fn decide_tabled(&self, lat: &Lattice<'_>, state: &[I16F16]) -> Result<Action<D>, Error> {
        self.check_state_len(state.len())?;
        let Some(dim) = self
            .action
            .dims
            .first()
            .filter(|d| lat.tables_every_level(d))
        else {
            return Err(Error::Invalid("lattice: not every level is tabled"));
        };
        let n = u32::from(dim.bits);
        let (mut here, mut node) = (dim.middle(), 0usize);
        // The state cells' factors, in a buffer of the grid's largest size (not the policy's
        // scratch, which holds twice the weights: a firmware's stack is small).
        let mut coords = [I8F24::ZERO; MAX_AXES];
        let mut n_coords = 0usize;
        for (x, axis) in coords.iter_mut().zip(&self.state_axes) {
            *x = Fixed::project(&axis.row, state, axis.offset, axis.limit);
            n_coords = n_coords.wrapping_add(1);
        }
        let centres = match &self.features {
            Features::Rbf { centres, .. } => centres.as_slice(),
            Features::Poly { .. } => &[],
        };
        let mut k = [I8F24::ZERO; MAX_CELLS];
        let m = match (coords.get(..n_coords), centres.first()) {
            // One state coordinate (the thesis's shape): its cells are its centres, distance
            // and kernel in one pass.
            (Some([x]), Some(cs)) => {
                for (ki, c) in k.iter_mut().zip(cs) {
                    let g = Fixed::kernel(Kernel::Gaussian, Fixed::sq_dist(*x, *c)).to_bits() >> 8;
                    *ki = I8F24::from_bits(g);
                }
                cs.len()
            }
            _ => {
                let m = grid_sums::<Fixed>(
                    coords.get(..n_coords).unwrap_or(&[]),
                    centres.get(..n_coords).unwrap_or(&[]),
                    &mut k,
                );
                for ki in k.iter_mut().take(m) {
                    let g = Fixed::kernel(Kernel::Gaussian, *ki).to_bits() >> 8;
                    *ki = I8F24::from_bits(g);
                }
                m
            }
        };
        let k = k.get(..m).unwrap_or(&[]);
        for level in 1..=n {
            let step = 1u32 << (n.wrapping_sub(level) & 31);
            (here, node) = descend(here, node, step, lat.node_diff(node, k));
        }
        let mut codes = heapless::Vec::new();
        let _ = codes.push(((here >> 1) & 0xFFFF) as u16);
        Ok(Action { codes })
    }

    /// [`decide_separable`](Self::decide_separable) for any shape (`nd` dimensions): the
    /// tabled top levels of one dimension from the node tables, every other level from the
    /// `c_j` and the factor tables.
    #[inline(never)]
    fn decide_lattice_general(&self, lat: &Lattice<'_>, nd: usize, state: &[I16F16]) -> Action<D> {
        let mut terms = StateTerms::<Fixed, F>::new();
        self.state_factors(&mut terms, state);
        // Action cells: the product of the dimensions' centre counts.
        let na = lat
            .dims
            .iter()
            .take(nd)
            .fold(1usize, |n, d| n.saturating_mul(d.centres));
        let ns = terms.n_sums;
        let g = terms.sums.get(..ns).unwrap_or(&[]);
        let w = self.weights.get(1..).unwrap_or(&[]);
        // c_j into the scratch buffer (raw i32), from the Q2.30 factors.
        let g30 = g.iter().map(|x| x.to_bits() << 8);
        if na <= MAX_CENTRES {
            let cs = coefficients(w, g30, na, lat.shift);
            for (cj, x) in terms.scratch.iter_mut().zip(cs).take(na) {
                *cj = I8F24::from_bits(x);
            }
        } else {
            for (j, cj) in terms.scratch.iter_mut().enumerate().take(na) {
                let mut acc = 0i64;
                for (gi, wi) in g.iter().zip(w.iter().skip(j).step_by(na.max(1))) {
                    acc = Fixed::mac(acc, *wi, I2F30::from_bits(gi.to_bits() << 8));
                }
                *cj = I8F24::from_bits((acc >> lat.shift) as i32);
            }
        }
        // The node tables' factors after the c_j (na + ns ≤ 1 + na · ns ≤ F).
        for (k, gi) in terms.scratch.iter_mut().skip(na).zip(g) {
            *k = *gi;
        }
        let (c, k16) = terms.scratch.split_at(na.min(F));
        let k16 = k16.get(..ns).unwrap_or(&[]);
        let mut h = [0u32; D];
        for (x, dim) in h.iter_mut().zip(&self.action.dims) {
            *x = dim.middle();
        }
        let mut node = 0usize;
        for j in 0..nd {
            let n = self.action.dims.get(j).map_or(0, |d| u32::from(d.bits));
            for level in 1..=n {
                let step = 1u32 << (n.wrapping_sub(level) & 31);
                let here = h.get(j).copied().unwrap_or(0);
                let (l, r) = (here.wrapping_sub(step), here.wrapping_add(step));
                // V(left) - V(right) (in one of two scales; only its sign is used).
                let diff = match (lat.dims.first(), nd) {
                    (Some(_), 1) if level <= lat.node_levels => lat.node_diff(node, k16),
                    // One dimension: both children's factors in one pass over the centres.
                    (Some(d), 1) => {
                        let mut acc = 0i64;
                        let n = d.centres.min(c.len()).min(MAX_CENTRES);
                        let offsets = d.offsets.get(..n).unwrap_or(&[]);
                        for (o, cj) in offsets.iter().zip(c.get(..n).unwrap_or(&[])) {
                            let f = Lattice::factor(d.table(), *o, l)
                                .wrapping_sub(Lattice::factor(d.table(), *o, r));
                            acc = Fixed::mac(acc, cj.to_bits(), I2F30::from_bits(f));
                        }
                        acc
                    }
                    _ => {
                        let mut v = [0i64; 2];
                        for (slot, x) in v.iter_mut().zip([l, r]) {
                            if let Some(hj) = h.get_mut(j) {
                                *hj = x;
                            }
                            *slot = self.lattice_value(lat, c, h.get(..nd).unwrap_or(&[]));
                        }
                        Fixed::diff(v[0], v[1])
                    }
                };
                let next;
                (next, node) = descend(here, node, step, diff);
                if let Some(x) = h.get_mut(j) {
                    *x = next;
                }
            }
        }
        let mut codes = heapless::Vec::new();
        for x in h.iter().take(nd) {
            let _ = codes.push(((x >> 1) & 0xFFFF) as u16);
        }
        Action { codes }
    }
    /// `Σ_j a_j(h) c_j` over the action cells (last dimension fastest).
    #[inline(always)]
    fn lattice_value(&self, lat: &Lattice<'_>, c: &[I8F24], h: &[u32]) -> i64 {
        match (lat.dims.first(), h) {
            // One action dimension: the cell factors are the table entries themselves.
            (Some(d), [h0]) if lat.n_dims == 1 => {
                let mut acc = 0i64;
                for (o, cj) in d.offsets.iter().zip(c).take(d.centres) {
                    let a = Lattice::factor(d.table(), *o, *h0);
                    acc = Fixed::mac(acc, cj.to_bits(), fixed::types::I2F30::from_bits(a));
                }
                acc
            }
            _ => {
                // Several: per-dimension factors, then their products cell by cell.
                let mut f = [[0i32; MAX_CENTRES]; MAX_DIMS];
                for ((fd, d), hd) in f.iter_mut().zip(lat.dims.iter()).zip(h).take(lat.n_dims) {
                    for (slot, o) in fd.iter_mut().zip(d.offsets.iter()).take(d.centres) {
                        *slot = Lattice::factor(d.table(), *o, *hd);
                    }
                }
                let mut idx = [0usize; MAX_DIMS];
                let mut acc = 0i64;
                for cj in c {
                    let mut a = 1i32 << 30;
                    for (fd, i) in f.iter().zip(idx.iter()).take(lat.n_dims) {
                        let x = fd.get(*i).copied().unwrap_or(0);
                        a = Fixed::mul_feat(
                            fixed::types::I2F30::from_bits(a),
                            fixed::types::I2F30::from_bits(x),
                        )
                        .to_bits();
                    }
                    acc = Fixed::mac(acc, cj.to_bits(), fixed::types::I2F30::from_bits(a));
                    // Odometer over the cells, last dimension fastest.
                    for (i, d) in idx.iter_mut().zip(lat.dims.iter()).take(lat.n_dims).rev() {
                        *i = i.wrapping_add(1);
                        if *i < d.centres {
                            break;
                        }
                        *i = 0;
                    }
                }
                acc
            }
        }
    }

    /// Whether every action centre lies on its dimension's search lattice (`c = y(o)` for an
    /// integer half-code `o` within ±30,000), so that its factors are `G(|h - o|)`.
    fn centres_on_lattice(&self, action_centres: &[heapless::Vec<I8F24, MAX_CENTRES>]) -> bool {
        self.action_axes
            .iter()
            .zip(action_centres)
            .all(|(axis, cs)| {
                let (origin, step) = (axis.origin.to_num::<f64>(), axis.step.to_num::<f64>());
                step != 0.0
                    && cs.iter().all(|c| {
                        let c = c.to_num::<f64>();
                        let o = libm::round((c - origin) / step);
                        libm::fabs(origin + o * step - c) <= 1e-6 && libm::fabs(o) <= 30_000.0
                    })
            })
    }

    /// The action factor of dimension 0's centre `j` at half-code `h` (Q2.30) as the node
    /// tables are summed from it: `G(|h - o_j|)` on the lattice, the kernel at the centre's
    /// own position off it (`free`). `None` when the policy is not a one-dimensional RBF map.
    fn action_factor<'p>(
        &'p self,
        free: bool,
        offsets: &'p [i16; MAX_CENTRES],
    ) -> Option<impl Fn(u32, usize) -> i128 + 'p> {
        let axis = self.action_axes.first()?;
        let Features::Rbf { centres, .. } = &self.features else {
            return None;
        };
        let cs = centres.get(self.state_axes.len())?;
        let step = axis.step.to_num::<f64>();
        Some(move |h: u32, j: usize| {
            if free {
                cs.get(j).map_or(0, |c| free_factor(axis, *c, h))
            } else {
                offsets.get(j).map_or(0, |o| lattice_factor(h, *o, step))
            }
        })
    }

    /// [`to_blob`](Self::to_blob), with the lattice tables as the trailer when the policy has
    /// a Gaussian RBF grid, binary V search and every action centre on its dimension's
    /// search lattice (and the tables take at most [`MAX_LATTICE_BYTES`]); otherwise the
    /// same blob as `to_blob`. The tables are computed from the fixed-point policy.
    pub fn to_blob_separable(&self, buf: &mut [u8]) -> Result<usize, Error> {
        self.to_blob_lattice(MAX_NODE_TABLE_BYTES, buf)
    }

    /// [`to_blob_separable`](Self::to_blob_separable) with at most `node_bytes` of node
    /// tables (the tests also make blobs with fewer tabled levels).
    fn to_blob_lattice(&self, node_bytes: usize, buf: &mut [u8]) -> Result<usize, Error> {
        let mut trailer = [0u8; MAX_LATTICE_BYTES];
        match self.lattice_trailer(node_bytes, &mut trailer) {
            Some(n) => self.to_blob_with_trailer(trailer.get(..n).unwrap_or(&[]), buf),
            None => self.to_blob(buf),
        }
    }

    /// Write the lattice trailer into `out`; its length, or `None` when it does not apply.
    fn lattice_trailer(&self, node_bytes: usize, out: &mut [u8]) -> Option<usize> {
        let Features::Rbf {
            kernel: Kernel::Gaussian,
            centres,
        } = &self.features
        else {
            return None;
        };
        let nd = self.action.dims.len();
        if self.search != Search::BinaryV || nd > MAX_DIMS || nd == 0 {
            return None;
        }
        let action_centres = centres.get(self.state_axes.len()..)?;
        let (state_cells, _) = cells(centres, self.state_axes.len());
        // One dimension: as many levels of node tables as `node_bytes` holds.
        let levels = match (nd, self.action.dims.first()) {
            (1, Some(dim)) => (0..=u32::from(dim.bits))
                .rev()
                .find(|&l| {
                    ((1usize << l).wrapping_sub(1))
                        .saturating_mul(state_cells)
                        .saturating_mul(NODE_ENTRY)
                        <= node_bytes
                })
                .unwrap_or(0),
            _ => 0,
        };
        let every = self.action.dims.first().map(|d| u32::from(d.bits)) == Some(levels);
        let mut put = |at: usize, b: &[u8]| -> Option<()> {
            out.get_mut(at..at.checked_add(b.len())?)?
                .copy_from_slice(b);
            Some(())
        };
        // Centres off the search lattice: only node tables of every level serve them.
        let free = !self.centres_on_lattice(action_centres);
        if free && !(nd == 1 && every) {
            return None;
        }
        put(0, &LATTICE_MAGIC)?;
        put(4, &[nd as u8, if free { FREE_CENTRES } else { 0 }, 0, 0])?;
        let mut at = 8usize;
        let mut lens = [0usize; MAX_DIMS];
        let mut offsets = [[0i16; MAX_CENTRES]; MAX_DIMS];
        for (j, (len_slot, offs)) in lens.iter_mut().zip(offsets.iter_mut()).enumerate().take(nd) {
            let axis = self.action_axes.get(j)?;
            let cs = action_centres.get(j)?;
            let (origin, step) = (axis.origin.to_num::<f64>(), axis.step.to_num::<f64>());
            if step == 0.0 {
                return None;
            }
            let top = i64::from(self.action.dims.get(j)?.max_code()).saturating_mul(2);
            put(at, &u16::try_from(cs.len()).ok()?.to_le_bytes())?;
            let mut len = 0i64;
            for (k, c) in cs.iter().enumerate() {
                // Off the lattice the offsets stay zero (unused).
                let o = if free {
                    0
                } else {
                    libm::round((c.to_num::<f64>() - origin) / step) as i64
                };
                len = len.max(o.max(top.saturating_sub(o)).saturating_add(1));
                *offs.get_mut(k)? = o as i16;
                let at_o = at.saturating_add(4).saturating_add(k.saturating_mul(2));
                put(at_o, &(o as i16).to_le_bytes())?;
            }
            // With node tables for every level the factors are never read: left out.
            let len = if every { 0 } else { usize::try_from(len).ok()? };
            *len_slot = len;
            put(
                at.saturating_add(2),
                &u16::try_from(len).ok()?.to_le_bytes(),
            )?;
            at = at
                .saturating_add(4)
                .saturating_add(cs.len().saturating_mul(2));
        }
        for (j, len) in lens.iter().enumerate().take(nd) {
            let step = self.action_axes.get(j)?.step.to_num::<f64>();
            for k in 0..*len {
                put(at, &factor_q30(k, step).to_le_bytes())?;
                at = at.saturating_add(4);
            }
        }
        if levels > 0 {
            let na = action_centres.first()?.len();
            let factor = self.action_factor(free, offsets.first()?)?;
            // Per level, the smallest shift that brings every node's Σ_i |b_i| / 2^q below
            // NODE_ROW_LIMIT - m (so that, floored, a row's entries sum to at most the limit).
            let mut largest = [0u128; crate::action::MAX_BITS as usize];
            let (mut row, mut k) = (0u128, 0usize);
            node_sums(self, na, &factor, levels, |x| {
                row = row.saturating_add(x.unsigned_abs());
                k = k.wrapping_add(1);
                if k.checked_rem(state_cells) == Some(0) {
                    if let Some(l) = largest.get_mut(node_level(
                        k.checked_div(state_cells).unwrap_or(1).wrapping_sub(1),
                    )) {
                        *l = (*l).max(row);
                    }
                    row = 0;
                }
            })?;
            let room = u128::from(NODE_ROW_LIMIT).checked_sub(state_cells as u128)?;
            let mut shifts = [0u8; crate::action::MAX_BITS as usize];
            for (q, l) in shifts.iter_mut().zip(&largest).take(levels as usize) {
                *q = (0..=100u8).find(|&q| (l >> q) < room)?;
            }
            put(at, &(levels as u16).to_le_bytes())?;
            put(at.saturating_add(2), &NODE_TAG.to_le_bytes())?;
            put(
                at.saturating_add(4),
                &u16::try_from(state_cells).ok()?.to_le_bytes(),
            )?;
            put(at.saturating_add(6), &[0, 0])?;
            put(at.saturating_add(8), shifts.get(..levels as usize)?)?;
            at = at.saturating_add(8).saturating_add(levels as usize);
            let mut fits = true;
            let mut k = 0usize;
            let count = ((1usize << levels).wrapping_sub(1)).saturating_mul(state_cells);
            node_sums(self, na, &factor, levels, |x| {
                let q = shifts
                    .get(node_level(k.checked_div(state_cells).unwrap_or(0)))
                    .copied()
                    .unwrap_or(0);
                let [b0, b1, b2, _] = (node_entry(x, q) as i32).to_le_bytes();
                fits &= put(at.saturating_add(k.saturating_mul(2)), &[b0, b1]).is_some();
                fits &= put(
                    at.saturating_add(count.saturating_mul(2)).saturating_add(k),
                    &[b2],
                )
                .is_some();
                k = k.wrapping_add(1);
            })?;
            at = at.saturating_add(count.saturating_mul(NODE_ENTRY));
            if !fits {
                return None;
            }
        }
        Some(at)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::action::{ActionSpace, Dimension};
    use crate::policy::{ActionAxis, StateAxis};
    use crate::{AnyPolicy, F64};
    use fixed::types::{I12F20, I24F40};

    /// A pendulum-shaped Gaussian policy: 1 state coordinate with 5 centres, 1 action of 8
    /// bits on [-1, 1] with 6 centres (on the lattice), weights as LSPI makes them (large,
    /// cancelling).
    fn policy(seed: u64, dims: usize) -> AnyPolicy {
        policy_scaled(seed, dims, 8_000_000.0)
    }

    /// [`policy`] with raw weights up to `amplitude` in magnitude.
    fn policy_scaled(seed: u64, dims: usize, amplitude: f64) -> AnyPolicy {
        let mut x = seed;
        let mut rnd = move || {
            x = x
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((x >> 33) as f64 / (1u64 << 31) as f64) * 2.0 - 1.0
        };
        let grid = |n: usize| -> heapless::Vec<I8F24, MAX_CENTRES> {
            (0..n)
                .map(|i| I8F24::from_num(-1.0 + 2.0 * i as f64 / (n - 1) as f64))
                .collect()
        };
        let bits = if dims == 1 { 8 } else { 6 };
        let max_code = f64::from((1u32 << bits) - 1);
        let n_action = if dims == 1 { 6 } else { 3 };
        let mut centres: heapless::Vec<_, 6> = [grid(5)].into_iter().collect();
        for _ in 0..dims {
            let _ = centres.push(grid(n_action));
        }
        let n_w = 1 + 5 * n_action.pow(dims as u32);
        AnyPolicy {
            action: ActionSpace {
                dims: (0..dims)
                    .map(|_| Dimension {
                        min: -50.0,
                        max: 50.0,
                        bits,
                    })
                    .collect(),
            },
            search: Search::BinaryV,
            state_len: 2,
            state_axes: [StateAxis {
                row: [0.8, 0.2].iter().map(|&c| I12F20::from_num(c)).collect(),
                offset: I8F24::ZERO,
                limit: I8F24::from_num(8),
            }]
            .into_iter()
            .collect(),
            action_axes: (0..dims)
                .map(|_| ActionAxis {
                    origin: I8F24::from_num(-1),
                    step: I24F40::from_num(1.0 / max_code),
                })
                .collect(),
            features: Features::Rbf {
                kernel: Kernel::Gaussian,
                centres,
            },
            weights: (0..n_w).map(|_| (rnd() * amplitude) as i32).collect(),
            weight_exp: 16,
        }
    }

    /// [`policy`] with an interior maximum over the action that moves with the state
    /// (w_ij = A (1 - 2 (a_j - 0.6 s_i)²) plus noise), so that the deep levels compare
    /// nearly equal values, as a learned controller's do.
    fn policy_peaked(seed: u64) -> AnyPolicy {
        let mut p = policy(seed, 1);
        let grid = |n: usize, i: usize| -1.0 + 2.0 * i as f64 / (n - 1) as f64;
        let noise = p.weights.clone();
        for i in 0..5 {
            for j in 0..6 {
                let (s, a) = (grid(5, i), grid(6, j));
                let w = 4e8 * (1.0 - 2.0 * (a - 0.6 * s).powi(2));
                p.weights[1 + i * 6 + j] = w as i32 + noise[1 + i * 6 + j] / 64;
            }
        }
        p
    }

    fn blob(p: &AnyPolicy) -> std::vec::Vec<u8> {
        blob_with(p, MAX_NODE_TABLE_BYTES)
    }

    /// A blob with at most `node_bytes` of node tables.
    fn blob_with(p: &AnyPolicy, node_bytes: usize) -> std::vec::Vec<u8> {
        let mut buf = vec![0u8; 64 * 1024];
        let n = p.to_blob_lattice(node_bytes, &mut buf).unwrap();
        buf.truncate(n);
        buf
    }

    /// The states the tests sweep (both coordinates over their ranges and past them).
    fn states(n: usize) -> impl Iterator<Item = [I16F16; 2]> {
        (0..n).map(move |k| {
            [
                I16F16::from_num((k as f64 / n as f64 * 6.6 - 3.3) * 0.9),
                I16F16::from_num((k as f64 / 17.0) % 5.0 - 2.5),
            ]
        })
    }

    /// `V(l) - V(r)` of the dequantised policy in f64 at the node `here` (one dimension).
    fn f64_diff(float: &crate::AnyPolicyF64, s: &[I16F16; 2], here: u32, step: u32) -> f64 {
        let sf: std::vec::Vec<f64> = s.iter().map(|x| x.to_num()).collect();
        let v = |h: u32| F64::zero() + float.value_at(&sf, &[h], 0).unwrap();
        v(here - step) - v(here + step)
    }

    /// Σ|w| of a policy, w_0 left out (the scale of every error bound here).
    fn sum_w(float: &crate::AnyPolicyF64) -> f64 {
        float.weights.iter().skip(1).map(|w| w.abs()).sum()
    }

    /// The pendulum's shape (1 state axis, 5 cells; 8 bits, 6 action centres): node tables
    /// for all 255 nodes (3.8 KB, no factor table), found and checked when the blob loads;
    /// altered entries and an older layout are refused; a blob without tables decides as
    /// before.
    #[test]
    fn tables_travel_in_the_blob() {
        let p = policy(1, 1);
        let b = blob(&p);
        let loaded = AnyPolicy::from_blob(&b).unwrap();
        assert_eq!(loaded, p);
        let h = Header::read(&b).unwrap();
        // Header, dimension 0 (6 offsets, K = 0), node section header, 255 × 5 entries.
        // (The node section: levels, tag, cells, two zeros, one shift per level.)
        let node_at = 8 + 4 + 2 * 6 + 8 + 8;
        assert_eq!(usize::from(h.trailer_len), node_at + 255 * 5 * 3);
        let lat = Lattice::from_blob(&b, &loaded).unwrap().expect("tables");
        assert_eq!((lat.n_dims, lat.node_levels, lat.node_cells), (1, 8, 5));
        assert!(lat.dims[0].table().is_empty());
        assert!(lat.tables_every_level(&p.action.dims[0]));
        assert_eq!(
            lat.to_string(),
            "node tables for the top 8 level(s), 5 state cell(s) a node (3825 bytes); \
             dimension 0: 6 centres, no factor table (not needed)"
        );
        let trailer = h.trailer(&b).to_vec();
        let mut buf = vec![0u8; 16384];
        // One entry off by one (with a valid CRC): the layout reads, the values do not verify.
        let mut wrong = trailer.clone();
        wrong[node_at + 3 * 77] ^= 1;
        let n = p.to_blob_with_trailer(&wrong, &mut buf).unwrap();
        let mut l = Lattice::EMPTY;
        assert_eq!(l.read(&buf[..n], &p), Ok(true));
        assert_eq!(
            l.verify(&p),
            Err(Error::Invalid(
                "trailer: lattice tables are not the policy's"
            ))
        );
        assert!(Lattice::from_blob(&buf[..n], &p).is_err());
        // The previous layout (tag 0 after the level count) is named as such.
        let mut old = trailer.clone();
        old[node_at - 14] = 1;
        let n = p.to_blob_with_trailer(&old, &mut buf).unwrap();
        assert_eq!(
            Lattice::from_blob(&buf[..n], &p),
            Err(Error::Invalid(
                "trailer: lattice tables of another layout (export the model again)"
            ))
        );
        // Too few node levels for a dimension without its factor table.
        let mut short = trailer.clone();
        short[node_at - 16] = 7;
        short.remove(node_at - 1);
        short.truncate(node_at - 1 + 127 * 5 * 3);
        let n = p.to_blob_with_trailer(&short, &mut buf).unwrap();
        assert!(Lattice::from_blob(&buf[..n], &p).is_err());
        let mut plain = vec![0u8; 4096];
        let n = p.to_blob(&mut plain).unwrap();
        assert!(Lattice::from_blob(&plain[..n], &p).unwrap().is_none());
        // A thesis-kernel policy gets no tables.
        let mut t = p.clone();
        t.features = match t.features {
            Features::Rbf { centres, .. } => Features::Rbf {
                kernel: Kernel::Thesis,
                centres,
            },
            f => f,
        };
        assert_eq!(Header::read(&blob(&t)).unwrap().trailer_len, 0);
        // Every flipped trailer bit is caught by the CRC.
        let mut bad = b.clone();
        let at = b.len() - 100;
        bad[at] ^= 1;
        assert!(matches!(
            AnyPolicy::from_blob(&bad),
            Err(Error::BadChecksum { .. })
        ));
    }

    /// A node table's difference against f64 (the dequantised policy's `V(l) - V(r)`), on
    /// every node of the top 6 levels for many states, for random weights (LSPI-like and at
    /// the i32 extremes) and a peaked policy: |error| ≤ 1e-6 · Σ|w| — the state factors'
    /// error (the Gaussian's, ≤ 3.9e-6 a factor, times |b_i| ≤ Σ_j |w_ij| |Δa_j|) and the
    /// tables' rounding (half a unit of 2^-22 of their level's largest row) add up to it.
    #[test]
    fn node_diffs_are_within_the_bound_of_f64() {
        for (seed, amplitude) in [(1, 8e6), (2, 0.0), (3, 2.1e9)] {
            let p = if amplitude == 0.0 {
                policy_peaked(seed)
            } else {
                policy_scaled(seed, 1, amplitude)
            };
            let b = blob(&p);
            let lat = Lattice::from_blob(&b, &p).unwrap().unwrap();
            let float = p.dequantise();
            // Entries in units of 2^(q - 30) raw weights (q per level), factors in Q10.22.
            let scale = |node: usize| {
                let q = lat.node_shifts[node_level(node)];
                libm::exp2(f64::from(q) - 52.0 - f64::from(p.weight_exp))
            };
            let dim = &p.action.dims[0];
            let mut worst = 0.0f64;
            for s in states(150) {
                let mut terms = StateTerms::<Fixed, 512>::new();
                p.state_factors(&mut terms, &s);
                let k: std::vec::Vec<I8F24> = terms.sums().to_vec();
                let mut node = 0;
                for_each_node(dim, 6, |here, step| {
                    let fast = lat.node_diff(node, &k) as f64 * scale(node);
                    let exact = f64_diff(&float, &s, here, step);
                    worst = worst.max((fast - exact).abs() / sum_w(&float));
                    node += 1;
                });
            }
            let what = if amplitude == 0.0 {
                "peaked".to_string()
            } else {
                format!("|w| ≤ {amplitude:e}")
            };
            println!("seed {seed}, {what}: worst error {worst:e} of Σ|w|");
            assert!(worst <= 1e-6, "seed {seed}: worst error {worst:e} of Σ|w|");
        }
    }

    /// The Cortex-M0 dot product (two 32-bit multiplies a term) equals the long one, on
    /// rows as the reader admits them (magnitudes summing to at most 2^30: the extremes and
    /// a pseudo-random sweep) and factors over 0..=2^22.
    #[test]
    fn dot_by_halves_is_exact() {
        let mut x = 7u64;
        let mut next = move || {
            x = x.wrapping_mul(6364136223846793005).wrapping_add(1);
            (x >> 32) as u32
        };
        let edges = [
            -(1 << 22),
            -(1 << 22) + 1,
            -65536,
            -1,
            0,
            1,
            65535,
            65536,
            1 << 22,
        ];
        let mut checked = 0;
        for round in 0..40_000 {
            let n = 1 + round % 9;
            let e: std::vec::Vec<([u8; 2], u8)> = (0..n)
                .map(|i| {
                    let v = if round < 100 {
                        edges[(round + i) % 9]
                    } else {
                        (next() as i32) >> (9 + round % 5)
                    };
                    let b = v.to_le_bytes();
                    assert_eq!(entry24([b[0], b[1]], b[2]), v);
                    ([b[0], b[1]], b[2])
                })
                .collect();
            let lo: std::vec::Vec<[u8; 2]> = e.iter().map(|x| x.0).collect();
            let hi: std::vec::Vec<u8> = e.iter().map(|x| x.1).collect();
            let k: std::vec::Vec<I8F24> = (0..n)
                .map(|i| {
                    let v = match (round + 3 * i) % 4 {
                        0 => 0,
                        1 => 1 << 22,
                        _ => next() % ((1 << 22) + 1),
                    };
                    I8F24::from_bits(v as i32)
                })
                .collect();
            let sum: u64 = e
                .iter()
                .map(|b| u64::from(entry24(b.0, b.1).unsigned_abs()))
                .sum();
            if sum <= NODE_ROW_LIMIT {
                let (h, l) = (dot_halves(&lo, &hi, &k), dot_long(&lo, &hi, &k));
                assert_eq!(h, l, "{e:?} · {k:?}");
                checked += 1;
            }
        }
        assert!(checked > 10_000, "{checked} rows within the limit");
    }

    /// Two state coordinates (a 2 × 2 grid of state cells, the cells a product of both axes'
    /// distances): the tables still cover every level (255 × 4 entries), `decide_tabled`
    /// takes its general branch and decides exactly as the general path on the same
    /// tables, and the tables verify.
    #[test]
    fn two_state_axes_decide_through_the_tables() {
        let mut p = policy(5, 1);
        let axis = |a: f64, b: f64| StateAxis {
            row: [a, b].iter().map(|&c| I12F20::from_num(c)).collect(),
            offset: I8F24::ZERO,
            limit: I8F24::from_num(8),
        };
        p.state_axes = [axis(0.8, 0.2), axis(-0.3, 0.9)].into_iter().collect();
        let two = |lo: f64, hi: f64| -> heapless::Vec<I8F24, MAX_CENTRES> {
            [lo, hi].iter().map(|&c| I8F24::from_num(c)).collect()
        };
        let action = match &p.features {
            Features::Rbf { centres, .. } => centres[1].clone(),
            _ => unreachable!(),
        };
        p.features = Features::Rbf {
            kernel: Kernel::Gaussian,
            centres: [two(-1.0, 1.0), two(-0.5, 0.5), action]
                .into_iter()
                .collect(),
        };
        p.weights.truncate(1 + 4 * 6);
        p.validate().unwrap();
        let b = blob(&p);
        let lat = Lattice::from_blob(&b, &p).unwrap().unwrap();
        assert_eq!((lat.node_levels, lat.node_cells), (8, 4));
        let mut codes = std::collections::BTreeSet::new();
        for s in states(1000) {
            let a = p.decide_tabled(&lat, &s).unwrap();
            assert_eq!(p.decide_lattice_general(&lat, 1, &s), a, "{s:?}");
            codes.insert(a.codes[0]);
        }
        assert!(codes.len() > 20, "{} distinct codes", codes.len());
    }

    /// Node tables of every level, of the top 4 levels, or none (factor tables only): the
    /// three blobs decide alike except at near-ties — wherever two decisions part, the f64
    /// difference at the node where they part is within twice the bound of
    /// [`node_diffs_are_within_the_bound_of_f64`] — and the direct path
    /// ([`Policy::decide_tabled`]) decides exactly as the general one on the same tables.
    #[test]
    fn tabled_levels_decide_as_the_factor_path_up_to_near_ties() {
        for seed in 1..=4 {
            let p = if seed % 2 == 0 {
                policy_peaked(seed)
            } else {
                policy(seed, 1)
            };
            let float = p.dequantise();
            let tie = 2.0 * 4e-6 * sum_w(&float);
            let full = blob(&p);
            let part = blob_with(&p, 15 * 5 * 4);
            let none = blob_with(&p, 0);
            let lf = Lattice::from_blob(&full, &p).unwrap().unwrap();
            let lp = Lattice::from_blob(&part, &p).unwrap().unwrap();
            let ln = Lattice::from_blob(&none, &p).unwrap().unwrap();
            assert_eq!((lf.node_levels, lp.node_levels, ln.node_levels), (8, 4, 0));
            assert_eq!(lp.dims[0].table().len(), 511);
            assert!(p.decide_tabled(&lp, &[I16F16::ZERO; 2]).is_err());
            let dim = p.action.dims[0];
            let (mut parted, mut n) = (0, 0);
            for s in states(1500) {
                let a = p.decide_separable(&lf, &s).unwrap().codes[0];
                assert_eq!(p.decide_lattice_general(&lf, 1, &s).codes[0], a);
                for other in [&lp, &ln] {
                    let b = p.decide_separable(other, &s).unwrap().codes[0];
                    n += 1;
                    if a == b {
                        continue;
                    }
                    parted += 1;
                    // Walk down to the node where the two codes part.
                    let (ha, hb) = (2 * u32::from(a) + 1, 2 * u32::from(b) + 1);
                    let mut here = dim.middle();
                    for level in 1..=u32::from(dim.bits) {
                        let step = 1u32 << (u32::from(dim.bits) - level);
                        let (ga, gb) = (ha > here, hb > here);
                        if ga != gb || ha == here || hb == here {
                            let d = f64_diff(&float, &s, here, step);
                            assert!(
                                d.abs() <= tie,
                                "seed {seed} {s:?}: {a} vs {b}, f64 diff {d:e}"
                            );
                            break;
                        }
                        here = if ga { here + step } else { here - step };
                    }
                }
            }
            let mut codes: std::vec::Vec<u16> = states(1500)
                .map(|s| p.decide_separable(&lf, &s).unwrap().codes[0])
                .collect();
            codes.sort_unstable();
            codes.dedup();
            // Not a sweep that ends at the range's edges: the deep levels are exercised.
            assert!(
                codes.len() > 50,
                "seed {seed}: {} distinct codes",
                codes.len()
            );
            println!(
                "seed {seed}: {parted} of {n} decisions part, all at near-ties; {} distinct codes",
                codes.len()
            );
        }
    }

    /// The factor path's values against f64 (the dequantised policy, V - w_0), on every
    /// node of many states: |error| ≤ 2e-6 · Σ|w| (measured ≤ 1.1e-6) — the Gaussian's 3.9e-6
    /// on the state factors dominates; the factor tables are exact to 1e-9.
    #[test]
    fn factor_values_are_within_the_bound_of_f64() {
        for (seed, dims) in [(1, 1), (2, 1), (3, 2)] {
            let p = policy(seed, dims);
            let b = blob_with(&p, 0);
            let lat = Lattice::from_blob(&b, &p).unwrap().unwrap();
            assert_eq!(lat.node_levels, 0);
            let float = p.dequantise();
            let scale = libm::exp2(f64::from(lat.shift) - 60.0 - f64::from(p.weight_exp));
            let mut worst = 0.0f64;
            for k in 0..200 {
                let s = [
                    I16F16::from_num((k as f64 / 40.0 - 2.5) * 0.7),
                    I16F16::from_num(k as f64 / 23.0 % 3.0 - 1.5),
                ];
                let sf: std::vec::Vec<f64> = s.iter().map(|x| x.to_num()).collect();
                let mut terms = StateTerms::<Fixed, 512>::new();
                p.state_factors(&mut terms, &s);
                let na = lat
                    .dims
                    .iter()
                    .take(lat.n_dims)
                    .map(|d| d.centres)
                    .product::<usize>();
                let mut c = vec![0i64; na];
                for (i, g) in terms.sums().iter().enumerate() {
                    let g = i64::from(g.to_bits()) << 8;
                    for (j, cj) in c.iter_mut().enumerate() {
                        *cj += i64::from(p.weights[1 + i * na + j]) * g;
                    }
                }
                let c: std::vec::Vec<I8F24> = c
                    .iter()
                    .map(|x| I8F24::from_bits((x >> lat.shift) as i32))
                    .collect();
                let top = 2 * u32::from(p.action.dims[0].max_code());
                for hh in (0..=top).step_by(7) {
                    let h: std::vec::Vec<u32> = (0..dims)
                        .map(|d| (hh * (d as u32 + 1)) % (top + 1))
                        .collect();
                    let fast = p.lattice_value(&lat, &c, &h) as f64 * scale;
                    let exact =
                        F64::zero() + float.value_at(&sf, &h, 0).unwrap() - float.weights[0];
                    worst = worst.max((fast - exact).abs() / sum_w(&float));
                }
            }
            println!("seed {seed}, {dims} action dimension(s): worst error {worst:e} of Σ|w|");
            assert!(worst <= 2e-6, "seed {seed}: worst error {worst:e} of Σ|w|");
        }
    }

    /// Host decisions through the tables never panic and stay in range; how often they
    /// equal the generic fixed-point path's is printed (they round differently).
    #[test]
    fn fast_decisions_are_codes_in_range() {
        for dims in [1, 2] {
            let p = policy(1, dims);
            let b = blob(&p);
            let lat = Lattice::from_blob(&b, &p).unwrap().unwrap();
            let mut same = 0;
            for s in states(500) {
                let a = p.decide_with_lattice(Some(&lat), &s).unwrap();
                let g = p.decide(&s).unwrap();
                same += usize::from(a == g);
                for (c, d) in a.codes.iter().zip(&p.action.dims) {
                    assert!(*c <= d.max_code());
                }
            }
            println!(
                "{dims} dimension(s): tables = generic fixed-point path on {same} of 500 states"
            );
            assert_eq!(
                p.decide_with_lattice(Some(&lat), &[I16F16::ZERO]),
                Err(Error::StateLength {
                    expected: 2,
                    got: 1
                })
            );
        }
    }
}
