//! The avatar: Gaussians with local parameters bound to the faces of a head model, plus the per-timestep head
//! parameters that the trainer fine-tunes (docs/avatar.md §3, §4.4).
//!
//! Parameters live in [`ParamGroup`]s (value + Adam moments), all `[rows, cols]` tensors so that one optimiser,
//! one densification routine and one checkpoint format serve every group: six Gaussian groups with one row per
//! Gaussian and six head groups with one row per timestep. [`Avatar::pose`] turns a set of group values (plain or
//! autodiff leaves) into renderer `Gaussians` for one timestep, going through the head model and the face frames
//! so that gradients reach both the Gaussians and the head parameters.

use burn::prelude::*;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::binding::{face_frames, world_pose};
use super::kind::AvatarKind;
use super::optim::ParamGroup;
use super::posed::Posed;
use super::surfhead::{canonical_vertices, LocalSurfels, SurfheadRig, INITIAL_BLEND_LOGITS};
use crate::head::{FlameParams, HeadModel, HeadParams};
use crate::splat::Gaussians;

/// Indices of the Gaussian groups.
pub mod group {
    /// Local means \[N,3\].
    pub const MEANS: usize = 0;
    /// Local rotations, w,x,y,z \[N,4\].
    pub const ROTATIONS: usize = 1;
    /// Local log scales \[N,3\].
    pub const LOG_SCALES: usize = 2;
    /// Logit opacities \[N,1\].
    pub const OPACITY: usize = 3;
    /// SH DC coefficients \[N,3\].
    pub const SH_DC: usize = 4;
    /// Higher SH coefficients, coefficient-major [N,(K−1)·3].
    pub const SH_REST: usize = 5;
    /// SurFhead with Jacobian blending only: blend-weight logits over the bound face and its neighbours \[N,4\].
    pub const BLEND_WEIGHTS: usize = 6;
}

/// Names of the Gaussian groups every avatar has, in index order (also their checkpoint names).
pub const GAUSSIAN_GROUPS: [&str; 6] = ["means", "rotations", "log_scales", "opacity", "sh_dc", "sh_rest"];

/// Name of the SurFhead blend-weight group.
pub const BLEND_WEIGHTS_GROUP: &str = "blend_weights";

/// Indices of the per-timestep head groups.
pub mod head_group {
    /// Expression coefficients [T, n_expr].
    pub const EXPR: usize = 0;
    /// Global rotation \[T,3\].
    pub const ROTATION: usize = 1;
    /// Neck pose \[T,3\].
    pub const NECK: usize = 2;
    /// Jaw pose \[T,3\].
    pub const JAW: usize = 3;
    /// Eye poses \[T,6\].
    pub const EYES: usize = 4;
    /// Translation \[T,3\].
    pub const TRANSLATION: usize = 5;
}

/// Names of the head groups, in index order (the `flame_param.npz` key names).
pub const HEAD_GROUPS: [&str; 6] = ["expr", "rotation", "neck_pose", "jaw_pose", "eyes_pose", "translation"];

/// Opacity of new Gaussians (GA: 0.1), as a logit.
pub fn initial_logit_opacity() -> f32 {
    (0.1f32 / 0.9).ln()
}

/// Number of SH coefficients per channel for `degree`.
pub fn sh_coeffs(degree: u32) -> usize {
    ((degree + 1) * (degree + 1)) as usize
}

/// Gaussians bound to a head model, with per-timestep head parameters.
#[derive(Debug, Clone)]
pub struct Avatar {
    /// The head model (template, blendshapes, skinning) on the training device.
    pub head: HeadModel,
    /// The Gaussian groups, indexed by [`group`].
    pub gaussians: Vec<ParamGroup>,
    /// Face index of each Gaussian.
    binding: Vec<u32>,
    binding_tensor: Tensor<1, Int>,
    /// Per-timestep head groups, indexed by [`head_group`].
    pub head_params: Vec<ParamGroup>,
    /// Identity coefficients shared by all timesteps [1, n_shape] (GA: from timestep 0, not optimised).
    pub shape: Tensor<2>,
    /// Static offsets shared by all timesteps [1, V, 3] (not optimised).
    pub static_offset: Tensor<3>,
    /// Maximum SH degree the coefficients hold.
    pub sh_degree: u32,
    faces_flat: Tensor<1, Int>,
    kind: AvatarKind,
    /// SurFhead's blend faces (`None` for GaussianAvatars).
    rig: Option<SurfheadRig>,
}

