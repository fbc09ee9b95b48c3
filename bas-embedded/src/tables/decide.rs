//! Deciding through the tables: the node tables' one product per state cell and level, the
//! factor tables' per-centre products below them.
use super::*;
use crate::action::Node;

impl<'a> Tables<'a> {
    /// `V(l) - V(r)` of tree node `node` from its node table: `Σ_i k_i b_i(node)` over the
    /// state factors `k`, the Gaussian's Q10.22 (raw bits, 0..=2^22), exact.
    #[inline(always)]
    pub(super) fn node_diff(&self, node: usize, k: &[I8F24]) -> i64 {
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
pub(super) fn dot_long(lo: &[[u8; 2]], hi: &[u8], k: &[I8F24]) -> i64 {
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
pub(super) fn dot_halves(lo: &[[u8; 2]], hi: &[u8], k: &[I8F24]) -> i64 {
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

/// `c_j = (Σ_i w_ij g_i) >> shift` for `na ≤ MAX_CENTRES` action cells from the state factors
/// `g` (Q2.30) and the weights after `w_0`, row by row (one state cell's weights at a time):
/// exact sums, shifted so that each fits an i32.
#[inline(always)]
pub(super) fn coefficients(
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

/// The next node of the search and of the heap-ordered tables after a level's comparison:
/// `diff > 0` goes left (child `2 i + 1`), else right (ties go right), without a branch.
#[inline(always)]
pub(super) fn descend(here: Node, index: usize, diff: i64) -> (Node, usize) {
    let mask = Fixed::left_mask(diff, 0);
    let right = (mask.wrapping_add(1) & 1) as usize;
    (
        here.choose(mask),
        index.wrapping_mul(2).wrapping_add(1).wrapping_add(right),
    )
}

impl<const S: usize, const D: usize, const F: usize> Policy<Fixed, S, D, F> {
    /// Decide through the blob's tables when it has them, else by the general search (what
    /// [`Controller::decide`](crate::Controller::decide) does; the tests compare paths with it).
    #[cfg(test)]
    pub(crate) fn decide_with_tables(
        &self,
        lattice: Option<&Tables<'_>>,
        state: &[I16F16],
    ) -> Result<Action<D>, Error> {
        match lattice {
            // Without the Gaussian's table in the build no policy with tables loads.
            #[cfg(feature = "kernel-gaussian")]
            Some(l) => self.decide_factored(l, state),
            _ => self.decide_general(state),
        }
    }

    /// Binary action search with the factorised Gaussian (see the module docs):
    /// [`decide_node_tables`](Self::decide_node_tables) when the node tables cover every level, else
    /// the path for any shape.
    #[inline(never)]
    pub(crate) fn decide_factored(
        &self,
        lat: &Tables<'_>,
        state: &[I16F16],
    ) -> Result<Action<D>, Error> {
        if self
            .action
            .dims
            .first()
            .is_some_and(|d| lat.tables_every_level(d))
        {
            return self.decide_node_tables(lat, state);
        }
        self.check_state_len(state.len())?;
        let nd = self.action.dims.len().min(D).min(lat.n_dims);
        Ok(self.decide_factored_levels(lat, nd, state))
    }

    /// The state factors `g_i` of `state` in Q10.22, in the sums of `terms` (raw bits).
    #[inline(always)]
    pub(super) fn state_factors(&self, terms: &mut StateTerms<Fixed, F>, state: &[I16F16]) {
        self.fill_state_terms(terms, state);
        let ns = terms.n_sums;
        for s in terms.sums.iter_mut().take(ns) {
            // The Gaussian's Q2.30 is its Q10.22 shifted up by 8 (exactly).
            *s = I8F24::from_bits(Fixed::kernel(Kernel::Gaussian, *s).to_bits() >> 8);
        }
    }

    /// The decision when the node tables cover every level of the one action dimension
    /// (what [`decide_factored`](Self::decide_factored) calls then; a firmware built for
    /// such a blob calls it directly, so that no other decision path is linked): per level
    /// one product per state cell, nothing else. Refuses a lattice that does not table
    /// every level.
    #[inline(never)]
    pub(crate) fn decide_node_tables(
        &self,
        lat: &Tables<'_>,
        state: &[I16F16],
    ) -> Result<Action<D>, Error> {
        self.check_state_len(state.len())?;
        let Some(dim) = self
            .action
            .dims
            .first()
            .filter(|d| lat.tables_every_level(d))
        else {
            return Err(Error::Invalid("lattice: not every level is tabled"));
        };
        let (mut here, mut index) = (Node::root(dim), 0usize);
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
        // The cells' squared distances, then the kernel. One state coordinate (the thesis's
        // shape): its cells are its centres, distance and kernel in one pass; except on
        // ARMv6-M, where the kernel is applied in one pass for both shapes (one copy of it
        // in flash: the Cortex-M0 firmware of the largest map is at its 16 KiB).
        let gaussian =
            |t: I8F24| I8F24::from_bits(Fixed::kernel(Kernel::Gaussian, t).to_bits() >> 8);
        let fused = cfg!(not(any(armv6m, armv8m_base)));
        let (m, done) = match (coords.get(..n_coords), centres.first()) {
            (Some([x]), Some(cs)) => {
                for (ki, c) in k.iter_mut().zip(cs) {
                    *ki = Fixed::sq_dist(*x, *c);
                    if fused {
                        *ki = gaussian(*ki);
                    }
                }
                (cs.len(), fused)
            }
            _ => {
                let m = grid_sums::<Fixed>(
                    coords.get(..n_coords).unwrap_or(&[]),
                    centres.get(..n_coords).unwrap_or(&[]),
                    &mut k,
                );
                (m, false)
            }
        };
        if !done {
            for ki in k.iter_mut().take(m) {
                *ki = gaussian(*ki);
            }
        }
        let k = k.get(..m).unwrap_or(&[]);
        for _ in 0..lat.node_levels {
            (here, index) = descend(here, index, lat.node_diff(index, k));
        }
        let mut codes = heapless::Vec::new();
        let _ = codes.push(here.code());
        Ok(Action { codes })
    }

    /// [`decide_factored`](Self::decide_factored) for any shape (`nd` dimensions): the
    /// tabled top levels of one dimension from the node tables, every other level from the
    /// `c_j` and the factor tables.
    #[inline(never)]
    pub(super) fn decide_factored_levels(
        &self,
        lat: &Tables<'_>,
        nd: usize,
        state: &[I16F16],
    ) -> Action<D> {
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
        let mut node = [Node::default(); D];
        let mut h = [0u32; D];
        for ((n, x), dim) in node.iter_mut().zip(h.iter_mut()).zip(&self.action.dims) {
            *n = Node::root(dim);
            *x = n.point();
        }
        // The node-table index of dimension 0's node (heap order), for its tabled levels.
        let mut index = 0usize;
        for (j, level) in self.action.steps() {
            if j >= nd {
                continue;
            }
            let here = node.get(j).copied().unwrap_or_default();
            let (l, r) = here.children();
            let (l, r) = (l.point(), r.point());
            // V(left) - V(right) (in one of two scales; only its sign is used).
            let diff = match (lat.dims.first(), nd) {
                (Some(_), 1) if level <= lat.node_levels => lat.node_diff(index, k16),
                // One dimension: both children's factors in one pass over the centres.
                (Some(d), 1) => {
                    let mut acc = 0i64;
                    let n = d.centres.min(c.len()).min(MAX_CENTRES);
                    let offsets = d.offsets.get(..n).unwrap_or(&[]);
                    for (o, cj) in offsets.iter().zip(c.get(..n).unwrap_or(&[])) {
                        let f = Tables::factor(d.table(), *o, l).wrapping_sub(Tables::factor(
                            d.table(),
                            *o,
                            r,
                        ));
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
                        *slot = self.factored_value(lat, c, h.get(..nd).unwrap_or(&[]));
                    }
                    Fixed::diff(v[0], v[1])
                }
            };
            let next;
            (next, index) = descend(here, index, diff);
            if let (Some(n), Some(x)) = (node.get_mut(j), h.get_mut(j)) {
                *n = next;
                *x = next.point();
            }
        }
        let mut codes = heapless::Vec::new();
        for n in node.iter().take(nd) {
            let _ = codes.push(n.code());
        }
        Action { codes }
    }
    /// `Σ_j a_j(h) c_j` over the action cells (last dimension fastest).
    #[inline(always)]
    pub(super) fn factored_value(&self, lat: &Tables<'_>, c: &[I8F24], h: &[u32]) -> i64 {
        match (lat.dims.first(), h) {
            // One action dimension: the cell factors are the table entries themselves.
            (Some(d), [h0]) if lat.n_dims == 1 => {
                let mut acc = 0i64;
                for (o, cj) in d.offsets.iter().zip(c).take(d.centres) {
                    let a = Tables::factor(d.table(), *o, *h0);
                    acc = Fixed::mac(acc, cj.to_bits(), fixed::types::I2F30::from_bits(a));
                }
                acc
            }
            _ => {
                // Several: per-dimension factors, then their products cell by cell.
                let mut f = [[0i32; MAX_CENTRES]; MAX_DIMS];
                for ((fd, d), hd) in f.iter_mut().zip(lat.dims.iter()).zip(h).take(lat.n_dims) {
                    for (slot, o) in fd.iter_mut().zip(d.offsets.iter()).take(d.centres) {
                        *slot = Tables::factor(d.table(), *o, *hd);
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
}
