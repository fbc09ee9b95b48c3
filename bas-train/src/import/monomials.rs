//! The monomials of a polynomial feature map given by its degree.

/// Every monomial of `axes` variables with total degree ≤ `degree`, in graded order.
pub fn monomials(axes: usize, degree: u8) -> Vec<Vec<u8>> {
    let mut out = Vec::new();
    for total in 0..=degree {
        let mut e = vec![0u8; axes];
        fill(&mut e, 0, total, &mut out);
    }
    out
}

fn fill(e: &mut Vec<u8>, i: usize, left: u8, out: &mut Vec<Vec<u8>>) {
    if i + 1 >= e.len() {
        if let Some(last) = e.last_mut() {
            *last = left;
            out.push(e.clone());
        } else if left == 0 {
            out.push(Vec::new());
        }
        return;
    }
    for k in (0..=left).rev() {
        e[i] = k;
        fill(e, i + 1, left - k, out);
    }
    e[i] = 0;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn monomials_up_to_degree() {
        assert_eq!(monomials(2, 1), vec![vec![0, 0], vec![1, 0], vec![0, 1]]);
        assert_eq!(monomials(3, 2).len(), 10);
        assert_eq!(monomials(1, 3), vec![vec![0], vec![1], vec![2], vec![3]]);
    }
}
