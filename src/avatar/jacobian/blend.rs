//! Jacobian blend skinning (docs/avatar.md §10 item 3): each Gaussian deforms with a blend of the Jacobians of its
//! bound face and that face's three edge neighbours, instead of the bound face's alone, which smooths the
//! deformation across triangle borders.
//!
//! Each face's J_f is polar-decomposed once, J_f = R_f·U_f, and r_f = log R_f. Per Gaussian with faces f_k and
//! weights w_k (a learned sigmoid, L1-normalised per row): R_b = exp(Σ w_k r_{f_k}), U_b = Σ w_k U_{f_k} and
//! J_b = R_b·U_b. Rotations blend in rotation-vector space, so neighbouring rotations whose vectors straddle the
//! angle π (r and −r describe nearly the same rotation there) blend poorly; face rotations of a head are far from
//! that. SurFhead detaches R_f and U_f in the blend (only the weights learn through it); here everything is
//! differentiable and a caller that wants SurFhead's behaviour detaches [`FacePolar`]'s tensors.

use burn::prelude::*;
use burn::tensor::activation::sigmoid;

use super::polar::polar_decompose;
use super::rotvec::{rotation_exp, rotation_log};
use crate::tensor_ops::select_rows;

/// L1 floor of the normalisation, as torch's `F.normalize(p=1)` (eps 1e-12).
const L1_EPS: f32 = 1e-12;

/// Blend weights \[N,K\] from logits \[N,K\]: sigmoid, then each row divided by its sum (floored at 1e-12).
pub fn blend_weights(logits: Tensor<2>) -> Tensor<2> {
    let positive = sigmoid(logits);
    let sum = positive.clone().sum_dim(1).clamp_min(L1_EPS);
    positive / sum
}

/// The polar pieces of every face's Jacobian, computed once per pose and shared by all Gaussians.
#[derive(Debug, Clone)]
pub struct FacePolar {
    /// log R_f, rotation vectors \[F,3\].
    pub rotvec: Tensor<2>,
    /// U_f = R_fᵀ J_f, stretch \[F,3,3\].
    pub stretch: Tensor<3>,
}

/// A blended deformation per Gaussian.
#[derive(Debug, Clone)]
pub struct Blended {
    /// R_b = exp(Σ w_k r_{f_k}) \[N,3,3\].
    pub rotation: Tensor<3>,
    /// U_b = Σ w_k U_{f_k} \[N,3,3\].
    pub stretch: Tensor<3>,
    /// J_b = R_b·U_b \[N,3,3\].
    pub jacobian: Tensor<3>,
}

/// Polar-decomposes face Jacobians \[F,3,3\] (see [`polar_decompose`]) and takes the log of the rotations.
pub fn face_polar(face_jacobians: Tensor<3>) -> FacePolar {
    let (rotation, stretch) = polar_decompose(face_jacobians);
    FacePolar { rotvec: rotation_log(rotation), stretch }
}

/// Blends the faces' polar pieces per Gaussian: `skin_faces` \[N,K\] face indices (bound face first, see
/// [`super::skin_faces`]), `weights` \[N,K\] already normalised (see [`blend_weights`]).
pub fn blend_face_polar(faces: &FacePolar, skin_faces: Tensor<2, Int>, weights: Tensor<2>) -> Blended {
    let [n, k] = skin_faces.dims();
    let index = skin_faces.reshape([n * k]);
    let w = weights.reshape([n, k, 1]);
    let rotvecs = select_rows(faces.rotvec.clone(), index.clone()).reshape([n, k, 3]);
    let rotation = rotation_exp((rotvecs * w.clone()).sum_dim(1).reshape([n, 3]));
    let f = faces.stretch.dims()[0];
    let stretches = select_rows(faces.stretch.clone().reshape([f, 9]), index).reshape([n, k, 9]);
    let stretch = (stretches * w).sum_dim(1).reshape([n, 3, 3]);
    let jacobian = rotation.clone().matmul(stretch.clone());
    Blended { rotation, stretch, jacobian }
}

/// Blended Jacobians J_b \[N,3,3\] (docs/avatar.md §10 item 3): `face_jacobians` \[F,3,3\], `skin_faces` \[N,4\]
/// (bound face, then its 3 edge neighbours), `weights` \[N,4\] already normalised. Each face is decomposed once.
pub fn blend_jacobians(face_jacobians: Tensor<3>, skin_faces: Tensor<2, Int>, weights: Tensor<2>) -> Tensor<3> {
    blend_face_polar(&face_polar(face_jacobians), skin_faces, weights).jacobian
}

