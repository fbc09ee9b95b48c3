//! The Gaussian kernel's fast path: the RBF factorises, the action part is tabled in the blob.
//!
//! With the Gaussian, `exp(-(t_s + t_a)/2) = exp(-t_s/2) · exp(-t_a/2)`: a feature is a state
//! factor `g_i(s)` times an action factor `a_j(p)`. So
//! `V(s, p) = w_0 + Σ_j a_j(p) c_j(s)` with `c_j(s) = Σ_i w_ij g_i(s)`: the state part costs
//! one kernel lookup per state cell and one multiply-accumulate per weight, *once per
//! decision*; a node then costs one multiply-accumulate per action cell.
//!
//! The action factors are tabled when the blob is made. The search points of an N-bit
//! dimension are the lattice `y(h) = origin + h · step`, h = 0..2^(N+1) - 2 half-codes, and
//! when every action centre of a dimension lies on that lattice (`c = y(o)`, as the thesis's
//! equally spaced grids do), `exp(-(y(h) - c)²/2) = G(|h - o|)` with one table
//! `G(k) = exp(-(k · step)²/2)` shared by the dimension's centres. The exporter writes the
//! tables as the blob's trailer (header bytes 10..12, covered by the CRC); a decision reads
//! them in place from the blob (flash on a microcontroller), no copy in RAM.
//!
//! Trailer layout (little endian):
//! ```text
//! 0   4  magic "GLAT"
//! 4   1  action dimensions D (the policy's)
//! 5   3  reserved, zero
//! 8      per dimension: u16 centres n, u16 table length K, n × i16 centre offsets o (half-codes)
//! ..     per dimension: K × i32, G(k) in Q2.30 for k = 0..K-1 (the exporter pads K to a
//!        power of two: an 8-bit dimension's 512 entries are read as a fixed-size array)
//! ..     optional, one dimension only: u16 levels L (1..=DELTA_LEVELS), u16 reserved, then
//!        (2^L - 1) × n × i32: for every tree node of the top L levels in heap order (root 0,
//!        children 2i + 1, 2i + 2), for every centre, G(|h - s - o|) - G(|h + s - o|) — the
//!        factor difference of the node's two children, checked against the table at load
//! ```
//! Values on this path are `V - w_0` (w_0 cancels in every comparison) in units of
//! `2^(shift - 60)` weights, with `shift` fixed per blob so that every `c_j` fits an i32:
//! a level costs one `c_j · (a_j(left) - a_j(right))` product per action cell, exact, so
//! comparing with zero is comparing the children's values. Accuracy against f64 is
//! tested (`tests` below); the decisions can differ from the generic fixed-point path's, which
//! rounds differently, so the host uses this same path whenever a blob carries the tables.
use crate::action::Action;
use crate::blob::Header;
use crate::error::Error;
use crate::features::{Features, Kernel, MAX_CENTRES};
use crate::num::{abs_masked, Arith, Fixed};
use crate::policy::{Policy, Search, StateTerms};
use crate::search::MAX_DIMS;
use fixed::types::I16F16;
use fixed::types::I2F30;
use fixed::types::I8F24;

/// First bytes of a lattice trailer.
pub const LATTICE_MAGIC: [u8; 4] = *b"GLAT";
/// Entries of a lattice table read as a fixed-size array (an 8-bit dimension's).
const LATTICE_FAST_LEN: usize = 512;
/// Largest trailer the exporter writes (bytes): beyond it the blob has no fast path.
pub const MAX_LATTICE_BYTES: usize = 16 * 1024;

/// Where one dimension's table lies in the trailer.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
struct DimTable<'a> {
    centres: usize,
    /// The centres' offsets (half-codes), read once.
    offsets: [i16; MAX_CENTRES],
    /// The table's `len` entries (4 little-endian bytes each), in place in the blob.
    table: &'a [[u8; 4]],
}

