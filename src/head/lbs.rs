//! Linear blend skinning of a FLAME-layout model in burn tensors (docs/avatar.md §1.2).
//!
//! Everything here is plain tensor arithmetic on the run-time-dispatched `Tensor<D>`, so the same code runs on every
//! backend and inside an autodiff graph: gradients reach the shaped vertices, the axis-angle pose and (through the
//! joint regressor) the shape and expression coefficients. The kinematic tree is FLAME's fixed five-joint chain
//! root → neck → {jaw, left eye, right eye}.

use burn::prelude::*;

/// Number of joints: root, neck, jaw, left eye, right eye.
pub const NUM_JOINTS: usize = 5;
/// Parent of each joint (−1 for the root), FLAME's `kintree_table` row 0.
pub const PARENTS: [i32; NUM_JOINTS] = [-1, 0, 1, 1, 1];
/// Pose-corrective features: (R_k − I) of the four non-root joints, 9 values each.
pub const POSE_FEATURES: usize = 9 * (NUM_JOINTS - 1);

/// Rotation matrices from axis-angle vectors: θ \[N,3\] → R \[N,3,3\], `R = I + sin a·K + (1 − cos a)·K²` with
/// `a = ‖θ + 1e-8‖`, `K = [θ/a]×` (the smplx/FLAME formulation, finite and differentiable at θ = 0).
pub fn rodrigues(theta: Tensor<2>) -> Tensor<3> {
    let [n, _] = theta.dims();
    let device = theta.device();
    let angle = (theta.clone() + 1e-8).square().sum_dim(1).sqrt(); // [N,1]
    let axis = theta / angle.clone();
    let ux = axis.clone().slice(s![.., 0..1]);
    let uy = axis.clone().slice(s![.., 1..2]);
    let uz = axis.slice(s![.., 2..3]);
    let zero = ux.zeros_like();
    let k = Tensor::cat(
        vec![zero.clone(), uz.clone().neg(), uy.clone(), uz, zero.clone(), ux.clone().neg(), uy.neg(), ux, zero],
        1,
    )
    .reshape([n, 3, 3]);
    let sin = angle.clone().sin().reshape([n, 1, 1]);
    let one_minus_cos = (angle.cos().neg() + 1.0).reshape([n, 1, 1]);
    let eye = Tensor::<2>::eye(3, &device).reshape([1, 3, 3]);
    eye + k.clone() * sin + k.clone().matmul(k) * one_minus_cos
}

/// The model arrays LBS needs, as device tensors.
#[derive(Debug, Clone)]
pub struct SkinningArrays {
    /// Pose-corrective blendshapes [36, V·3].
    pub posedirs: Tensor<2>,
    /// Joint regressor [5, V].
    pub j_regressor: Tensor<2>,
    /// Skinning weights [V, 5].
    pub weights: Tensor<2>,
}

/// What [`lbs`] returns.
#[derive(Debug, Clone)]
pub struct Skinned {
    /// Posed vertices \[B,V,3\] (before translation).
    pub vertices: Tensor<3>,
    /// Posed joint positions \[B,5,3\] (before translation).
    pub joints: Tensor<3>,
    /// Rest-pose joint positions \[B,5,3\] (regressed from the shaped vertices).
    pub rest_joints: Tensor<3>,
    /// Per-joint world rotations \[B,5,3,3\] (the chained G_k rotation part).
    pub joint_rotations: Tensor<4>,
}

/// Linear blend skinning: shaped vertices \[B,V,3\] and the full axis-angle pose \[B,15\] (root, neck, jaw, eye L,
/// eye R) → posed vertices, following docs/avatar.md §1.2 exactly.
pub fn lbs(v_shaped: Tensor<3>, full_pose: Tensor<2>, arrays: &SkinningArrays) -> Skinned {
    let [b, v, _] = v_shaped.dims();
    let device = v_shaped.device();
    let rest_joints = arrays.j_regressor.clone().unsqueeze::<3>().matmul(v_shaped.clone()); // [B,5,3]
    let rot = rodrigues(full_pose.reshape([b * NUM_JOINTS, 3])).reshape([b, NUM_JOINTS, 3, 3]);

    let eye = Tensor::<2>::eye(3, &device).reshape([1, 1, 3, 3]);
    let pose_feature = (rot.clone().slice(s![.., 1..NUM_JOINTS]) - eye).reshape([b, POSE_FEATURES]);
    let v_posed = v_shaped + pose_feature.matmul(arrays.posedirs.clone()).reshape([b, v, 3]);

    let (g_rot, g_trans) = chain_transforms(rot, rest_joints.clone());
    // A_k = G_k − [0 | G_k·J_k]: remove the rest-pose joint position.
    let rest_col = rest_joints.clone().reshape([b, NUM_JOINTS, 3, 1]);
    let a_trans = g_trans.clone() - g_rot.clone().matmul(rest_col).reshape([b, NUM_JOINTS, 3]);
    let a = Tensor::cat(vec![g_rot.clone(), a_trans.reshape([b, NUM_JOINTS, 3, 1])], 3).reshape([b, NUM_JOINTS, 12]);

    let blended = arrays.weights.clone().unsqueeze::<3>().matmul(a).reshape([b, v, 3, 4]); // [B,V,3,4]
    let blended_rot = blended.clone().slice(s![.., .., .., 0..3]);
    let blended_trans = blended.slice(s![.., .., .., 3..4]).reshape([b, v, 3]);
    let rotated = (blended_rot * v_posed.reshape([b, v, 1, 3])).sum_dim(3).reshape([b, v, 3]);
    Skinned { vertices: rotated + blended_trans, joints: g_trans, rest_joints, joint_rotations: g_rot }
}

/// The world transforms of the kinematic chain: `G_0 = [R_0 | J_0]`, `G_k = G_parent · [R_k | J_k − J_parent]`.
/// Returns the rotation parts [B,5,3,3] and translation parts [B,5,3] (the posed joint positions).
fn chain_transforms(rot: Tensor<4>, joints: Tensor<3>) -> (Tensor<4>, Tensor<3>) {
    let [b, _, _, _] = rot.dims();
    let joint = |k: usize| joints.clone().slice(s![.., k..k + 1, ..]).reshape([b, 3]);
    let local_rot = |k: usize| rot.clone().slice(s![.., k..k + 1, .., ..]).reshape([b, 3, 3]);
    let mut g_rot: Vec<Tensor<3>> = Vec::with_capacity(NUM_JOINTS);
    let mut g_trans: Vec<Tensor<2>> = Vec::with_capacity(NUM_JOINTS);
    for k in 0..NUM_JOINTS {
        let parent = PARENTS[k];
        if parent < 0 {
            g_rot.push(local_rot(k));
            g_trans.push(joint(k));
            continue;
        }
        let p = parent as usize;
        let offset = (joint(k) - joint(p)).reshape([b, 3, 1]);
        let r = g_rot[p].clone().matmul(local_rot(k));
        let t = g_rot[p].clone().matmul(offset).reshape([b, 3]) + g_trans[p].clone();
        g_rot.push(r);
        g_trans.push(t);
    }
    (Tensor::stack(g_rot, 1), Tensor::stack(g_trans, 1))
}