/// Why an avatar cannot be initialised.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AvatarError {
    /// The subject has no tracked timesteps.
    #[error("no timesteps to fit")]
    NoTimesteps,
    /// The tracked parameters do not fit the head model.
    #[error(transparent)]
    Head(#[from] crate::head::HeadError),
}

impl Avatar {
    /// A GaussianAvatars avatar, see [`Avatar::with_kind`].
    pub fn new(
        head: HeadModel,
        per_timestep: &[FlameParams],
        sh_degree: u32,
        rng: &mut ChaCha8Rng,
    ) -> Result<Self, AvatarError> {
        Self::with_kind(AvatarKind::GaussianAvatars, head, per_timestep, sh_degree, rng)
    }

    /// GA's initialisation: one primitive per face at its centroid with the face's scale and frame, opacity 0.1,
    /// SH DC uniform(0,1)/255, higher SH zero. `per_timestep[t]` are the tracked parameters of timestep t. SurFhead
    /// surfels start as disks in their face's plane (two log scales 0) and, with Jacobian blending, with the
    /// blend weights of [`INITIAL_BLEND_LOGITS`].
    pub fn with_kind(
        kind: AvatarKind,
        head: HeadModel,
        per_timestep: &[FlameParams],
        sh_degree: u32,
        rng: &mut ChaCha8Rng,
    ) -> Result<Self, AvatarError> {
        if per_timestep.is_empty() {
            return Err(AvatarError::NoTimesteps);
        }
        let device = head.device().clone();
        let faces = head.num_faces();
        let binding: Vec<u32> = (0..faces as u32).collect();
        let table = |data: Vec<f32>, cols: usize| {
            let rows = data.len() / cols.max(1);
            Tensor::<2>::from_data(TensorData::new(data, [rows, cols]), &device)
        };
        let dc: Vec<f32> = (0..faces * 3).map(|_| rng.random::<f32>() / 255.0).collect();
        let rest_cols = (sh_coeffs(sh_degree) - 1) * 3;
        let values = [
            Tensor::<2>::zeros([faces, 3], &device),
            table(kind.initial_quaternion().repeat(faces), 4),
            Tensor::<2>::zeros([faces, kind.scale_dims()], &device),
            Tensor::<2>::full([faces, 1], initial_logit_opacity(), &device),
            table(dc, 3),
            // Degree 0 has no higher bases; a one-column placeholder keeps every group two-dimensional and non-empty.
            Tensor::<2>::zeros([faces, rest_cols.max(1)], &device),
        ];
        let mut gaussians: Vec<ParamGroup> =
            GAUSSIAN_GROUPS.iter().zip(values).map(|(n, v)| ParamGroup::new(*n, v)).collect();
        if kind.blends() {
            gaussians.push(ParamGroup::new(BLEND_WEIGHTS_GROUP, table(INITIAL_BLEND_LOGITS.repeat(faces), 4)));
        }
        let rig = match kind {
            AvatarKind::Surfhead { jacobian_blend } => Some(SurfheadRig::new(&head, &binding, jacobian_blend)),
            AvatarKind::GaussianAvatars => None,
        };
        let all = head.params_from_flame(&per_timestep.iter().collect::<Vec<_>>())?;
        let first = head.params_from_flame(&[&per_timestep[0]])?;
        let head_values = [all.expr, all.rotation, all.neck_pose, all.jaw_pose, all.eyes_pose, all.translation];
        let head_params = HEAD_GROUPS.iter().zip(head_values).map(|(n, v)| ParamGroup::new(*n, v)).collect();
        let faces_flat = head.faces_tensor().reshape([faces * 3]);
        let binding_tensor = binding_to_tensor(&binding, &device);
        Ok(Self {
            head,
            gaussians,
            binding,
            binding_tensor,
            head_params,
            shape: first.shape,
            static_offset: first.static_offset,
            sh_degree,
            faces_flat,
            kind,
            rig,
        })
    }

    /// Which avatar this is.
    pub fn kind(&self) -> AvatarKind {
        self.kind
    }

    /// Number of Gaussians.
    pub fn len(&self) -> usize {
        self.binding.len()
    }

    /// Whether there are no Gaussians.
    pub fn is_empty(&self) -> bool {
        self.binding.is_empty()
    }

    /// Number of timesteps with head parameters.
    pub fn num_timesteps(&self) -> usize {
        self.head_params[head_group::ROTATION].rows()
    }

    /// Face index of each Gaussian.
    pub fn binding(&self) -> &[u32] {
        &self.binding
    }

