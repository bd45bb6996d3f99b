//! Posing a SurFhead avatar (docs/avatar.md §10): surfels in the frames of the **canonical** mesh, carried to the
//! posed mesh by deformation-transfer Jacobians.
//!
//! The canonical mesh is the head model with the subject's identity and static offsets and every expression and
//! pose coefficient zero. For a surfel bound to face f, with canonical frame R_f, scale k_f and the Jacobian J that
//! maps the canonical triangle onto the posed one (J_f = E'_f·E_f⁻¹), the posed surfel has centre
//! μ = J·(k_f R_f μ_local) + T_f (T_f the posed centroid), rotation R_f ⊗ q_local, scales k_f·exp(s_local) and the
//! renderer applies J to its tangents (L = J·R·S) and J⁻ᵀ to its normal. With Jacobian blend skinning, J is the
//! blend J_b = R_b·U_b of the polar factors of the bound face and its three edge neighbours (rotations blended as
//! rotation vectors, stretches linearly, weights sigmoid then L1-normalised), the same J for centre and tangents.
//! Everything is tensor ops, so gradients reach the local parameters, the blend weights and the head parameters
//! (through the centroids, and without blending through J too; with blending the faces' polar factors are constants,
//! as in SurFhead).

use burn::prelude::*;

use super::binding::{face_frames, normalize, quaternion_product};
use super::jacobian::{
    blend_face_polar, blend_weights, deformation_gradients, edge_neighbours, face_polar, skin_faces,
};
use crate::head::{HeadModel, HeadParams};
use crate::splat::Surfels;
use crate::tensor_ops::select_rows;

/// Logit of the bound face's initial blend weight (sigmoid 0.5) and of each neighbour's (sigmoid 1/6): after L1
/// normalisation the bound face starts at 1/2 and each neighbour at 1/6.
pub const INITIAL_BLEND_LOGITS: [f32; 4] = [0.0, -1.609_438, -1.609_438, -1.609_438];

/// Local rotation that lays a surfel's disk in its face's plane: the face frame's axes are (edge, normal, in-plane),
/// and a disk spans its first two axes, so the local rotation turns y onto z (90° about x).
pub const INITIAL_QUATERNION: [f32; 4] = [std::f32::consts::FRAC_1_SQRT_2, std::f32::consts::FRAC_1_SQRT_2, 0.0, 0.0];

/// What a SurFhead avatar needs besides its parameter groups: the faces each surfel blends over.
#[derive(Debug, Clone)]
pub struct SurfheadRig {
    /// The three edge neighbours of every face.
    neighbours: Vec<[u32; 3]>,
    /// Per surfel: its face, then that face's neighbours \[N,4\]; `None` without Jacobian blending.
    skin_faces: Option<Tensor<2, Int>>,
}

/// One posed SurFhead avatar: the surfels and the canonical face scale of each face (densification's k_f).
pub struct PosedSurfels {
    /// The renderer's surfels, Jacobians included.
    pub surfels: Surfels,
    /// Canonical k_f per face \[F\] (no autodiff).
    pub face_scale: Tensor<1>,
}

/// The local parameters of one pose call (each \[N, ·\]).
pub struct LocalSurfels {
    /// Local means \[N,3\].
    pub means: Tensor<2>,
    /// Local rotations \[N,4\].
    pub quats: Tensor<2>,
    /// Local log scales \[N,2\].
    pub log_scales: Tensor<2>,
    /// Logit opacities \[N\].
    pub logit_opacities: Tensor<1>,
    /// SH coefficients \[N,K,3\].
    pub sh: Tensor<3>,
    /// Blend-weight logits \[N,4\] (with Jacobian blending).
    pub blend_logits: Option<Tensor<2>>,
}

impl SurfheadRig {
    /// The rig of `head` for surfels bound to `binding`, blending Jacobians when `jacobian_blend`.
    pub fn new(head: &HeadModel, binding: &[u32], jacobian_blend: bool) -> Self {
        let mut rig = Self { neighbours: edge_neighbours(head.faces()), skin_faces: None };
        if jacobian_blend {
            rig.set_binding(binding, head.device());
        }
        rig
    }

