//! Writing the tables: the trailer the exporter appends to a Gaussian policy's blob.
use super::*;

/// The exact node-table sums `b_i(node) = Σ_j w_ij (a_j(l) - a_j(r))` of the
/// one-dimensional `policy` (nodes in heap order, state cells innermost), with `na` action
/// centres whose factor at half-code `h` is `factor(h, j)` (Q2.30). `None` when the policy is
/// not of that shape.
pub(super) fn node_sums<const S: usize, const D: usize, const F: usize>(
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
    for_each_node(dim, levels, |l, r| {
        let mut d = [0i128; MAX_CENTRES];
        for (j, dj) in d.iter_mut().enumerate().take(na) {
            *dj = factor(l, j).wrapping_sub(factor(r, j));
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
pub(super) fn node_entry(x: i128, q: u8) -> i128 {
    match q {
        0 => x,
        q => x.wrapping_add(1i128 << (q.wrapping_sub(1) & 127)) >> (q & 127),
    }
}

/// The action factor `G(|h - o|)` of a centre on the search lattice at offset `o`, Q2.30.
pub(super) fn lattice_factor(h: u32, o: i16, step: f64) -> i128 {
    let k = (i64::from(h).wrapping_sub(i64::from(o))).unsigned_abs() as usize;
    i128::from(factor_q30(k, step))
}

/// The action factor `exp(-(y(h) - c)²/2)` of centre `c` anywhere (off the lattice) at
/// half-code `h` of `axis`, Q2.30, from the fixed-point policy's own numbers (f64 through
/// `libm`: the same bits on every platform).
pub(super) fn free_factor(axis: &crate::policy::ActionAxis<Fixed>, c: I8F24, h: u32) -> i128 {
    let x =
        axis.origin.to_num::<f64>() + f64::from(h) * axis.step.to_num::<f64>() - c.to_num::<f64>();
    i128::from(libm::round(libm::exp(-x * x / 2.0) * f64::from(1u32 << 30)) as i32)
}

impl<const S: usize, const D: usize, const F: usize> Policy<Fixed, S, D, F> {
    /// Whether every action centre lies on its dimension's search lattice (`c = y(o)` for an
    /// integer half-code `o` within ±30,000), so that its factors are `G(|h - o|)`.
    pub(super) fn centres_on_lattice(
        &self,
        action_centres: &[heapless::Vec<I8F24, MAX_CENTRES>],
    ) -> bool {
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
    pub(super) fn action_factor<'p>(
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

    /// [`to_blob`](Self::to_blob), with the tables as the trailer when the policy has
    /// a Gaussian RBF grid, binary V search and every action centre on its dimension's
    /// search lattice (and the tables take at most 16 KiB); otherwise the
    /// same blob as `to_blob`. The tables are computed from the fixed-point policy.
    /// `listed` holds the values of every listed dimension, as for
    /// [`to_blob_parts`](Self::to_blob_parts).
    pub fn to_blob_with_tables(&self, listed: &[&[f32]], buf: &mut [u8]) -> Result<usize, Error> {
        self.to_blob_with_node_bytes(listed, MAX_NODE_TABLE_BYTES, buf)
    }

    /// [`to_blob_with_tables`](Self::to_blob_with_tables) with at most `node_bytes` of node
    /// tables (the tests also make blobs with fewer tabled levels).
    pub(super) fn to_blob_with_node_bytes(
        &self,
        listed: &[&[f32]],
        node_bytes: usize,
        buf: &mut [u8],
    ) -> Result<usize, Error> {
        let mut trailer = [0u8; MAX_TABLE_BYTES];
        let n = self.tables_trailer(node_bytes, &mut trailer).unwrap_or(0);
        self.to_blob_parts(listed, trailer.get(..n).unwrap_or(&[]), buf)
    }

    /// Write the lattice trailer into `out`; its length, or `None` when it does not apply.
    pub(super) fn tables_trailer(&self, node_bytes: usize, out: &mut [u8]) -> Option<usize> {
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
        let state_cells = state_cells(centres, self.state_axes.len());
        // One dimension: as many levels of node tables as `node_bytes` holds.
        let levels = match (nd, self.action.dims.first()) {
            (1, Some(dim)) => (0..=dim.depth())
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
        let every = self.action.dims.first().map(|d| d.depth()) == Some(levels);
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
        put(0, &TABLES_MAGIC)?;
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
            let mut largest = [0u128; crate::action::MAX_DEPTH as usize];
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
            let mut shifts = [0u8; crate::action::MAX_DEPTH as usize];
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
