//! The similarity `x ↦ R(r)·diag(s)·x + t` as burn tensor ops, differentiable in s, r and t.
//!
//! R(r) is the batched Rodrigues map [`crate::avatar::jacobian::rotation_exp`] (shared with SurFhead's Jacobian
//! blend skinning): R = I + A·K + B·K², K = \[r\]×, with A = sin θ/θ and B = (1 − cos θ)/θ² taken from their
//! Taylor series near θ = 0, so the value and the gradient stay finite and exact at r = 0, where ASA starts.

use burn::prelude::*;

use crate::avatar::jacobian::rotation_exp;

/// R(r) \[3, 3\] of a rotation vector r \[1, 3\] (Rodrigues).
pub fn rotation_matrix(r: Tensor<2>) -> Tensor<2> {
    rotation_exp(r).reshape([3, 3])
}

/// Applies `x ↦ R(r)·diag(s)·x + t` to points \[N, 3\]; s, r, t are \[1, 3\].
pub fn apply_similarity(points: Tensor<2>, s: Tensor<2>, r: Tensor<2>, t: Tensor<2>) -> Tensor<2> {
    let scaled = points * s;
    scaled.matmul(rotation_matrix(r).transpose()) + t
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::{Mat3, Vec3};

    fn row(v: [f32; 3], device: &Device) -> Tensor<2> {
        Tensor::from_data(TensorData::new(v.to_vec(), [1, 3]), device)
    }

    #[test]
    fn matches_glam_and_is_smooth_at_zero() {
        let device = Device::flex();
        for r in [[0.3f32, -0.2, 0.5], [1e-5, 2e-5, -1e-5], [0.0, 0.0, 0.0], [2.5, 0.1, -1.0]] {
            let got = rotation_matrix(row(r, &device)).try_into_vec_as::<f32>().unwrap();
            let rv = Vec3::from(r);
            let want =
                if rv.length() > 0.0 { Mat3::from_axis_angle(rv.normalize(), rv.length()) } else { Mat3::IDENTITY };
            // glam is column-major; ours is row-major.
            let want = want.transpose().to_cols_array();
            for (g, w) in got.iter().zip(want) {
                assert!((g - w).abs() < 1e-6, "r {r:?}: {got:?} vs {want:?}");
            }
        }
        // The gradient at r = 0 is finite and equals the skew generators' (dR/dr_i = E_i).
        let ad = Device::flex().autodiff();
        let r = row([0.0; 3], &ad).require_grad();
        let m = rotation_matrix(r.clone());
        let weights =
            Tensor::<2>::from_data(TensorData::new((0..9).map(|i| i as f32).collect::<Vec<_>>(), [3, 3]), &ad);
        let grads = (m * weights).sum().backward();
        let g = r.grad(&grads).unwrap().try_into_vec_as::<f32>().unwrap();
        // Σ W ∘ E_i: E_x has −1 at (1,2) and +1 at (2,1): −5 + 7 = 2; E_y: +2 − 6 = −4; E_z: −1 + 3 = 2.
        assert_eq!(g, vec![2.0, -4.0, 2.0]);
    }
}
