//! Gaussians bound to mesh triangles (docs/avatar.md §3): per-face frames on the posed mesh and the local → world
//! transform of the bound Gaussians.
//!
//! For face (v0, v1, v2): a0 = n(v1 − v0), a1 = n(a0 × (v2 − v0)) (the normal), a2 = −n(a1 × a0), R_f = [a0|a1|a2],
//! k_f = (‖v1 − v0‖ + |a2·(v2 − v0)|)/2 and T_f the centroid, with n(x) = x/√max(x·x, 1e-20). A Gaussian bound to
//! face f has μ = k_f·R_f μ_local + T_f, q = n(q_f) ⊗ n(q_local) and scale k_f·exp(s_local). Everything is burn
//! tensor ops on the posed vertices, so gradients flow from the render back to the head-model parameters.

use burn::prelude::*;

use crate::tensor_ops::select_rows;

/// Floor of the squared length in the normalisation, as in GaussianAvatars.
const NORM_EPS2: f32 = 1e-20;

/// Per-face frames of a posed mesh, `F` faces.
#[derive(Debug, Clone)]
pub struct FaceFrames {
    /// Rotation matrices \[F,3,3\]; `rotation[f][i][j]` is component i of axis a_j.
    pub rotation: Tensor<3>,
    /// The same rotations as unit quaternions w,x,y,z \[F,4\].
    pub quaternion: Tensor<2>,
    /// Face scale k_f \[F\].
    pub scale: Tensor<1>,
    /// Centroids T_f \[F,3\].
    pub centroid: Tensor<2>,
}

/// A bound Gaussian's pose in world space, ready for the renderer's `Gaussians`.
#[derive(Debug, Clone)]
pub struct WorldPose {
    /// World means \[N,3\].
    pub means: Tensor<2>,
    /// World rotations, unit quaternions w,x,y,z \[N,4\].
    pub quats: Tensor<2>,
    /// World log scales \[N,3\].
    pub log_scales: Tensor<2>,
}

/// Frames of all faces. `vertices` \[V,3\]; `faces` holds the vertex indices of each face, flattened \[3F\].
pub fn face_frames(vertices: Tensor<2>, faces: Tensor<1, Int>) -> FaceFrames {
    let f = faces.dims()[0] / 3;
    let corners: Tensor<3> = select_rows(vertices, faces).reshape([f, 3, 3]);
    let v0 = corner(&corners, 0);
    let v1 = corner(&corners, 1);
    let v2 = corner(&corners, 2);
    let e1 = v1.clone() - v0.clone();
    let e2 = v2.clone() - v0.clone();
    let a0 = normalize(e1.clone());
    let a1 = normalize(cross(a0.clone(), e2.clone()));
    let a2 = normalize(cross(a1.clone(), a0.clone())).neg();
    let edge = length(e1);
    let height = dot(a2.clone(), e2).abs();
    let scale = (edge + height).mul_scalar(0.5).reshape([f]);
    let centroid = (v0 + v1 + v2).div_scalar(3.0);
    let rotation: Tensor<3> = Tensor::stack(vec![a0, a1, a2], 2);
    let quaternion = rotation_to_quaternion(rotation.clone());
    FaceFrames { rotation, quaternion, scale, centroid }
}

/// World pose of Gaussians bound to `binding` (face index per Gaussian, \[N\]) from their local values.
pub fn world_pose(
    frames: &FaceFrames,
    binding: Tensor<1, Int>,
    local_means: Tensor<2>,
    local_quats: Tensor<2>,
    local_log_scales: Tensor<2>,
) -> WorldPose {
    let n = local_means.dims()[0];
    let rot = select_rows(frames.rotation.clone(), binding.clone());
    let k = select_rows(frames.scale.clone(), binding.clone()).reshape([n, 1]);
    let centre = select_rows(frames.centroid.clone(), binding.clone());
    let face_quat = select_rows(frames.quaternion.clone(), binding);
    let rotated: Tensor<2> = rot.matmul(local_means.reshape([n, 3, 1])).reshape([n, 3]);
    let means = rotated * k.clone() + centre;
    let quats = quaternion_product(normalize(face_quat), normalize(local_quats));
    let log_scales = local_log_scales + k.log();
    WorldPose { means, quats, log_scales }
}

