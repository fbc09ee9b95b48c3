//! What only a host does with the tables: every entry recomputed from the weights, and the
//! error bound of a comparison per level.
use super::write::{node_entry, node_sums};
use super::*;

impl<'a> Tables<'a> {
    /// Check every entry against what the exporter computes from `policy` (the one read
    /// with): each factor `G(k)`, and each node table entry summed again from the weights.
    /// Refuses tables that are not exactly the policy's, so that a blob whose tables were
    /// altered (with a valid CRC) cannot decide otherwise than its weights say. It evaluates
    /// `exp` in f64 for every entry: cheap on a host, slow on a microcontroller without a
    /// floating-point unit (a firmware may skip it: the CRC still covers the tables).
    pub(crate) fn verify<const S: usize, const D: usize, const F: usize>(
        &self,
        policy: &Policy<Fixed, S, D, F>,
    ) -> Result<(), Error> {
        let bad = Error::Invalid("trailer: tables are not the policy's");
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
}