    /// Whether Jacobians are blended.
    pub fn blends(&self) -> bool {
        self.skin_faces.is_some()
    }

    /// Updates the per-surfel blend faces after the binding changed.
    pub fn set_binding(&mut self, binding: &[u32], device: &Device) {
        let rows: Vec<i32> = skin_faces(binding, &self.neighbours).into_iter().flatten().map(|f| f as i32).collect();
        self.skin_faces = Some(Tensor::from_data(TensorData::new(rows, [binding.len(), 4]), device));
    }

    /// Poses surfels bound to `binding` on the posed vertices \[V,3\] (`faces` flattened \[3F\]);
    /// `canonical` is the head model's canonical mesh \[V,3\].
    pub fn pose(
        &self,
        local: LocalSurfels,
        canonical: Tensor<2>,
        posed: Tensor<2>,
        faces: Tensor<1, Int>,
        binding: Tensor<1, Int>,
    ) -> PosedSurfels {
        let n = local.means.dims()[0];
        let frames = face_frames(canonical.clone(), faces.clone());
        let jacobians = self.surfel_jacobians(canonical, posed.clone(), faces.clone(), binding.clone(), &local);
        let rotation = select_rows(frames.rotation.clone(), binding.clone());
        let k = select_rows(frames.scale.clone(), binding.clone()).reshape([n, 1]);
        let face_quat = select_rows(frames.quaternion.clone(), binding.clone());
        let canonical_offset: Tensor<2> = rotation.matmul(local.means.reshape([n, 3, 1])).reshape([n, 3]) * k.clone();
        let deformed: Tensor<2> = jacobians.clone().matmul(canonical_offset.reshape([n, 3, 1])).reshape([n, 3]);
        let centre = select_rows(face_centroids(posed, faces), binding);
        let surfels = Surfels {
            means: deformed + centre,
            quats: quaternion_product(normalize(face_quat), normalize(local.quats)),
            log_scales: local.log_scales + k.log(),
            logit_opacities: local.logit_opacities,
            sh: local.sh,
            jacobians: Some(jacobians),
        };
        PosedSurfels { surfels, face_scale: frames.scale }
    }

    /// Each surfel's J \[N,3,3\]: its face's deformation gradient, or the blend over its face and neighbours.
    fn surfel_jacobians(
        &self,
        canonical: Tensor<2>,
        posed: Tensor<2>,
        faces: Tensor<1, Int>,
        binding: Tensor<1, Int>,
        local: &LocalSurfels,
    ) -> Tensor<3> {
        let per_face = deformation_gradients(canonical, posed, faces);
        match (&self.skin_faces, &local.blend_logits) {
            // As in SurFhead, the faces' polar factors are constants of the blend: the blend weights learn through
            // it, the head parameters through the centroids (and the whole graph stays cheap).
            (Some(skin), Some(logits)) => {
                let polar = face_polar(per_face.inner());
                blend_face_polar(&polar, skin.clone(), blend_weights(logits.clone())).jacobian
            }
            _ => select_rows(per_face, binding),
        }
    }
}

/// The canonical mesh \[V,3\]: `params`' identity and static offsets with zero expression, pose and translation.
pub fn canonical_vertices(head: &HeadModel, params: &HeadParams) -> Tensor<2> {
    let zero = |t: &Tensor<2>| t.zeros_like();
    let rest = HeadParams {
        shape: params.shape.clone(),
        expr: zero(&params.expr),
        rotation: zero(&params.rotation),
        neck_pose: zero(&params.neck_pose),
        jaw_pose: zero(&params.jaw_pose),
        eyes_pose: zero(&params.eyes_pose),
        translation: zero(&params.translation),
        static_offset: params.static_offset.clone(),
    };
    head.forward_single(&rest)
}

/// Centroids of the faces \[F,3\] of `vertices` \[V,3\], `faces` flattened \[3F\].
fn face_centroids(vertices: Tensor<2>, faces: Tensor<1, Int>) -> Tensor<2> {
    let f = faces.dims()[0] / 3;
    let corners: Tensor<3> = select_rows(vertices, faces).reshape([f, 3, 3]);
    corners.mean_dim(1).reshape([f, 3])
}
