//! SurFhead's deformation-transfer Jacobians (docs/avatar.md §10 item 2): the per-triangle linear map J_f that
//! carries the canonical triangle onto the posed one.
//!
//! Each face gets the frame E = \[v1 − v0 | v2 − v0 | n/√‖n‖\] (columns), n = (v1 − v0) × (v2 − v0); J_f = E'_f·E_f⁻¹
//! with E from the canonical mesh and E' from the posed one, so J_f maps both canonical edges onto the posed edges
//! and the canonical unit normal onto the posed unit normal times √(‖n'‖/‖n‖) (the third column scales with the
//! square root of the area, after Sumner and Popović's deformation transfer). det E = ‖n‖^{3/2} > 0 always, so
//! det J_f = (‖n'‖/‖n‖)^{3/2} is positive for every non-degenerate posed triangle, flipped or not.
//!
//! ‖n‖ uses binding.rs's floor √max(n·n, 1e-20); with it det E ≥ 1e-15 and E⁻¹ = adj E/‖n‖^{3/2} stays finite, so a
//! degenerate canonical triangle (collinear or coincident corners) gives a finite J (zero when n = 0), never NaN.

use burn::prelude::*;

use super::matrix3::{adjugate3, dot, from_columns};
use crate::avatar::binding::cross;
use crate::tensor_ops::select_rows;

/// Floor of n·n before the square root, as in binding.rs.
const NORM_EPS2: f32 = 1e-20;

/// One face frame: E \[F,3,3\] (columns v1 − v0, v2 − v0, n/√‖n‖) and ‖n‖ \[F,1,1\] (floored).
struct EdgeFrame {
    matrix: Tensor<3>,
    normal_length: Tensor<3>,
}

/// The frame of every face; `vertices` \[V,3\], `faces` flattened \[3F\].
fn edge_frame(vertices: Tensor<2>, faces: Tensor<1, Int>) -> EdgeFrame {
    let f = faces.dims()[0] / 3;
    let corners: Tensor<3> = select_rows(vertices, faces).reshape([f, 3, 3]);
    let corner = |i: usize| corners.clone().slice(s![.., i..i + 1, ..]).reshape([f, 3]);
    let v0 = corner(0);
    let e1 = corner(1) - v0.clone();
    let e2 = corner(2) - v0;
    let n = cross(e1.clone(), e2.clone());
    let length = dot(n.clone(), n.clone()).clamp_min(NORM_EPS2).sqrt(); // [F,1]
    let third = n / length.clone().sqrt();
    EdgeFrame { matrix: from_columns([e1, e2, third]), normal_length: length.reshape([f, 1, 1]) }
}

/// The frames E \[F,3,3\] of all faces (columns v1 − v0, v2 − v0, n/√‖n‖). `vertices` \[V,3\], `faces` \[3F\].
pub fn edge_frames(vertices: Tensor<2>, faces: Tensor<1, Int>) -> Tensor<3> {
    edge_frame(vertices, faces).matrix
}

/// The inverse frames E⁻¹ \[F,3,3\] of all faces, adj E/‖n‖^{3/2} (det E = ‖n‖^{3/2} analytically, with the floored
/// ‖n‖, so no division by zero). Compute it once for the canonical mesh when that does not change.
pub fn edge_frame_inverses(vertices: Tensor<2>, faces: Tensor<1, Int>) -> Tensor<3> {
    let frame = edge_frame(vertices, faces);
    let det = frame.normal_length.clone() * frame.normal_length.sqrt();
    adjugate3(frame.matrix) / det
}

/// Deformation-transfer Jacobians J_f = E'_f·E_f⁻¹ \[F,3,3\] (docs/avatar.md §10 item 2).
///
/// `canonical` and `posed` are the vertices \[V,3\] of the same mesh, `faces` its vertex indices flattened \[3F\].
/// E comes from `canonical`, E' from `posed` (see [`edge_frames`]). Differentiable in both vertex sets; degenerate
/// triangles give finite values (see the module notes).
pub fn deformation_gradients(canonical: Tensor<2>, posed: Tensor<2>, faces: Tensor<1, Int>) -> Tensor<3> {
    let rest_inverse = edge_frame_inverses(canonical, faces.clone());
    edge_frames(posed, faces).matmul(rest_inverse)
}