#[cfg(test)]
mod tests {
    use super::super::test_support::{from_matrices, random_rotation, reference_polar, rng, to_matrices};
    use super::super::test_support::{random_axis, with_singular_values};
    use super::*;
    use nalgebra::{Matrix3, Rotation3, Unit};
    use rand::Rng;

    fn index_rows(rows: &[[i32; 4]], device: &Device) -> Tensor<2, Int> {
        Tensor::from_data(TensorData::new(rows.concat(), [rows.len(), 4]), device)
    }

    fn weight_rows(rows: &[[f32; 4]], device: &Device) -> Tensor<2> {
        Tensor::from_data(TensorData::new(rows.concat(), [rows.len(), 4]), device)
    }

    /// A random Jacobian R·U with a rotation up to 2.5 rad and a moderate stretch.
    fn random_jacobian(rng: &mut rand_chacha::ChaCha8Rng) -> Matrix3<f64> {
        let s = [rng.random_range(0.6..1.6), rng.random_range(0.6..1.6), rng.random_range(0.6..1.6)];
        let stretch = with_singular_values(rng, s);
        let (_, u) = reference_polar(&stretch);
        random_rotation(rng, 2.5).into_inner() * u
    }

    /// Blending on the host in f64: nalgebra SVD polar, `scaled_axis`, `from_scaled_axis`.
    fn reference_blend(jac: &[Matrix3<f64>], faces: &[i32; 4], w: &[f32; 4]) -> Matrix3<f64> {
        let (mut r, mut u) = (nalgebra::Vector3::zeros(), Matrix3::zeros());
        for (&f, &wk) in faces.iter().zip(w) {
            let (rf, uf) = reference_polar(&jac[f as usize]);
            r += Rotation3::from_matrix_unchecked(rf).scaled_axis() * wk as f64;
            u += uf * wk as f64;
        }
        Rotation3::from_scaled_axis(r).into_inner() * u
    }

    #[test]
    fn weights_are_sigmoids_normalised_per_row() {
        let device = Device::flex();
        // The last row's sigmoids sum below the 1e-12 floor, so (as in torch) it is not scaled up to 1.
        let logits = [[0.0f32, 1.0, -2.0, 3.0], [-20.0, 5.0, -20.0, 0.0], [-30.0, -30.0, -30.0, -30.0]];
        let got = blend_weights(weight_rows(&logits, &device)).try_into_vec_as::<f32>().unwrap();
        for (row, l) in got.chunks(4).zip(logits) {
            let s: Vec<f64> = l.iter().map(|&x| 1.0 / (1.0 + (-x as f64).exp())).collect();
            let total = s.iter().sum::<f64>().max(1e-12);
            for (g, s) in row.iter().zip(&s) {
                assert!((*g as f64 - s / total).abs() < 1e-6 * (s / total), "{row:?}");
            }
        }
    }

    #[test]
    fn equal_weights_over_identical_faces_and_one_hot_weights_give_the_face() {
        let device = Device::flex();
        let mut rng = rng(31);
        let jac: Vec<_> = (0..4).map(|_| random_jacobian(&mut rng)).collect();
        let same = vec![jac[0]; 4];
        let blended = |mats: &[Matrix3<f64>], rows: &[[i32; 4]], w: &[[f32; 4]]| {
            let b = blend_jacobians(from_matrices(mats, &device), index_rows(rows, &device), weight_rows(w, &device));
            to_matrices(b)
        };
        let got = blended(&same, &[[0, 1, 2, 3]], &[[0.25; 4]]);
        assert!((got[0] - jac[0]).abs().max() < 1e-5, "{} vs {}", got[0], jac[0]);
        let got = blended(&jac, &[[2, 0, 1, 3], [1, 3, 3, 0]], &[[1.0, 0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]]);
        assert!((got[0] - jac[2]).abs().max() < 1e-5, "{} vs {}", got[0], jac[2]);
        assert!((got[1] - jac[1]).abs().max() < 1e-5, "{} vs {}", got[1], jac[1]);
    }