    /// Replaces the binding (after densification or a checkpoint load).
    pub fn set_binding(&mut self, binding: Vec<u32>) {
        self.binding_tensor = binding_to_tensor(&binding, self.head.device());
        if let Some(rig) = self.rig.as_mut().filter(|r| r.blends()) {
            rig.set_binding(&binding, self.head.device());
        }
        self.binding = binding;
    }

    /// Current values of the Gaussian groups.
    pub fn gaussian_values(&self) -> Vec<Tensor<2>> {
        self.gaussians.iter().map(|g| g.value.clone()).collect()
    }

    /// Current values of the head groups.
    pub fn head_values(&self) -> Vec<Tensor<2>> {
        self.head_params.iter().map(|g| g.value.clone()).collect()
    }

    /// Head parameters of `timestep` from head-group values (plain or autodiff).
    pub fn head_params_at(&self, head: &[Tensor<2>], timestep: usize) -> HeadParams {
        let row = |i: usize| head[i].clone().slice(s![timestep..timestep + 1, ..]);
        HeadParams {
            shape: self.shape.clone(),
            expr: row(head_group::EXPR),
            rotation: row(head_group::ROTATION),
            neck_pose: row(head_group::NECK),
            jaw_pose: row(head_group::JAW),
            eyes_pose: row(head_group::EYES),
            translation: row(head_group::TRANSLATION),
            static_offset: self.static_offset.clone(),
        }
    }

    /// The avatar posed at `timestep` from group values (plain or autodiff leaves), and the face scale k_f \[F\]
    /// its world scales were made with (densification compares against it).
    pub fn pose(&self, gaussians: &[Tensor<2>], head: &[Tensor<2>], timestep: usize) -> (Posed, Tensor<1>) {
        self.pose_mapped(gaussians, head, timestep, &|v| v)
    }

    /// [`Avatar::pose`] with the head-model vertices moved by `map` first (the primitives follow their
    /// triangles), e.g. the adaptive spatial alignment's similarity.
    pub fn pose_mapped(
        &self,
        gaussians: &[Tensor<2>],
        head: &[Tensor<2>],
        timestep: usize,
        map: VertexMap,
    ) -> (Posed, Tensor<1>) {
        let params = self.head_params_at(head, timestep);
        let vertices = map(self.head.forward_single(&params));
        let n = self.len();
        let k = sh_coeffs(self.sh_degree);
        let dc: Tensor<3> = gaussians[group::SH_DC].clone().reshape([n, 1, 3]);
        let sh =
            if k > 1 { Tensor::cat(vec![dc, gaussians[group::SH_REST].clone().reshape([n, k - 1, 3])], 1) } else { dc };
        let logit_opacities = gaussians[group::OPACITY].clone().reshape([n]);
        if let Some(rig) = &self.rig {
            let local = LocalSurfels {
                means: gaussians[group::MEANS].clone(),
                quats: gaussians[group::ROTATIONS].clone(),
                log_scales: gaussians[group::LOG_SCALES].clone(),
                logit_opacities,
                sh,
                blend_logits: gaussians.get(group::BLEND_WEIGHTS).cloned(),
            };
            let canonical = canonical_vertices(&self.head, &params);
            let posed = rig.pose(local, canonical, vertices, self.faces_flat.clone(), self.binding_tensor.clone());
            return (Posed::Surfels(posed.surfels), posed.face_scale);
        }
        let frames = face_frames(vertices, self.faces_flat.clone());
        let pose = world_pose(
            &frames,
            self.binding_tensor.clone(),
            gaussians[group::MEANS].clone(),
            gaussians[group::ROTATIONS].clone(),
            gaussians[group::LOG_SCALES].clone(),
        );
        let g = Gaussians { means: pose.means, quats: pose.quats, log_scales: pose.log_scales, logit_opacities, sh };
        (Posed::Gaussians(g), frames.scale)
    }

    /// The avatar posed at `timestep` from the current values (no autodiff).
    pub fn pose_current(&self, timestep: usize) -> Posed {
        self.pose(&self.gaussian_values(), &self.head_values(), timestep).0
    }
}

/// A function of the posed head-model vertices \[V, 3\] (differentiable when its tensors are).
pub type VertexMap<'a> = &'a dyn Fn(Tensor<2>) -> Tensor<2>;

/// A binding as an Int tensor on `device`.
fn binding_to_tensor(binding: &[u32], device: &Device) -> Tensor<1, Int> {
    let data: Vec<i32> = binding.iter().map(|&f| f as i32).collect();
    Tensor::from_data(TensorData::new(data, [binding.len()]), device)
}
