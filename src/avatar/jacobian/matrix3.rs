//! Batched 3×3 matrix algebra on \[N,3,3\] tensors (row-major: `m[n][i][j]` is row i, column j), the building
//! blocks of the deformation-transfer Jacobians and their polar decomposition (docs/avatar.md §10 items 2-3).
//!
//! Everything works on the three columns c0, c1, c2 of each matrix: det M = c0·(c1 × c2), and the rows of M⁻¹ are
//! (c1 × c2, c2 × c0, c0 × c1)/det M — the cofactor formula written with cross products. All of it is plain burn
//! tensor ops, so it runs on any backend and differentiates through autodiff.

use burn::prelude::*;

use crate::avatar::binding::cross;

/// Column `j` of every matrix, \[N,3\].
pub(crate) fn column(m: &Tensor<3>, j: usize) -> Tensor<2> {
    let n = m.dims()[0];
    m.clone().slice(s![.., .., j..j + 1]).reshape([n, 3])
}

/// Matrices \[N,3,3\] whose columns are the given \[N,3\] tables.
pub(crate) fn from_columns(columns: [Tensor<2>; 3]) -> Tensor<3> {
    Tensor::stack(columns.to_vec(), 2)
}

/// Matrices \[N,3,3\] whose rows are the given \[N,3\] tables.
pub(crate) fn from_rows(rows: [Tensor<2>; 3]) -> Tensor<3> {
    Tensor::stack(rows.to_vec(), 1)
}

/// Row-wise dot product of \[N,3\] tables, \[N,1\].
pub(crate) fn dot(a: Tensor<2>, b: Tensor<2>) -> Tensor<2> {
    (a * b).sum_dim(1)
}

/// The \[N,3,3\] identity, one per row of `like`.
pub(crate) fn identity_like(like: &Tensor<3>) -> Tensor<3> {
    let n = like.dims()[0];
    Tensor::<2>::eye(3, &like.device()).unsqueeze::<3>().repeat_dim(0, n)
}

/// Per-matrix squared Frobenius norm, \[N,1,1\].
pub(crate) fn frobenius_sq(m: Tensor<3>) -> Tensor<3> {
    m.square().sum_dim(2).sum_dim(1)
}

/// Diagonal of every matrix, \[N,3\].
pub(crate) fn diagonal(m: Tensor<3>) -> Tensor<2> {
    let n = m.dims()[0];
    let eye = identity_like(&m);
    (m * eye).sum_dim(2).reshape([n, 3])
}

/// Adjugate adj M = det M · M⁻¹ \[N,3,3\]: rows c1 × c2, c2 × c0, c0 × c1. Defined (and smooth) for singular M too.
pub fn adjugate3(m: Tensor<3>) -> Tensor<3> {
    let (c0, c1, c2) = (column(&m, 0), column(&m, 1), column(&m, 2));
    from_rows([cross(c1.clone(), c2.clone()), cross(c2, c0.clone()), cross(c0, c1)])
}

/// Determinants \[N\] of matrices \[N,3,3\]: c0·(c1 × c2), the triple product of the columns.
pub fn det3(m: Tensor<3>) -> Tensor<1> {
    let n = m.dims()[0];
    let (c0, c1, c2) = (column(&m, 0), column(&m, 1), column(&m, 2));
    dot(c0, cross(c1, c2)).reshape([n])
}

/// Inverses \[N,3,3\] by the cofactor formula, adj M / det M. A singular matrix gives non-finite entries; callers
/// that can meet one guard the determinant first (as [`super::polar_decompose`] and
/// [`super::deformation_gradients`] do).
pub fn inverse3(m: Tensor<3>) -> Tensor<3> {
    let n = m.dims()[0];
    let det = det3(m.clone()).reshape([n, 1, 1]);
    adjugate3(m) / det
}

#[cfg(test)]
mod tests {
    use super::super::test_support::{from_matrices, random_matrix, rng, to_matrices};
    use super::*;

    #[test]
    fn det_and_inverse_match_nalgebra() {
        let device = Device::flex();
        let mut rng = rng(1);
        let mats: Vec<_> = (0..64).map(|_| random_matrix(&mut rng)).collect();
        let t = from_matrices(&mats, &device);
        let det = det3(t.clone()).try_into_vec_as::<f32>().unwrap();
        let inv = to_matrices(inverse3(t.clone()));
        let adj = to_matrices(adjugate3(t));
        for (k, m) in mats.iter().enumerate() {
            let want = m.determinant();
            assert!((det[k] as f64 - want).abs() < 1e-5 * (1.0 + want.abs()), "det {k}: {} vs {want}", det[k]);
            let want_inv = m.try_inverse().unwrap();
            let scale = 1.0 + want_inv.abs().max();
            assert!((inv[k] - want_inv).abs().max() < 1e-5 * scale, "inverse {k}: {} vs {want_inv}", inv[k]);
            assert!((adj[k] - want_inv * want).abs().max() < 1e-5 * scale * (1.0 + want.abs()));
        }
    }

    #[test]
    fn adjugate_of_a_singular_matrix_is_finite() {
        let device = Device::flex();
        let singular = nalgebra::Matrix3::new(1.0, 2.0, 3.0, 2.0, 4.0, 6.0, 0.5, -1.0, 2.0);
        let t = from_matrices(&[singular, nalgebra::Matrix3::zeros()], &device);
        assert_eq!(det3(t.clone()).try_into_vec_as::<f32>().unwrap(), vec![0.0, 0.0]);
        let adj = to_matrices(adjugate3(t));
        // adj M = cofactorᵀ; for this rank-2 matrix it is non-zero and M·adj M = 0.
        assert!((singular * adj[0]).abs().max() < 1e-6);
        assert!(adj[0].abs().max() > 1.0);
        assert_eq!(adj[1], nalgebra::Matrix3::zeros());
    }
}
