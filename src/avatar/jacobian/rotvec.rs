//! Rotation vectors ↔ rotation matrices, batched and smooth at the identity: Jacobian blend skinning averages face
//! rotations in rotation-vector space (docs/avatar.md §10 item 3), and ASA's similarity uses the same exp map.
//!
//! exp (Rodrigues): R(r) = I + A·K + B·K², K = \[r\]×, θ = |r|, A = sin θ/θ, B = (1 − cos θ)/θ²; below θ² = 1e-6 the
//! ratios come from their Taylor series (A = 1 − θ²/6 + θ⁴/120, B = ½ − θ²/24 + θ⁴/720), selected by a mask.
//!
//! log: through the quaternion (w, u) of binding.rs's robust Shepperd conversion, moved to w ≥ 0; then
//! r = 2·atan2(|u|, w)·u/|u|, so θ ∈ \[0, π\] and the result is well defined up to θ = π. atan2 and u/|u| are
//! invariant to the quaternion's scale, so a nearly orthonormal R is fine. Below |u|² = 1e-6 the factor
//! 2·atan2(s, w)/s is its series 2/w − 2s²/(3w³), so value and gradient stay finite (and exact) at R = I. In both
//! maps the masked-out branch is evaluated at a safe dummy angle so its zero gradient never meets a NaN.

use burn::prelude::*;

use crate::avatar::binding::rotation_to_quaternion;

/// Below this θ² (exp) or |u|² (log) the series replace the ratios.
const SMALL_SQ: f32 = 1e-6;

