//! One frame of head motion — the per-timestep FLAME parameters without the identity — and posing an avatar with
//! it.
//!
//! An avatar keeps its identity (`shape`, `static_offset`) apart from its per-timestep groups (expression, rotation,
//! neck, jaw, eyes, translation). A [`MotionFrame`] is one row of those groups on the host, so any source of motion
//! (a dataset, a stacked `flame_param.npz`, another avatar) can drive any avatar whose head model has the same
//! expression size: [`pose_avatar`] feeds the row through the avatar's head model and face frames exactly as
//! [`Avatar::pose`] does for the avatar's own timesteps.

use burn::prelude::*;

use crate::avatar::model::{head_group, Avatar};
use crate::avatar::Posed;
use crate::head::FlameParams;

/// The per-timestep head parameters of one frame (docs/avatar.md §5.4 names; axis-angle rotations).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MotionFrame {
    /// Expression coefficients.
    pub expr: Vec<f32>,
    /// Global (root) rotation.
    pub rotation: [f32; 3],
    /// Neck rotation.
    pub neck_pose: [f32; 3],
    /// Jaw rotation.
    pub jaw_pose: [f32; 3],
    /// Left then right eye rotation.
    pub eyes_pose: [f32; 6],
    /// Translation added after skinning (metres).
    pub translation: [f32; 3],
}

impl MotionFrame {
    /// The motion part of a parameter file.
    pub fn from_flame(p: &FlameParams) -> Self {
        Self {
            expr: p.expr.clone(),
            rotation: p.rotation,
            neck_pose: p.neck_pose,
            jaw_pose: p.jaw_pose,
            eyes_pose: p.eyes_pose,
            translation: p.translation,
        }
    }

    /// The six `[1, ·]` head-group rows in [`crate::avatar::model::HEAD_GROUPS`] order, on `device`.
    pub fn rows(&self, device: &Device) -> Vec<Tensor<2>> {
        let row = |v: &[f32]| Tensor::<2>::from_data(TensorData::new(v.to_vec(), [1, v.len()]), device);
        vec![
            row(&self.expr),
            row(&self.rotation),
            row(&self.neck_pose),
            row(&self.jaw_pose),
            row(&self.eyes_pose),
            row(&self.translation),
        ]
    }

    /// Whether every value is finite.
    pub fn is_finite(&self) -> bool {
        self.expr
            .iter()
            .chain(&self.rotation)
            .chain(&self.neck_pose)
            .chain(&self.jaw_pose)
            .chain(&self.eyes_pose)
            .chain(&self.translation)
            .all(|v| v.is_finite())
    }
}

/// Every timestep of an avatar's own head parameters, in timestep order.
pub fn avatar_frames(avatar: &Avatar) -> Vec<MotionFrame> {
    let host = |g: usize| {
        let group = &avatar.head_params[g];
        let cols = group.cols();
        (group.value.clone().try_into_vec_as::<f32>().expect("f32 head parameters"), cols)
    };
    let (expr, e) = host(head_group::EXPR);
    let tables = [head_group::ROTATION, head_group::NECK, head_group::JAW, head_group::TRANSLATION].map(host);
    let (eyes, _) = host(head_group::EYES);
    let three = |table: &(Vec<f32>, usize), t: usize| -> [f32; 3] { table.0[3 * t..3 * t + 3].try_into().unwrap() };
    (0..avatar.num_timesteps())
        .map(|t| MotionFrame {
            expr: expr[t * e..(t + 1) * e].to_vec(),
            rotation: three(&tables[0], t),
            neck_pose: three(&tables[1], t),
            jaw_pose: three(&tables[2], t),
            eyes_pose: eyes[6 * t..6 * t + 6].try_into().unwrap(),
            translation: three(&tables[3], t),
        })
        .collect()
}

/// `avatar` (its identity and primitives) posed by `frame`.
pub fn pose_avatar(avatar: &Avatar, frame: &MotionFrame) -> Posed {
    let rows = frame.rows(avatar.head.device());
    avatar.pose(&avatar.gaussian_values(), &rows, 0).0
}

/// The head-model vertices \[V, 3\] of `avatar` posed by `frame`.
pub fn posed_vertices(avatar: &Avatar, frame: &MotionFrame) -> Tensor<2> {
    let rows = frame.rows(avatar.head.device());
    avatar.head.forward_single(&avatar.head_params_at(&rows, 0))
}
