//! Dense f64 matrix products for the statistics: matrixmultiply's blocked `dgemm` on nalgebra matrices.
//!
//! nalgebra is used without its `std` feature (which would switch on `num-complex/std` and so rebuild burn's whole
//! dependency tree); without `std` its own products are plain loops, so the large ones (cross products of the
//! centred data, covariances, Gram matrices) go through matrixmultiply here, already in the dependency tree.

use nalgebra::DMatrix;

/// op(a)·op(b) with op = transpose when the flag is set.
pub fn product(a: &DMatrix<f64>, transpose_a: bool, b: &DMatrix<f64>, transpose_b: bool) -> DMatrix<f64> {
    let (m, k) = if transpose_a { (a.ncols(), a.nrows()) } else { (a.nrows(), a.ncols()) };
    let (kb, n) = if transpose_b { (b.ncols(), b.nrows()) } else { (b.nrows(), b.ncols()) };
    assert_eq!(k, kb, "inner dimensions differ: {k} and {kb}");
    let mut c = DMatrix::<f64>::zeros(m, n);
    if m == 0 || n == 0 || k == 0 {
        return c;
    }
    // Column-major storage: element (i, j) of an r-row matrix sits at i + j·r. op(a)(i, l) is a(i, l) (strides 1,
    // rows) or a(l, i) (strides rows, 1); likewise for b.
    let strides = |x: &DMatrix<f64>, t: bool| if t { (x.nrows() as isize, 1) } else { (1, x.nrows() as isize) };
    let ((rsa, csa), (rsb, csb)) = (strides(a, transpose_a), strides(b, transpose_b));
    // SAFETY: the pointers cover a.len(), b.len() and c.len() = m·n elements; with the strides above every index
    // dgemm forms, for i < m, l < k, j < n, lies inside its matrix, and c does not alias a or b.
    unsafe {
        matrixmultiply::dgemm(
            m,
            k,
            n,
            1.0,
            a.as_ptr(),
            rsa,
            csa,
            b.as_ptr(),
            rsb,
            csb,
            0.0,
            c.as_mut_ptr(),
            1,
            m as isize,
        );
    }
    c
}

/// a·bᵀ.
pub fn a_bt(a: &DMatrix<f64>, b: &DMatrix<f64>) -> DMatrix<f64> {
    product(a, false, b, true)
}

/// aᵀ·b.
pub fn at_b(a: &DMatrix<f64>, b: &DMatrix<f64>) -> DMatrix<f64> {
    product(a, true, b, false)
}

/// a·b.
pub fn ab(a: &DMatrix<f64>, b: &DMatrix<f64>) -> DMatrix<f64> {
    product(a, false, b, false)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn products_agree_with_the_definition() {
        let a = DMatrix::from_fn(7, 9, |i, j| (i as f64 * 0.3 - j as f64 * 0.7).sin());
        let b = DMatrix::from_fn(8, 9, |i, j| (i as f64 * 1.1 + j as f64 * 0.2).cos());
        let c = a_bt(&a, &b);
        for i in 0..7 {
            for j in 0..8 {
                let want: f64 = (0..9).map(|l| a[(i, l)] * b[(j, l)]).sum();
                assert!((c[(i, j)] - want).abs() < 1e-12);
            }
        }
        let g = at_b(&a, &a);
        assert_eq!(g.shape(), (9, 9));
        assert!((g[(2, 5)] - (0..7).map(|r| a[(r, 2)] * a[(r, 5)]).sum::<f64>()).abs() < 1e-12);
        let p = ab(&a, &b.transpose());
        assert!((p - c).abs().max() < 1e-12);
    }
}