/// Corner `i` of every face, [F,3].
fn corner(corners: &Tensor<3>, i: usize) -> Tensor<2> {
    let f = corners.dims()[0];
    corners.clone().slice(s![.., i..i + 1, ..]).reshape([f, 3])
}

/// Column `i` of a row-vector table [N,C], as [N,1].
fn col(x: &Tensor<2>, i: usize) -> Tensor<2> {
    x.clone().slice(s![.., i..i + 1])
}

/// Row-wise dot product, [N,1].
fn dot(a: Tensor<2>, b: Tensor<2>) -> Tensor<2> {
    (a * b).sum_dim(1)
}

/// Row-wise length with the GA floor, [N,1].
fn length(x: Tensor<2>) -> Tensor<2> {
    dot(x.clone(), x).clamp_min(NORM_EPS2).sqrt()
}

/// Row-wise x/√max(x·x, 1e-20).
pub fn normalize(x: Tensor<2>) -> Tensor<2> {
    let len = length(x.clone());
    x / len
}

/// Row-wise cross product of \[N,3\] tables.
pub fn cross(a: Tensor<2>, b: Tensor<2>) -> Tensor<2> {
    let (ax, ay, az) = (col(&a, 0), col(&a, 1), col(&a, 2));
    let (bx, by, bz) = (col(&b, 0), col(&b, 1), col(&b, 2));
    Tensor::cat(
        vec![ay.clone() * bz.clone() - az.clone() * by.clone(), az * bx.clone() - ax.clone() * bz, ax * by - ay * bx],
        1,
    )
}

/// Hamilton product p ⊗ q of w,x,y,z quaternions, row-wise \[N,4\].
pub fn quaternion_product(p: Tensor<2>, q: Tensor<2>) -> Tensor<2> {
    let (pw, px, py, pz) = (col(&p, 0), col(&p, 1), col(&p, 2), col(&p, 3));
    let (qw, qx, qy, qz) = (col(&q, 0), col(&q, 1), col(&q, 2), col(&q, 3));
    let w = pw.clone() * qw.clone() - px.clone() * qx.clone() - py.clone() * qy.clone() - pz.clone() * qz.clone();
    let x = pw.clone() * qx.clone() + px.clone() * qw.clone() + py.clone() * qz.clone() - pz.clone() * qy.clone();
    let y = pw.clone() * qy.clone() - px.clone() * qz.clone() + py.clone() * qw.clone() + pz.clone() * qx.clone();
    let z = pw * qz + px * qy - py * qx + pz * qw;
    Tensor::cat(vec![w, x, y, z], 1)
}