#[cfg(test)]
mod tests {
    use super::super::test_support::{from_matrices, from_vectors, random_matrix, random_rotation, rng};
    use super::super::test_support::{to_matrices, to_vectors};
    use super::*;
    use nalgebra::{Matrix3, Vector3};
    use rand::Rng;

    /// A random mesh: `f` separate triangles with corners uniform in \[-1, 1\]³, and its flattened faces.
    fn random_triangles(rng: &mut rand_chacha::ChaCha8Rng, f: usize) -> (Vec<Vector3<f64>>, Vec<i32>) {
        let verts = (0..3 * f).map(|_| Vector3::from_fn(|_, _| rng.random_range(-1.0..1.0))).collect();
        (verts, (0..3 * f as i32).collect())
    }

    fn faces_tensor(faces: &[i32], device: &Device) -> Tensor<1, Int> {
        Tensor::from_data(TensorData::new(faces.to_vec(), [faces.len()]), device)
    }

    /// (e1, e2, n) of corners a, b, c in f64.
    fn edges(a: Vector3<f64>, b: Vector3<f64>, c: Vector3<f64>) -> (Vector3<f64>, Vector3<f64>, Vector3<f64>) {
        let (e1, e2) = (b - a, c - a);
        (e1, e2, e1.cross(&e2))
    }

    #[test]
    fn jacobian_maps_edges_to_edges_and_normal_to_scaled_normal_under_an_affine_map() {
        let device = Device::flex();
        let mut rng = rng(7);
        let (canonical, faces) = random_triangles(&mut rng, 200);
        let a = random_matrix(&mut rng) + Matrix3::identity();
        let b = Vector3::new(0.3, -0.2, 0.5);
        let posed: Vec<_> = canonical.iter().map(|v| a * v + b).collect();
        let j = to_matrices(deformation_gradients(
            from_vectors(&canonical, &device),
            from_vectors(&posed, &device),
            faces_tensor(&faces, &device),
        ));
        for (k, jf) in j.iter().enumerate() {
            let (e1, e2, n) = edges(canonical[3 * k], canonical[3 * k + 1], canonical[3 * k + 2]);
            let (p1, p2, pn) = edges(posed[3 * k], posed[3 * k + 1], posed[3 * k + 2]);
            let tol = 2e-4 * (1.0 + jf.abs().max());
            assert!((jf * e1 - p1).norm() < tol, "face {k}: edge 1");
            assert!((jf * e2 - p2).norm() < tol, "face {k}: edge 2");
            let want = pn.normalize() * (pn.norm() / n.norm()).sqrt();
            assert!((jf * n.normalize() - want).norm() < tol, "face {k}: normal {} vs {want}", jf * n.normalize());
            // The same J from nalgebra's inverse of the f64 frames.
            let frame = |e1: Vector3<f64>, e2, n: Vector3<f64>| Matrix3::from_columns(&[e1, e2, n / n.norm().sqrt()]);
            let want_j = frame(p1, p2, pn) * frame(e1, e2, n).try_inverse().unwrap();
            assert!((jf - want_j).abs().max() < tol, "face {k}: {jf} vs {want_j}");
        }
    }

    #[test]
    fn rigid_motion_gives_its_rotation_and_rest_gives_identity() {
        let device = Device::flex();
        let mut rng = rng(8);
        let (canonical, faces) = random_triangles(&mut rng, 100);
        let rot = random_rotation(&mut rng, 3.0).into_inner();
        let posed: Vec<_> = canonical.iter().map(|v| rot * v + Vector3::new(1.0, 2.0, -3.0)).collect();
        let (c, p, f) =
            (from_vectors(&canonical, &device), from_vectors(&posed, &device), faces_tensor(&faces, &device));
        for (k, jf) in to_matrices(deformation_gradients(c.clone(), p, f.clone())).iter().enumerate() {
            assert!((jf - rot).abs().max() < 1e-4 * (1.0 + jf.abs().max()), "face {k}: {jf} vs {rot}");
        }
        for (k, jf) in to_matrices(deformation_gradients(c.clone(), c, f)).iter().enumerate() {
            assert!((jf - Matrix3::identity()).abs().max() < 1e-4 * (1.0 + jf.abs().max()), "face {k}: {jf}");
        }
    }