    #[test]
    fn halfway_blend_of_two_rotations_about_one_axis_rotates_by_the_mean_angle() {
        let device = Device::flex();
        let mut rng = rng(32);
        let axis = Unit::new_normalize(random_axis(&mut rng));
        let (a, b) = (0.4, 2.2);
        let u1 = reference_polar(&with_singular_values(&mut rng, [1.3, 1.0, 0.7])).1;
        let u2 = reference_polar(&with_singular_values(&mut rng, [1.1, 0.9, 0.8])).1;
        let rot = |t: f64| Rotation3::from_axis_angle(&axis, t).into_inner();
        let jac = [rot(a) * u1, rot(b) * u2];
        let b_ = blend_face_polar(
            &face_polar(from_matrices(&jac, &device)),
            index_rows(&[[0, 1, 1, 0]], &device),
            weight_rows(&[[0.25; 4]], &device),
        );
        let want_r = rot((a + b) / 2.0);
        assert!((to_matrices(b_.rotation)[0] - want_r).abs().max() < 1e-5);
        assert!((to_matrices(b_.stretch)[0] - (u1 + u2) / 2.0).abs().max() < 1e-5);
        assert!((to_matrices(b_.jacobian)[0] - want_r * (u1 + u2) / 2.0).abs().max() < 1e-5);
    }

    #[test]
    fn random_blends_match_the_host_reference_and_are_differentiable() {
        let ad = Device::flex().autodiff();
        let mut rng = rng(33);
        let jac: Vec<_> = (0..20).map(|_| random_jacobian(&mut rng)).collect();
        let rows: Vec<[i32; 4]> = (0..50).map(|_| [0; 4].map(|_| rng.random_range(0..20))).collect();
        let logits: Vec<[f32; 4]> = (0..50).map(|_| [0; 4].map(|_| rng.random_range(-2.0..2.0))).collect();
        let j = from_matrices(&jac, &ad).require_grad();
        let l = weight_rows(&logits, &ad).require_grad();
        let w = blend_weights(l.clone());
        let host_w: Vec<[f32; 4]> =
            w.clone().try_into_vec_as::<f32>().unwrap().chunks(4).map(|c| c.try_into().unwrap()).collect();
        let got = blend_jacobians(j.clone(), index_rows(&rows, &ad), w);
        for (k, g) in to_matrices(got.clone()).iter().enumerate() {
            let want = reference_blend(&jac, &rows[k], &host_w[k]);
            assert!((g - want).abs().max() < 2e-5, "{k}: {g} vs {want}");
        }
        let grads = got.sum().backward();
        for g in [
            j.grad(&grads).unwrap().try_into_vec_as::<f32>().unwrap(),
            l.grad(&grads).unwrap().try_into_vec_as::<f32>().unwrap(),
        ] {
            assert!(g.iter().all(|x| x.is_finite()) && g.iter().any(|&x| x != 0.0));
        }
    }

    /// Σ W ∘ J_b of the blend on `device`, its value and its gradients with respect to the Jacobians and the logits.
    fn blend_with_gradients(
        jac: &[Matrix3<f64>],
        rows: &[[i32; 4]],
        logits: &[[f32; 4]],
        w: &[Matrix3<f64>],
        device: &Device,
    ) -> (f32, Vec<Matrix3<f64>>, Vec<f32>) {
        let j = from_matrices(jac, device).require_grad();
        let l = weight_rows(logits, device).require_grad();
        let blended = blend_jacobians(j.clone(), index_rows(rows, device), blend_weights(l.clone()));
        let loss = (blended * from_matrices(w, device)).sum();
        let grads = loss.clone().backward();
        let gl = l.grad(&grads).unwrap().try_into_vec_as::<f32>().unwrap();
        (loss.into_scalar::<f32>(), to_matrices(j.grad(&grads).unwrap()), gl)
    }