/// The action-factor tables of a blob, read in place.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Lattice<'a> {
    dims: [DimTable<'a>; MAX_DIMS],
    n_dims: usize,
    /// Right shift of the `c_j` (fixed per blob).
    shift: u32,
    /// Levels whose children's factor differences are tabled (one action dimension only).
    delta_levels: u32,
    /// Those differences, tree nodes in heap order (root 0, children 2i + 1 and 2i + 2),
    /// one entry per centre, in place in the blob.
    delta: &'a [[u8; 4]],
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

impl<'a> Lattice<'a> {
    /// No tables: what [`read`](Self::read) fills.
    pub const EMPTY: Lattice<'static> = Lattice {
        dims: [DimTable {
            centres: 0,
            offsets: [0; MAX_CENTRES],
            table: &[],
        }; MAX_DIMS],
        n_dims: 0,
        shift: 0,
        delta_levels: 0,
        delta: &[],
    };

    /// The tables of `blob` (already loaded into `policy`), or `None` when the blob has none.
    /// Refuses tables that do not fit the policy.
    pub fn from_blob<const S: usize, const D: usize, const F: usize>(
        blob: &'a [u8],
        policy: &Policy<Fixed, S, D, F>,
    ) -> Result<Option<Self>, Error> {
        let mut lat = Lattice::EMPTY;
        Ok(lat.read(blob, policy)?.then_some(lat))
    }

    /// [`from_blob`](Self::from_blob) into `self`, in place (a firmware keeps the reader in
    /// one place instead of moving it, which would link a memory-copy routine); `Ok(false)`
    /// when the blob has no tables (`self` is then [`EMPTY`](Self::EMPTY)).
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
    /// copy it with a library routine on Cortex-M).
    fn clear(&mut self) {
        for d in self.dims.iter_mut() {
            d.centres = 0;
            d.offsets = [0; MAX_CENTRES];
            d.table = &[];
        }
        self.n_dims = 0;
        self.shift = 0;
        self.delta_levels = 0;
        self.delta = &[];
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
        if policy.search != Search::BinaryV
            || usize::from(t.get(4).copied().unwrap_or(0)) != nd
            || nd > MAX_DIMS
        {
            return Err(bad);
        }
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
            if n != cs.len() || n == 0 || n > MAX_CENTRES || len == 0 {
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
            slot.table = entries;
            // Every search point of the dimension must find its distance in the table.
            let top = i32::from(policy.action.dims.get(j).ok_or(bad)?.max_code()).saturating_mul(2);
            for c in 0..slot.centres {
                let o = rd16(t, off.saturating_add(c.saturating_mul(2))).ok_or(bad)? as i16;
                let reach = i32::from(o).max(top.saturating_sub(i32::from(o)));
                if reach < 0 || reach as usize >= len {
                    return Err(bad);
                }
                *slot.offsets.get_mut(c).ok_or(bad)? = o;
            }
        }
        if at < t.len() {
            // The factor differences of the top levels (one dimension): checked entry by
            // entry against the tables, so the fast path decides exactly as without them.
            let (Some(d), Some(dim), 1) = (lat.dims.first(), policy.action.dims.first(), nd) else {
                return Err(bad);
            };
            let k = u32::from(rd16(t, at).ok_or(bad)?);
            if k == 0 || k > u32::from(dim.bits).min(DELTA_LEVELS) {
                return Err(bad);
            }
            let start = at.saturating_add(4);
            let count = ((1usize << k).wrapping_sub(1)).saturating_mul(d.centres);
            at = start.saturating_add(count.saturating_mul(4));
            let (entries, rest) = t.get(start..at).ok_or(bad)?.as_chunks::<4>();
            if !rest.is_empty() || entries.len() != count {
                return Err(bad);
            }
            let mut want = entries.iter();
            let mut ok = true;
            for_each_delta(d, dim, k, |delta| {
                ok &= want.next().map(|b| i32::from_le_bytes(*b)) == Some(delta);
            });
            if !ok {
                return Err(bad);
            }
            lat.delta_levels = k;
            lat.delta = entries;
        }
        if at != t.len() {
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

    /// The action factor of a centre at offset `o` at half-code `h`, Q2.30.
    #[inline(always)]
    fn factor(table: &[[u8; 4]], o: i16, h: u32) -> i32 {
        let k = abs_masked((h as i32).wrapping_sub(i32::from(o))) as usize;
        // In range for every search point (checked when the tables were read).
        table.get(k).map_or(0, |b| i32::from_le_bytes(*b))
    }

    /// [`factor`](Self::factor) on a table of [`LATTICE_FAST_LEN`] entries: the index is
    /// masked into range (the mask never acts for a search point), so no bounds check.
    #[inline(always)]
    fn factor512(table: &[[u8; 4]; LATTICE_FAST_LEN], o: i16, h: u32) -> i32 {
        let k = abs_masked((h as i32).wrapping_sub(i32::from(o))) as usize & (LATTICE_FAST_LEN - 1);
        table.get(k).map_or(0, |b| i32::from_le_bytes(*b))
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

/// Most levels whose factor differences a lattice trailer tables (6: 63 nodes; for the
/// pendulum's 6 centres 1.5 KB).
pub const DELTA_LEVELS: u32 = 6;

/// Every factor difference `G(|l - o|) - G(|r - o|)` of the top `levels` levels of dimension
/// `d`'s search tree, nodes in heap order, centres innermost (what the trailer stores).
fn for_each_delta(
    d: &DimTable<'_>,
    dim: &crate::action::Dimension,
    levels: u32,
    mut f: impl FnMut(i32),
) {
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
            for o in d.offsets.iter().take(d.centres) {
                let l = Lattice::factor(d.table, *o, here.wrapping_sub(step));
                let r = Lattice::factor(d.table, *o, here.wrapping_add(step));
                f(l.wrapping_sub(r));
            }
        }
    }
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

    /// Binary action search with the factorised Gaussian (see the module docs).
    #[inline(never)]
    pub fn decide_separable(
        &self,
        lat: &Lattice<'_>,
        state: &[I16F16],
    ) -> Result<Action<D>, Error> {
        if state.len() != usize::from(self.state_len) {
            return Err(Error::StateLength {
                expected: self.state_len,
                got: state.len(),
            });
        }
        let nd = self.action.dims.len().min(D).min(lat.n_dims);
        if let (Some(d), Some(dim), 1, [axis], Features::Rbf { centres, .. }) = (
            lat.dims.first(),
            self.action.dims.first(),
            nd,
            self.state_axes.as_slice(),
            &self.features,
        ) {
            if let (Some(state_centres), Ok(table)) = (
                centres.first(),
                <&[[u8; 4]; LATTICE_FAST_LEN]>::try_from(d.table),
            ) {
                // The thesis's shape: one state coordinate, one 8-bit action dimension.
                return Ok(self.decide_lattice_1x1(lat, d, table, dim, axis, state_centres, state));
            }
        }
        Ok(self.decide_lattice_general(lat, nd, state))
    }

    /// [`decide_separable`](Self::decide_separable) for any shape (`nd` dimensions).
    #[inline(never)]
    fn decide_lattice_general(&self, lat: &Lattice<'_>, nd: usize, state: &[I16F16]) -> Action<D> {
        let mut terms = StateTerms::<Fixed, F> {
            coords: [I8F24::ZERO; crate::features::MAX_AXES],
            n_coords: 0,
            sums: [I8F24::ZERO; F],
            n_sums: 0,
            scratch: [I8F24::ZERO; F],
        };
        self.fill_state_terms(&mut terms, state);
        // Action cells: the product of the dimensions' centre counts.
        let na = lat
            .dims
            .iter()
            .take(nd)
            .fold(1usize, |n, d| n.saturating_mul(d.centres));
        // c_j = (Σ_i w_ij g_i) >> shift, into the scratch buffer (as raw i32).
        // g_i, the state factors, in place of the state cells' sums.
        let ns = terms.n_sums;
        for s in terms.sums.iter_mut().take(ns) {
            *s = I8F24::from_bits(Fixed::kernel(Kernel::Gaussian, *s).to_bits());
        }
        let g = terms.sums.get(..ns).unwrap_or(&[]);
        let w = self.weights.get(1..).unwrap_or(&[]);
        // c_j into the scratch buffer (raw i32 in the squared-distance slots).
        if na <= MAX_CENTRES {
            let cs = coefficients(w, g.iter().map(|x| x.to_bits()), na, lat.shift);
            for (cj, x) in terms.scratch.iter_mut().zip(cs).take(na) {
                *cj = I8F24::from_bits(x);
            }
        } else {
            for (j, cj) in terms.scratch.iter_mut().enumerate().take(na) {
                let mut acc = 0i64;
                for (gi, wi) in g.iter().zip(w.iter().skip(j).step_by(na.max(1))) {
                    acc = Fixed::mac(acc, *wi, fixed::types::I2F30::from_bits(gi.to_bits()));
                }
                *cj = I8F24::from_bits((acc >> lat.shift) as i32);
            }
        }
        let c = terms.scratch.get(..na).unwrap_or(&[]);
        let mut h = [0u32; D];
        for (x, dim) in h.iter_mut().zip(&self.action.dims) {
            *x = dim.middle();
        }
        for j in 0..nd {
            let n = self.action.dims.get(j).map_or(0, |d| u32::from(d.bits));
            for level in 1..=n {
                let step = 1u32 << (n.wrapping_sub(level) & 31);
                let here = h.get(j).copied().unwrap_or(0);
                let (l, r) = (here.wrapping_sub(step), here.wrapping_add(step));
                // V(left) - V(right), exact: comparing it with zero is comparing the values.
                let diff = match (lat.dims.first(), nd) {
                    // One dimension: both children's factors in one pass over the centres.
                    (Some(d), 1) => {
                        let mut acc = 0i64;
                        let n = d.centres.min(c.len()).min(MAX_CENTRES);
                        let offsets = d.offsets.get(..n).unwrap_or(&[]);
                        for (o, cj) in offsets.iter().zip(c.get(..n).unwrap_or(&[])) {
                            let f = Lattice::factor(d.table, *o, l)
                                .wrapping_sub(Lattice::factor(d.table, *o, r));
                            acc = Fixed::mac(acc, cj.to_bits(), fixed::types::I2F30::from_bits(f));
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
                let mask = Fixed::left_mask(diff, 0);
                let next = here.wrapping_add(step).wrapping_sub((step << 1) & mask);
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

    /// [`decide_separable`](Self::decide_separable) for one state coordinate and one action
    /// dimension, with everything in registers and small arrays: the same numbers (the
    /// state factors of a one-axis grid are its distances' kernels, the `c_j` the same exact
    /// sums, each level the same exact difference), so the same decisions.
    // Not inlined: its arrays and the general path's would share one stack frame.
    #[inline(never)]
    // The parts the caller already matched out of the policy, passed rather than re-matched.
    #[allow(clippy::too_many_arguments)]
    fn decide_lattice_1x1(
        &self,
        lat: &Lattice<'_>,
        d: &DimTable<'_>,
        table: &[[u8; 4]; LATTICE_FAST_LEN],
        dim: &crate::action::Dimension,
        axis: &crate::policy::StateAxis<Fixed, S>,
        state_centres: &[I8F24],
        state: &[I16F16],
    ) -> Action<D> {
        let x = Fixed::project(&axis.row, state, axis.offset, axis.limit);
        let ns = state_centres.len().min(MAX_CENTRES);
        let na = d.centres.min(MAX_CENTRES);
        let mut g = [0i32; MAX_CENTRES];
        for (gi, c) in g.iter_mut().zip(state_centres) {
            *gi = Fixed::kernel(Kernel::Gaussian, Fixed::sq_dist(x, *c)).to_bits();
        }
        let w = self.weights.get(1..).unwrap_or(&[]);
        let c = coefficients(w, g.iter().take(ns).copied(), na, lat.shift);
        let (offsets, c) = (
            d.offsets.get(..na).unwrap_or(&[]),
            c.get(..na).unwrap_or(&[]),
        );
        let n = u32::from(dim.bits);
        let mut here = dim.middle();
        // The top levels read their tabled factor differences (by the node's heap index:
        // root 0, children 2i + 1 and 2i + 2), the rest the factor table.
        let k = lat.delta_levels.min(n);
        let mut node = 0usize;
        for level in 1..=k {
            let step = 1u32 << (n.wrapping_sub(level) & 31);
            let mut diff = 0i64;
            // The node's na entries. Cortex-M3: from the node on (the zip with c stops after
            // na; its length test is a conditional move). Cortex-M0 has no conditional moves,
            // so there the exact range, whose length is the same for every node.
            let at = node.wrapping_mul(na);
            #[cfg(has_clz)]
            let row = lat.delta.get(at..).unwrap_or(&[]);
            #[cfg(not(has_clz))]
            let row = lat.delta.get(at..at.wrapping_add(na)).unwrap_or(&[]);
            for (b, cj) in row.iter().zip(c) {
                diff = Fixed::mac(diff, *cj, I2F30::from_bits(i32::from_le_bytes(*b)));
            }
            let mask = Fixed::left_mask(diff, 0);
            here = here.wrapping_add(step).wrapping_sub((step << 1) & mask);
            let right = (mask.wrapping_add(1) & 1) as usize;
            node = node.wrapping_mul(2).wrapping_add(1).wrapping_add(right);
        }
        for level in k.wrapping_add(1)..=n {
            let step = 1u32 << (n.wrapping_sub(level) & 31);
            let (l, r) = (here.wrapping_sub(step), here.wrapping_add(step));
            let mut diff = 0i64;
            for (o, cj) in offsets.iter().zip(c) {
                let f =
                    Lattice::factor512(table, *o, l).wrapping_sub(Lattice::factor512(table, *o, r));
                diff = Fixed::mac(diff, *cj, I2F30::from_bits(f));
            }
            let mask = Fixed::left_mask(diff, 0);
            here = here.wrapping_add(step).wrapping_sub((step << 1) & mask);
        }
        let mut codes = heapless::Vec::new();
        let _ = codes.push(((here >> 1) & 0xFFFF) as u16);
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
                    let a = Lattice::factor(d.table, *o, *h0);
                    acc = Fixed::mac(acc, cj.to_bits(), fixed::types::I2F30::from_bits(a));
                }
                acc
            }
            _ => {
                // Several: per-dimension factors, then their products cell by cell.
                let mut f = [[0i32; MAX_CENTRES]; MAX_DIMS];
                for ((fd, d), hd) in f.iter_mut().zip(lat.dims.iter()).zip(h).take(lat.n_dims) {
                    for (slot, o) in fd.iter_mut().zip(d.offsets.iter()).take(d.centres) {
                        *slot = Lattice::factor(d.table, *o, *hd);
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

    /// [`to_blob`](Self::to_blob), with the lattice tables as the trailer when the policy has
    /// a Gaussian RBF grid, binary V search and every action centre on its dimension's
    /// search lattice (and the tables take at most [`MAX_LATTICE_BYTES`]); otherwise the
    /// same blob as `to_blob`. The tables are computed in f64 from the fixed-point policy.
    pub fn to_blob_separable(&self, buf: &mut [u8]) -> Result<usize, Error> {
        let mut trailer = [0u8; MAX_LATTICE_BYTES];
        match self.lattice_trailer(&mut trailer) {
            Some(n) => self.to_blob_with_trailer(trailer.get(..n).unwrap_or(&[]), buf),
            None => self.to_blob(buf),
        }
    }

    /// Write the lattice trailer into `out`; its length, or `None` when it does not apply.
    fn lattice_trailer(&self, out: &mut [u8]) -> Option<usize> {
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
        let mut put = |at: usize, b: &[u8]| -> Option<()> {
            out.get_mut(at..at.checked_add(b.len())?)?
                .copy_from_slice(b);
            Some(())
        };
        put(0, &LATTICE_MAGIC)?;
        put(4, &[nd as u8, 0, 0, 0])?;
        let mut at = 8usize;
        let mut lens = [0usize; MAX_DIMS];
        for (j, len_slot) in lens.iter_mut().enumerate().take(nd) {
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
                let c = c.to_num::<f64>();
                let o = libm::round((c - origin) / step);
                if libm::fabs(origin + o * step - c) > 1e-6 || libm::fabs(o) > 30_000.0 {
                    return None; // not on the lattice
                }
                let o = o as i64;
                len = len.max(o.max(top.saturating_sub(o)).saturating_add(1));
                let at_o = at.saturating_add(4).saturating_add(k.saturating_mul(2));
                put(at_o, &(o as i16).to_le_bytes())?;
            }
            // A power of two: an 8-bit dimension's 511 distances become 512 entries, which the
            // decision reads as a fixed-size array (no bounds check per entry).
            let len = usize::try_from(len).ok()?.checked_next_power_of_two()?;
            *len_slot = len;
            put(
                at.saturating_add(2),
                &u16::try_from(len).ok()?.to_le_bytes(),
            )?;
            at = at
                .saturating_add(4)
                .saturating_add(cs.len().saturating_mul(2));
        }
        let mut tables_at = [0usize; MAX_DIMS];
        for (j, len) in lens.iter().enumerate().take(nd) {
            let step = self.action_axes.get(j)?.step.to_num::<f64>();
            *tables_at.get_mut(j)? = at;
            for k in 0..*len {
                let x = k as f64 * step;
                let g = libm::round(libm::exp(-x * x / 2.0) * f64::from(1u32 << 30)) as i32;
                put(at, &g.to_le_bytes())?;
                at = at.saturating_add(4);
            }
        }
        // One dimension: the top levels' factor differences, computed from the tables just
        // written (the reader checks them against the tables).
        if let (1, Some(dim), Some(cs)) = (nd, self.action.dims.first(), action_centres.first()) {
            let levels = u32::from(dim.bits).min(DELTA_LEVELS);
            // Dimension 0's offsets follow its two u16 counts at byte 8.
            let mut offsets = [0i16; MAX_CENTRES];
            for (k, slot) in offsets.iter_mut().enumerate().take(cs.len()) {
                *slot = rd16(out, k.saturating_mul(2).saturating_add(12))? as i16;
            }
            let (t_at, len) = (*tables_at.first()?, *lens.first()?);
            let table_bytes = out.get(t_at..t_at.saturating_add(len.saturating_mul(4)))?;
            let (table, _) = table_bytes.as_chunks::<4>();
            let d = DimTable {
                centres: cs.len(),
                offsets,
                table,
            };
            let mut deltas = [0i32; (1 << DELTA_LEVELS) * MAX_CENTRES];
            let mut n = 0usize;
            for_each_delta(&d, dim, levels, |x| {
                if let Some(slot) = deltas.get_mut(n) {
                    *slot = x;
                }
                n = n.saturating_add(1);
            });
            let mut put = |at: usize, b: &[u8]| -> Option<()> {
                out.get_mut(at..at.checked_add(b.len())?)?
                    .copy_from_slice(b);
                Some(())
            };
            put(at, &(levels as u16).to_le_bytes())?;
            put(at.saturating_add(2), &[0, 0])?;
            at = at.saturating_add(4);
            for x in deltas.get(..n)? {
                put(at, &x.to_le_bytes())?;
                at = at.saturating_add(4);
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
            weights: (0..n_w).map(|_| (rnd() * 8_000_000.0) as i32).collect(),
            weight_exp: 16,
        }
    }

    fn blob(p: &AnyPolicy) -> std::vec::Vec<u8> {
        let mut buf = vec![0u8; 64 * 1024];
        let n = p.to_blob_separable(&mut buf).unwrap();
        buf.truncate(n);
        buf
    }

    /// The tables: 512 entries of 4 bytes for the pendulum's 8-bit dimension (its 511
    /// distances, padded to a power of two; 2 KB), found and checked when the blob loads; a
    /// blob without them decides as before.
    #[test]
    fn tables_travel_in_the_blob() {
        let p = policy(1, 1);
        let b = blob(&p);
        let loaded = AnyPolicy::from_blob(&b).unwrap();
        assert_eq!(loaded, p);
        let h = Header::read(&b).unwrap();
        // Tables (512 entries), then the top 6 levels' differences (63 nodes × 6 centres).
        let tables_end = 8 + 4 + 2 * 6 + 512 * 4;
        assert_eq!(usize::from(h.trailer_len), tables_end + 4 + 63 * 6 * 4);
        let lat = Lattice::from_blob(&b, &loaded).unwrap().expect("tables");
        assert_eq!((lat.n_dims, lat.delta_levels), (1, DELTA_LEVELS));
        // Without the differences: the same decisions, the tables read on every level.
        let trailer = h.trailer(&b).to_vec();
        let mut short = vec![0u8; 8192];
        let n = p
            .to_blob_with_trailer(&trailer[..tables_end], &mut short)
            .unwrap();
        let lat0 = Lattice::from_blob(&short[..n], &p)
            .unwrap()
            .expect("tables");
        assert_eq!(lat0.delta_levels, 0);
        for k in 0..500 {
            let s = [
                I16F16::from_num(k as f64 / 80.0 - 3.1),
                I16F16::from_num((k as f64 / 7.0) % 4.0 - 2.0),
            ];
            assert_eq!(
                p.decide_separable(&lat, &s).unwrap().codes,
                p.decide_separable(&lat0, &s).unwrap().codes
            );
        }
        // A difference that is not the tables' (with a valid CRC) is refused.
        let mut wrong = trailer.clone();
        wrong[tables_end + 4 + 5 * 4] ^= 1;
        let n = p.to_blob_with_trailer(&wrong, &mut short).unwrap();
        assert!(Lattice::from_blob(&short[..n], &p).is_err());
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

    /// The one-state-coordinate, one-dimension path computes what the general one does:
    /// the same decision for every state of a sweep, on several random policies.
    #[test]
    fn the_1x1_path_decides_as_the_general_path() {
        for seed in 1..=6 {
            let p = policy(seed, 1);
            let b = blob(&p);
            let lat = Lattice::from_blob(&b, &p).unwrap().unwrap();
            assert_eq!(
                lat.dims[0].table.len(),
                LATTICE_FAST_LEN,
                "the fast path applies"
            );
            for k in 0..2000 {
                let s = [
                    I16F16::from_num((k as f64 / 300.0 - 3.3) * 0.9),
                    I16F16::from_num((k as f64 / 17.0) % 5.0 - 2.5),
                ];
                let fast = p.decide_separable(&lat, &s).unwrap();
                let general = p.decide_lattice_general(&lat, 1, &s);
                assert_eq!(fast.codes, general.codes, "seed {seed} state {s:?}");
            }
        }
    }

    /// The fast path's values against f64 (the dequantised policy, V - w_0), on every node
    /// of many states: |error| ≤ 6e-6 · Σ|w| (measured ≤ 4.1e-6) — the Gaussian's 1.5e-5 on
    /// the state factors dominates; the lattice tables are exact to 1e-9. Decisions are compared with
    /// the f64 search and the generic fixed-point search for information.
    #[test]
    fn fast_values_are_within_the_bound_of_f64() {
        for (seed, dims) in [(1, 1), (2, 1), (3, 2)] {
            let p = policy(seed, dims);
            let b = blob(&p);
            let lat = Lattice::from_blob(&b, &p).unwrap().unwrap();
            let float = p.dequantise();
            let sum_w: f64 = float.weights.iter().skip(1).map(|w| w.abs()).sum();
            let scale = libm::exp2(f64::from(lat.shift) - 60.0 - f64::from(p.weight_exp));
            let mut worst = 0.0f64;
            for k in 0..200 {
                let s = [
                    I16F16::from_num((k as f64 / 40.0 - 2.5) * 0.7),
                    I16F16::from_num(k as f64 / 23.0 % 3.0 - 1.5),
                ];
                let sf: std::vec::Vec<f64> = s.iter().map(|x| x.to_num()).collect();
                let mut terms = StateTerms::<Fixed, 512> {
                    coords: [I8F24::ZERO; crate::features::MAX_AXES],
                    n_coords: 0,
                    sums: [I8F24::ZERO; 512],
                    n_sums: 0,
                    scratch: [I8F24::ZERO; 512],
                };
                p.fill_state_terms(&mut terms, &s);
                let na = lat
                    .dims
                    .iter()
                    .take(lat.n_dims)
                    .map(|d| d.centres)
                    .product::<usize>();
                let mut c = vec![0i64; na];
                for (i, st) in terms.sums().iter().enumerate() {
                    let g = Fixed::kernel(Kernel::Gaussian, *st).to_bits();
                    for (j, cj) in c.iter_mut().enumerate() {
                        *cj += i64::from(p.weights[1 + i * na + j]) * i64::from(g);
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
                    worst = worst.max((fast - exact).abs() / sum_w);
                }
            }
            println!("seed {seed}, {dims} action dimension(s): worst error {worst:e} of Σ|w|");
            assert!(worst <= 6e-6, "seed {seed}: worst error {worst:e} of Σ|w|");
        }
    }

    /// Host decisions through the tables never panic and stay in range; how often they
    /// equal the generic fixed-point path's is printed (they round differently).
    #[test]
    fn fast_decisions_are_codes_in_range() {
        let p = policy(1, 1);
        let b = blob(&p);
        let lat = Lattice::from_blob(&b, &p).unwrap().unwrap();
        let mut same = 0;
        for k in 0..500 {
            let s = [
                I16F16::from_num(k as f64 / 100.0 - 2.5),
                I16F16::from_num((k * 7 % 300) as f64 / 100.0 - 1.5),
            ];
            let a = p.decide_with_lattice(Some(&lat), &s).unwrap();
            let g = p.decide(&s).unwrap();
            same += usize::from(a == g);
            assert!(a.codes[0] <= 255);
        }
        println!("fast path = generic fixed-point path on {same} of 500 states");
        assert_eq!(
            p.decide_with_lattice(Some(&lat), &[I16F16::ZERO]),
            Err(Error::StateLength {
                expected: 2,
                got: 1
            })
        );
    }
}