/// Robust rotation matrix → unit quaternion (w,x,y,z) \[N,4\]: of Shepperd's four formulas, each row uses the one
/// with the largest pivot 1 ± r00 ± r11 ± r22, so no division by a small number happens. Differentiable.
pub fn rotation_to_quaternion(r: Tensor<3>) -> Tensor<2> {
    let n = r.dims()[0];
    let e = |i: usize, j: usize| r.clone().slice(s![.., i..i + 1, j..j + 1]).reshape([n, 1]);
    let (r00, r11, r22) = (e(0, 0), e(1, 1), e(2, 2));
    let (r01, r02, r10, r12, r20, r21) = (e(0, 1), e(0, 2), e(1, 0), e(1, 2), e(2, 0), e(2, 1));
    let pivots = [
        (r00.clone() + r11.clone() + r22.clone()).add_scalar(1.0),
        (r00.clone() - r11.clone() - r22.clone()).add_scalar(1.0),
        (r11.clone() - r00.clone() - r22.clone()).add_scalar(1.0),
        (r22 - r00 - r11).add_scalar(1.0),
    ];
    let unscaled = [
        [pivots[0].clone(), r21.clone() - r12.clone(), r02.clone() - r20.clone(), r10.clone() - r01.clone()],
        [r21.clone() - r12.clone(), pivots[1].clone(), r10.clone() + r01.clone(), r02.clone() + r20.clone()],
        [r02.clone() - r20.clone(), r10.clone() + r01.clone(), pivots[2].clone(), r21.clone() + r12.clone()],
        [r10 - r01, r02 + r20, r21 + r12, pivots[3].clone()],
    ];
    let candidates: Vec<Tensor<2>> = unscaled
        .into_iter()
        .zip(pivots.iter())
        .map(|(q, t)| Tensor::cat(q.to_vec(), 1) * t.clone().clamp_min(1e-12).sqrt().recip().mul_scalar(0.5))
        .collect();
    let stacked: Tensor<3> = Tensor::stack(candidates, 1); // [N, 4 cases, 4 components]
    let pivot_table = Tensor::cat(pivots.to_vec(), 1); // [N, 4]
    let best = pivot_table.argmax(1).reshape([n, 1, 1]).repeat_dim(2, 4);
    stacked.gather(1, best).reshape([n, 4])
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::{Mat3, Quat, Vec3};

    fn tensor2(rows: &[[f32; 3]], device: &Device) -> Tensor<2> {
        let flat: Vec<f32> = rows.iter().flatten().copied().collect();
        Tensor::from_data(TensorData::new(flat, [rows.len(), 3]), device)
    }

    fn rows<const C: usize>(t: Tensor<2>) -> Vec<[f32; C]> {
        let v = t.try_into_vec_as::<f32>().unwrap();
        v.chunks(C).map(|c| c.try_into().unwrap()).collect()
    }

    #[test]
    fn frame_of_a_right_triangle_in_the_xy_plane() {
        let device = Device::flex();
        let verts = tensor2(&[[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 1.0, 0.0]], &device);
        let faces = Tensor::<1, Int>::from_ints([0, 1, 2], &device);
        let fr = face_frames(verts, faces);
        let r = fr.rotation.try_into_vec_as::<f32>().unwrap();
        // a0 = x, a1 = x × y = z, a2 = −(z × x) = −y; k = (2 + 1)/2.
        let expect = [1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 1.0, 0.0];
        for (g, e) in r.iter().zip(expect) {
            assert!((g - e).abs() < 1e-6, "{r:?}");
        }
        assert!((fr.scale.into_scalar::<f32>() - 1.5).abs() < 1e-6);
        let c = rows::<3>(fr.centroid)[0];
        assert!((Vec3::from(c) - Vec3::new(2.0 / 3.0, 1.0 / 3.0, 0.0)).length() < 1e-6);
    }

    #[test]
    fn quaternions_match_glam_for_all_pivot_cases() {
        let device = Device::flex();
        let quats = [
            Quat::from_rotation_y(0.3),
            Quat::from_axis_angle(Vec3::X, 3.0),
            Quat::from_axis_angle(Vec3::Y, 3.1),
            Quat::from_axis_angle(Vec3::new(0.2, 0.3, 1.0).normalize(), 2.9),
        ];
        let mut flat = Vec::new();
        for q in quats {
            // Our [i][j] layout is row-major component i of column j, i.e. the matrix itself.
            let m = Mat3::from_quat(q).transpose().to_cols_array();
            flat.extend_from_slice(&m);
        }
        let r = Tensor::<3>::from_data(TensorData::new(flat, [4, 3, 3]), &device);
        let got = rows::<4>(rotation_to_quaternion(r));
        for (q, g) in quats.iter().zip(got) {
            let g = Quat::from_xyzw(g[1], g[2], g[3], g[0]);
            assert!(q.dot(g).abs() > 1.0 - 1e-5, "{q:?} vs {g:?}");
        }
    }
}
