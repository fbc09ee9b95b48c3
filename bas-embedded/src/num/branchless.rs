//! Branch-free integer primitives: selections by mask, absolute values, long products and
//! their Cortex-M0 forms (no long multiply, no conditional execution), each with a fixed
//! instruction sequence.

/// `a` where `mask` is all ones, `b` where it is zero (for i64).
#[inline(always)]
pub(crate) fn select_i64(mask: u32, a: i64, b: i64) -> i64 {
    // On ARMv6-M (no conditional execution) a compiler that sees through the mask makes a
    // branch of it, and the instruction count would depend on the data: hide the mask.
    #[cfg(any(armv6m, armv8m_base))]
    let mask = core::hint::black_box(mask);
    let m = i64::from(mask as i32); // 0 or -1
    (a & m) | (b & !m)
}

/// `|x|` as u32 (so `i32::MIN` gives 2^31) without a branch: by the sign mask, on ARMv6-M
/// by [`abs_v6m`] (there the mask form becomes a branch).
#[inline(always)]
pub(crate) fn abs_masked(x: i32) -> u32 {
    #[cfg(any(armv6m, armv8m_base))]
    {
        abs_v6m(x)
    }
    #[cfg(not(any(armv6m, armv8m_base)))]
    {
        let m = x >> 31;
        (x ^ m).wrapping_sub(m) as u32
    }
}

/// `|x|` as `x · (±1)`, the sign `(x >> 31) | 1`: one multiply, which the compiler does not
/// turn into a branch on ARMv6-M (an opaque mask would cost a store and a load). Tested
/// against `unsigned_abs` on the host.
#[inline(always)]
#[cfg_attr(not(any(armv6m, armv8m_base)), allow(dead_code))]
pub(crate) fn abs_v6m(x: i32) -> u32 {
    x.wrapping_mul((x >> 31) | 1) as u32
}

/// All ones iff `hi ≥ 2^23`, for `hi ≤ 2^30` (the high word of a squared distance), on
/// ARMv6-M: `((hi >> 23) + 127) >> 7` is 1 for `hi >> 23` in 1..=128 and 0 for 0 —
/// arithmetic the compiler does not read as a comparison (which would become a branch
/// there), and no opaque value through memory. Tested against the comparison on the host.
#[inline(always)]
#[cfg_attr(not(any(armv6m, armv8m_base)), allow(dead_code))]
pub(crate) fn over_mask_v6m(hi: u32) -> u32 {
    0u32.wrapping_sub((hi >> 23).wrapping_add(127) >> 7)
}

/// All ones if `x < 0` (i64), else zero.
#[inline(always)]
pub(crate) fn neg_mask_i64(x: i64) -> u32 {
    (x >> 63) as u32
}

/// `a · b` as u64. ARMv6-M (Cortex-M0) and ARMv8-M Baseline have no long multiply and would call a
/// library routine: there, four 16-bit products, a fixed instruction sequence.
#[inline(always)]
pub(crate) fn mul_u32(a: u32, b: u32) -> u64 {
    #[cfg(not(any(armv6m, armv8m_base)))]
    {
        u64::from(a).wrapping_mul(u64::from(b))
    }
    #[cfg(any(armv6m, armv8m_base))]
    {
        mul_u32_halves(a, b)
    }
}

/// [`mul_u32`] by 16-bit halves (what ARMv6-M runs; tested against u64 on the host).
#[inline(always)]
#[cfg_attr(not(any(armv6m, armv8m_base)), allow(dead_code))]
pub(crate) fn mul_u32_halves(a: u32, b: u32) -> u64 {
    let (al, ah) = (a & 0xFFFF, a >> 16);
    let (bl, bh) = (b & 0xFFFF, b >> 16);
    let mid = u64::from(al.wrapping_mul(bh)).wrapping_add(u64::from(ah.wrapping_mul(bl)));
    (u64::from(ah.wrapping_mul(bh)) << 32)
        .wrapping_add(mid << 16)
        .wrapping_add(u64::from(al.wrapping_mul(bl)))
}