/// The skew matrices \[r\]× \[N,3,3\] of rotation vectors r \[N,3\].
fn skew(r: Tensor<2>) -> Tensor<3> {
    let n = r.dims()[0];
    let device = r.device();
    // K = Σ_i r_i · E_i with the fixed generators E_x, E_y, E_z of so(3), row-major.
    let generators: [[f32; 9]; 3] = [
        [0.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 1.0, 0.0],
        [0.0, 0.0, 1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0],
        [0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    ];
    let e = Tensor::<2>::from_data(TensorData::new(generators.concat(), [3, 9]), &device);
    r.matmul(e).reshape([n, 3, 3])
}

/// Rotation matrices \[N,3,3\] of rotation vectors \[N,3\] (Rodrigues), smooth at r = 0 (see the module notes).
pub fn rotation_exp(v: Tensor<2>) -> Tensor<3> {
    let n = v.dims()[0];
    let theta_sq = v.clone().square().sum_dim(1); // [N,1]
    let small = theta_sq.clone().lower_elem(SMALL_SQ);
    let safe_sq = theta_sq.clone().mask_fill(small.clone(), 1.0);
    let theta = safe_sq.clone().sqrt();
    let a_exact = theta.clone().sin() / theta.clone();
    let b_exact = theta.cos().neg().add_scalar(1.0) / safe_sq;
    let t4 = theta_sq.clone().square();
    let a_series = theta_sq.clone().mul_scalar(-1.0 / 6.0).add_scalar(1.0) + t4.clone().mul_scalar(1.0 / 120.0);
    let b_series = theta_sq.mul_scalar(-1.0 / 24.0).add_scalar(0.5) + t4.mul_scalar(1.0 / 720.0);
    let a = a_exact.mask_where(small.clone(), a_series).reshape([n, 1, 1]);
    let b = b_exact.mask_where(small, b_series).reshape([n, 1, 1]);
    let k = skew(v);
    let eye = Tensor::<2>::eye(3, &k.device()).unsqueeze::<3>();
    eye + k.clone() * a + k.clone().matmul(k) * b
}

/// Rotation vectors \[N,3\] (angle in \[0, π\]) of rotation matrices \[N,3,3\], smooth at the identity (see the
/// module notes).
pub fn rotation_log(r: Tensor<3>) -> Tensor<2> {
    let n = r.dims()[0];
    let q = rotation_to_quaternion(r);
    let w = q.clone().slice(s![.., 0..1]);
    let u = q.slice(s![.., 1..4]);
    let hemisphere = w.clone().ones_like().mask_fill(w.clone().lower_elem(0.0), -1.0);
    let (w, u) = (w * hemisphere.clone(), u * hemisphere);
    let s_sq = u.clone().square().sum_dim(1); // [N,1]
    let small = s_sq.clone().lower_elem(SMALL_SQ);
    let s = s_sq.clone().mask_fill(small.clone(), 1.0).sqrt();
    let exact = s.clone().atan2(w.clone()).mul_scalar(2.0) / s;
    let safe_w = w.clone().mask_fill(small.clone().bool_not(), 1.0);
    let series =
        safe_w.clone().recip().mul_scalar(2.0) - s_sq / (safe_w.clone() * safe_w.clone() * safe_w).mul_scalar(1.5);
    let factor = exact.mask_where(small, series);
    (u * factor).reshape([n, 3])
}

#[cfg(test)]
mod tests {
    use super::super::test_support::{from_matrices, from_vectors, random_rotation, rng, to_matrices, to_vectors};
    use super::*;
    use nalgebra::{Matrix3, Rotation3, Vector3};
    use rand::Rng;

    #[test]
    fn log_matches_nalgebra_scaled_axis_and_round_trips() {
        let device = Device::flex();
        let mut rng = rng(21);
        let mut rots: Vec<Rotation3<f64>> = (0..300).map(|_| random_rotation(&mut rng, 3.1)).collect();
        rots.extend(
            [1e-4, 1e-3, 3.1, std::f64::consts::PI - 2e-3].map(|a| Rotation3::from_axis_angle(&Vector3::y_axis(), a)),
        );
        let mats: Vec<Matrix3<f64>> = rots.iter().map(|r| r.into_inner()).collect();
        let logs = rotation_log(from_matrices(&mats, &device));
        let back = to_matrices(rotation_exp(logs.clone()));
        for (k, (got, rot)) in to_vectors(logs).iter().zip(&rots).enumerate() {
            let want = rot.scaled_axis();
            assert!((got - want).norm() < 1e-5 * (1.0 + want.norm()), "{k}: {got} vs {want}");
            assert!(got.norm() <= std::f64::consts::PI + 1e-6);
            assert!((back[k] - mats[k]).abs().max() < 2e-6, "{k}: exp(log R) = {} vs {}", back[k], mats[k]);
        }
    }

    #[test]
    fn exp_matches_nalgebra_including_tiny_angles() {
        let device = Device::flex();
        let mut rng = rng(22);
        let mut vs: Vec<Vector3<f64>> = (0..200).map(|_| random_rotation(&mut rng, 3.1).scaled_axis()).collect();
        vs.extend([Vector3::zeros(), Vector3::new(1e-5, -2e-5, 1e-5), Vector3::new(0.0, 9e-4, 0.0)]);
        let got = to_matrices(rotation_exp(from_vectors(&vs, &device)));
        for (k, v) in vs.iter().enumerate() {
            let want = Rotation3::from_scaled_axis(*v).into_inner();
            assert!((got[k] - want).abs().max() < 1e-6, "{k}: {} vs {want}", got[k]);
        }
    }

    #[test]
    fn identity_gives_exact_zeros_and_finite_gradients() {
        let ad = Device::flex().autodiff();
        let eye = from_matrices(&[Matrix3::identity(); 2], &ad).require_grad();
        let log = rotation_log(eye.clone());
        let weights = Tensor::<2>::from_data([[1.0, 2.0, 3.0], [-1.0, 0.5, 2.0]], &ad);
        let grads = (log.clone() * weights).sum().backward();
        assert_eq!(log.try_into_vec_as::<f32>().unwrap(), vec![0.0; 6]);
        let g = eye.grad(&grads).unwrap().try_into_vec_as::<f32>().unwrap();
        assert!(g.iter().all(|x| x.is_finite()), "{g:?}");
        // d log / dR at I is the skew part: ∂r_x/∂R₂₁ = ½, ∂r_x/∂R₁₂ = −½ (and cyclic).
        assert!((g[7] - 0.5).abs() < 1e-6 && (g[5] + 0.5).abs() < 1e-6, "{g:?}");
    }

    #[test]
    fn gradient_of_exp_matches_central_differences_and_log_inverts_it() {
        let ad = Device::flex().autodiff();
        let mut rng = rng(23);
        let mut vs: Vec<Vector3<f64>> = (0..6).map(|_| random_rotation(&mut rng, 2.8).scaled_axis()).collect();
        vs.push(Vector3::zeros());
        let w: Vec<Matrix3<f64>> = vs.iter().map(|_| Matrix3::from_fn(|_, _| rng.random_range(-1.0..1.0))).collect();
        let v = from_vectors(&vs, &ad).require_grad();
        let loss = (rotation_exp(v.clone()) * from_matrices(&w, &ad)).sum();
        let got = to_vectors(v.grad(&loss.backward()).unwrap());
        let h = 1e-6;
        for (k, x) in vs.iter().enumerate() {
            let f = |x: Vector3<f64>| Rotation3::from_scaled_axis(x).into_inner().component_mul(&w[k]).sum();
            let want = Vector3::from_fn(|i, _| {
                let e = Vector3::from_fn(|j, _| if i == j { h } else { 0.0 });
                (f(x + e) - f(x - e)) / (2.0 * h)
            });
            assert!((got[k] - want).norm() < 1e-4 * (1.0 + want.norm()), "{k}: {} vs {want}", got[k]);
        }
        // log ∘ exp is the identity on |v| < π, so the gradient of Σ c·log(exp(v)) is c, also at v = 0.
        let v = from_vectors(&vs, &ad).require_grad();
        let c =
            Tensor::<2>::from_data(TensorData::new((0..21).map(|i| (i as f32 * 0.37).sin()).collect(), [7, 3]), &ad);
        let grads = (rotation_log(rotation_exp(v.clone())) * c.clone()).sum().backward();
        let g = v.grad(&grads).unwrap().try_into_vec_as::<f32>().unwrap();
        for (a, b) in g.iter().zip(c.try_into_vec_as::<f32>().unwrap()) {
            assert!((a - b).abs() < 1e-4, "{g:?}");
        }
    }
}
