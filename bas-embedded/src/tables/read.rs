//! Reading the tables of a blob, in place: their layout, checked against the policy.
use super::*;

impl<'a> Tables<'a> {
    /// The tables of `blob` (already loaded into `policy`), or `None` when the blob has none:
    /// [`read`](Self::read), then [`verify`](Self::verify). What the host tools call.
    #[cfg(test)]
    pub(crate) fn from_blob<const S: usize, const D: usize, const F: usize>(
        blob: &'a [u8],
        policy: &Policy<Fixed, S, D, F>,
    ) -> Result<Option<Self>, Error> {
        let mut lat = Tables::EMPTY;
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
    pub(crate) fn read<const S: usize, const D: usize, const F: usize>(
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

    /// The body of [`read`](Self::read) (leaves `self` partly filled on an error).
    pub(super) fn fill<const S: usize, const D: usize, const F: usize>(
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
        let bad = Error::Invalid("trailer: tables do not fit the policy");
        if t.get(0..4) != Some(&TABLES_MAGIC[..]) {
            return Err(Error::Invalid("trailer: not tables"));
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
            let n = usize::from(le16(t, at).ok_or(bad)?);
            let len = usize::from(le16(t, at.saturating_add(2)).ok_or(bad)?);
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
                let o = le16(t, off.saturating_add(c.saturating_mul(2))).ok_or(bad)? as i16;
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
            let levels = u32::from(le16(t, at).ok_or(bad)?);
            if le16(t, at.saturating_add(2)) != Some(NODE_TAG) {
                return Err(Error::Invalid(
                    "trailer: tables of another layout (export the model again)",
                ));
            }
            let m = usize::from(le16(t, at.saturating_add(4)).ok_or(bad)?);
            let state_cells = state_cells(centres, policy.state_axes.len());
            if levels == 0
                || levels > dim.depth()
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
}