    #[test]
    fn gradients_match_central_differences_of_the_host_reference() {
        let ad = Device::flex().autodiff();
        let mut rng = rng(34);
        let jac: Vec<_> = (0..5).map(|_| random_jacobian(&mut rng)).collect();
        let rows = [[0, 1, 2, 3], [4, 4, 0, 2], [3, 1, 1, 0]];
        let logits: Vec<[f32; 4]> = (0..3).map(|_| [0; 4].map(|_| rng.random_range(-2.0..2.0))).collect();
        let w: Vec<_> = (0..3).map(|_| Matrix3::from_fn(|_, _| rng.random_range(-1.0..1.0))).collect();
        let (_, gj, gl) = blend_with_gradients(&jac, &rows, &logits, &w, &ad);
        let weights = |l: &[f64; 4]| {
            let s = l.map(|x| 1.0 / (1.0 + (-x).exp()));
            let total: f64 = s.iter().sum();
            s.map(|x| (x / total) as f32)
        };
        // f64 host pipeline; the weights pass through f32 in reference_blend, so perturb logits coarsely.
        let f = |jac: &[Matrix3<f64>], logits: &[[f64; 4]]| -> f64 {
            (0..3).map(|k| reference_blend(jac, &rows[k], &weights(&logits[k])).component_mul(&w[k]).sum()).sum()
        };
        let l64: Vec<[f64; 4]> = logits.iter().map(|r| r.map(|x| x as f64)).collect();
        let h = 1e-6;
        for (face, g) in gj.iter().enumerate() {
            let want = Matrix3::from_fn(|a, b| {
                let mut plus = jac.clone();
                let mut minus = jac.clone();
                plus[face][(a, b)] += h;
                minus[face][(a, b)] -= h;
                (f(&plus, &l64) - f(&minus, &l64)) / (2.0 * h)
            });
            assert!((g - want).norm() < 2e-3 * (1.0 + want.norm()), "face {face}: {g} vs {want}");
        }
        let h = 1e-2;
        for (k, row) in l64.iter().enumerate() {
            for i in 0..4 {
                let (mut plus, mut minus) = (l64.clone(), l64.clone());
                plus[k][i] = row[i] + h;
                minus[k][i] = row[i] - h;
                let want = (f(&jac, &plus) - f(&jac, &minus)) / (2.0 * h);
                let got = gl[k * 4 + i] as f64;
                assert!((got - want).abs() < 1e-2 * (1.0 + want.abs()), "logit {k},{i}: {got} vs {want}");
            }
        }
    }

    #[test]
    fn wgpu_agrees_with_the_cpu_backend() {
        let Some(gpu) = crate::device::wgpu_for_tests() else { return };
        let mut rng = rng(35);
        let jac: Vec<_> = (0..6).map(|_| random_jacobian(&mut rng)).collect();
        let rows: Vec<[i32; 4]> = (0..8).map(|_| [0; 4].map(|_| rng.random_range(0..6))).collect();
        let logits: Vec<[f32; 4]> = (0..8).map(|_| [0; 4].map(|_| rng.random_range(-2.0..2.0))).collect();
        let w: Vec<_> = (0..8).map(|_| Matrix3::from_fn(|_, _| rng.random_range(-1.0..1.0))).collect();
        let cpu = blend_with_gradients(&jac, &rows, &logits, &w, &Device::flex().autodiff());
        let gpu = blend_with_gradients(&jac, &rows, &logits, &w, &gpu.autodiff());
        assert!((cpu.0 - gpu.0).abs() < 1e-4 * (1.0 + cpu.0.abs()), "loss {} vs {}", cpu.0, gpu.0);
        assert!(max_diff(&cpu.1, &gpu.1) < 1e-4, "Jacobian gradients differ");
        assert!(cpu.2.iter().zip(&gpu.2).all(|(a, b)| (a - b).abs() < 1e-4), "{:?} vs {:?}", cpu.2, gpu.2);
    }

    fn max_diff(a: &[Matrix3<f64>], b: &[Matrix3<f64>]) -> f64 {
        a.iter().zip(b).map(|(x, y)| (x - y).abs().max()).fold(0.0, f64::max)
    }

    /// Timing at FLAME scale (10 144 faces, 100 000 Gaussians), forward and backward on the CPU backend; printed,
    /// not asserted: `cargo test --release --lib avatar::jacobian::blend::tests::timing -- --ignored --nocapture`.
    #[test]
    #[ignore]
    fn timing_at_flame_scale() {
        let ad = Device::flex().autodiff();
        let mut rng = rng(36);
        let (faces, gaussians): (usize, usize) = (10_144, 100_000);
        let jac: Vec<_> = (0..faces).map(|_| random_jacobian(&mut rng)).collect();
        let rows: Vec<[i32; 4]> = (0..gaussians).map(|_| [0; 4].map(|_| rng.random_range(0..faces as i32))).collect();
        let logits: Vec<[f32; 4]> = (0..gaussians).map(|_| [0; 4].map(|_| rng.random_range(-2.0..2.0))).collect();
        let times: Vec<f64> = (0..3)
            .map(|_| {
                let start = std::time::Instant::now();
                let j = from_matrices(&jac, &ad).require_grad();
                let l = weight_rows(&logits, &ad).require_grad();
                let blended = blend_jacobians(j.clone(), index_rows(&rows, &ad), blend_weights(l.clone()));
                let grads = blended.sum().backward();
                let _ = (j.grad(&grads).unwrap().into_data(), l.grad(&grads).unwrap().into_data());
                start.elapsed().as_secs_f64()
            })
            .collect();
        eprintln!(
            "blend_jacobians F={faces} N={gaussians} forward+backward: median {:.3} s",
            crate::bench_util::median(times)
        );
    }
}