    /// J of triangle (a, b, c) → (p, q, r) in f64, by nalgebra's inverse.
    fn reference_jacobian(rest: [Vector3<f64>; 3], posed: [Vector3<f64>; 3]) -> Matrix3<f64> {
        let frame = |t: [Vector3<f64>; 3]| {
            let (e1, e2, n) = edges(t[0], t[1], t[2]);
            Matrix3::from_columns(&[e1, e2, n / n.norm().sqrt()])
        };
        frame(posed) * frame(rest).try_inverse().unwrap()
    }

    #[test]
    fn gradient_matches_central_differences_of_the_f64_reference() {
        let ad = Device::flex().autodiff();
        let mut rng = rng(9);
        // Two triangles sharing the edge (1, 2).
        let canonical: Vec<Vector3<f64>> =
            (0..4).map(|_| Vector3::from_fn(|_, _| rng.random_range(-1.0..1.0))).collect();
        let posed: Vec<Vector3<f64>> =
            canonical.iter().map(|v| v + Vector3::from_fn(|_, _| rng.random_range(-0.3..0.3))).collect();
        let faces = [0, 1, 2, 2, 1, 3];
        let w: Vec<Matrix3<f64>> = (0..2).map(|_| random_matrix(&mut rng)).collect();
        let f = |c: &[Vector3<f64>], p: &[Vector3<f64>]| -> f64 {
            (0..2)
                .map(|k| {
                    let t = |v: &[Vector3<f64>]| [v[faces[3 * k]], v[faces[3 * k + 1]], v[faces[3 * k + 2]]];
                    reference_jacobian(t(c), t(p)).component_mul(&w[k]).sum()
                })
                .sum()
        };
        let c = from_vectors(&canonical, &ad).require_grad();
        let p = from_vectors(&posed, &ad).require_grad();
        let faces_t = faces_tensor(&faces.map(|i| i as i32), &ad);
        let loss = (deformation_gradients(c.clone(), p.clone(), faces_t) * from_matrices(&w, &ad)).sum();
        let grads = loss.backward();
        let (gc, gp) = (to_vectors(c.grad(&grads).unwrap()), to_vectors(p.grad(&grads).unwrap()));
        let h = 1e-6;
        for v in 0..4 {
            for i in 0..3 {
                let bump = |vs: &[Vector3<f64>], s: f64| {
                    let mut vs = vs.to_vec();
                    vs[v][i] += s * h;
                    vs
                };
                let fd_c = (f(&bump(&canonical, 1.0), &posed) - f(&bump(&canonical, -1.0), &posed)) / (2.0 * h);
                let fd_p = (f(&canonical, &bump(&posed, 1.0)) - f(&canonical, &bump(&posed, -1.0))) / (2.0 * h);
                assert!(
                    (gc[v][i] - fd_c).abs() < 1e-3 * (1.0 + fd_c.abs()),
                    "canonical {v},{i}: {} vs {fd_c}",
                    gc[v][i]
                );
                assert!((gp[v][i] - fd_p).abs() < 1e-3 * (1.0 + fd_p.abs()), "posed {v},{i}: {} vs {fd_p}", gp[v][i]);
            }
        }
    }

    #[test]
    fn degenerate_triangles_give_finite_values_and_gradients() {
        let ad = Device::flex().autodiff();
        let verts: Vec<Vector3<f64>> = [
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [2.0, 0.0, 0.0], // collinear
            [0.5, 0.5, 0.5],
            [0.5, 0.5, 0.5],
            [0.5, 0.5, 0.5], // coincident
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0], // regular
        ]
        .iter()
        .map(|v| Vector3::from(*v))
        .collect();
        let faces: Vec<i32> = (0..9).collect();
        let canonical = from_vectors(&verts, &ad).require_grad();
        let posed = (from_vectors(&verts, &ad) * 1.5).require_grad();
        let j = deformation_gradients(canonical.clone(), posed.clone(), faces_tensor(&faces, &ad));
        let grads = j.clone().sum().backward();
        let values = j.try_into_vec_as::<f32>().unwrap();
        assert!(values.iter().all(|x| x.is_finite()), "{values:?}");
        assert!(values[9..18].iter().all(|&x| x == 0.0), "n = 0 gives J = 0: {:?}", &values[9..18]);
        for g in [canonical.grad(&grads).unwrap(), posed.grad(&grads).unwrap()] {
            assert!(g.try_into_vec_as::<f32>().unwrap().iter().all(|x| x.is_finite()));
        }
    }
}