/// `a · b` as i64 (exact), through [`mul_u32`] on ARMv6-M:
/// `a·b ≡ ua·ub - 2^32 (ua·[b<0] + ub·[a<0])  (mod 2^64)`.
#[inline(always)]
pub(crate) fn mul_i32(a: i32, b: i32) -> i64 {
    #[cfg(not(any(armv6m, armv8m_base)))]
    {
        i64::from(a).wrapping_mul(i64::from(b))
    }
    #[cfg(any(armv6m, armv8m_base))]
    {
        mul_i32_halves(a, b)
    }
}

/// [`mul_i32`] from the unsigned halves product (ARMv6-M; tested against i64 on the host).
#[inline(always)]
#[cfg_attr(not(any(armv6m, armv8m_base)), allow(dead_code))]
pub(crate) fn mul_i32_halves(a: i32, b: i32) -> i64 {
    let p = mul_u32_halves(a as u32, b as u32);
    // The sign masks go through black_box: seen through, `mask & x` becomes a branch on
    // ARMv6-M, and the instruction count would follow the signs of the data.
    let (ma, mb) = core::hint::black_box(((a >> 31) as u32, (b >> 31) as u32));
    let corr = (ma & (b as u32)).wrapping_add(mb & (a as u32));
    p.wrapping_sub(u64::from(corr) << 32) as i64
}

/// Branch-free clamp of `x` to `[-lim, lim]` (lim ≥ 0, |x| < 2^62).
#[inline(always)]
pub(crate) fn clamp_i64(x: i64, lim: i64) -> i64 {
    let hi = select_i64(neg_mask_i64(lim.wrapping_sub(x)), lim, x);
    let lo = lim.wrapping_neg();
    select_i64(neg_mask_i64(hi.wrapping_sub(lo)), lo, hi)
}

/// Edge values of a 32-bit word, for the tests of the Cortex-M0 forms.
#[cfg(test)]
pub(crate) const EDGES: [u32; 10] = [
    0,
    1,
    2,
    0xFF,
    0x100,
    0xFFFF,
    0x1_0000,
    0x7FFF_FFFF,
    0x8000_0000,
    0xFFFF_FFFF,
];

/// Every pair of [`EDGES`], then 200,000 pseudo-random pairs (a fixed LCG): the operands
/// the Cortex-M0 forms are tested on.
#[cfg(test)]
pub(crate) fn probe_pairs() -> std::vec::Vec<(u32, u32)> {
    let mut x = 0x1234_5678u64;
    let mut next = || {
        x = x
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (x >> 32) as u32
    };
    let mut pairs = std::vec::Vec::new();
    for &a in &EDGES {
        for &b in &EDGES {
            pairs.push((a, b));
        }
    }
    for _ in 0..200_000 {
        pairs.push((next(), next()));
    }
    pairs
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The Cortex-M0 arithmetic (16-bit halves) equals the wide arithmetic, on edge values
    /// and a pseudo-random sweep.
    #[test]
    fn cortex_m0_arithmetic_is_exact() {
        for &(a, b) in &probe_pairs() {
            assert_eq!(mul_u32_halves(a, b), u64::from(a) * u64::from(b));
            let (ia, ib) = (a as i32, b as i32);
            assert_eq!(mul_i32_halves(ia, ib), i64::from(ia) * i64::from(ib));
            assert_eq!(abs_v6m(ia), ia.unsigned_abs());
        }
        for &a in &EDGES {
            assert_eq!(abs_v6m(a as i32), (a as i32).unsigned_abs(), "a = {a}");
        }
        for hi in (0..=1u32 << 30)
            .step_by(997)
            .chain([0, (1 << 23) - 1, 1 << 23, 1 << 30])
        {
            let want = if hi >= 1 << 23 { u32::MAX } else { 0 };
            assert_eq!(over_mask_v6m(hi), want, "hi = {hi}");
        }
    }
}
