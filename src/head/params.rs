//! Head-model parameters: device tensors ([`HeadParams`]) and host values ([`FlameParams`]).
//!
//! The names and meanings are those of VHAP/GaussianAvatars `flame_param/*.npz` files (docs/avatar.md §5.4), so a
//! tracked parameter file maps onto the model one to one. `FlameParams` is what the dataset reader returns per
//! timestep; `HeadParams` batches one or more of them on a device, where the trainer marks them `require_grad`.

use burn::prelude::*;

use super::HeadError;

/// Parameters of one or more head poses, as tensors. Every field has a leading batch dimension that is either the
/// batch size B or 1 (broadcast over the batch; typical for `shape` and `static_offset`).
#[derive(Debug, Clone)]
pub struct HeadParams {
    /// Identity coefficients [B|1, n_shape].
    pub shape: Tensor<2>,
    /// Expression coefficients [B|1, n_expr].
    pub expr: Tensor<2>,
    /// Global (root) axis-angle rotation [B|1, 3].
    pub rotation: Tensor<2>,
    /// Neck axis-angle [B|1, 3].
    pub neck_pose: Tensor<2>,
    /// Jaw axis-angle [B|1, 3].
    pub jaw_pose: Tensor<2>,
    /// Left then right eye axis-angle [B|1, 6].
    pub eyes_pose: Tensor<2>,
    /// Translation added after skinning [B|1, 3].
    pub translation: Tensor<2>,
    /// Per-vertex offsets added to the shaped template [B|1, V, 3].
    pub static_offset: Tensor<3>,
}

impl HeadParams {
    /// All-zero parameters for `batch` poses of a model with the given sizes.
    pub fn zeros(batch: usize, n_shape: usize, n_expr: usize, num_vertices: usize, device: &Device) -> Self {
        let z = |n: usize| Tensor::<2>::zeros([batch, n], device);
        Self {
            shape: z(n_shape),
            expr: z(n_expr),
            rotation: z(3),
            neck_pose: z(3),
            jaw_pose: z(3),
            eyes_pose: z(6),
            translation: z(3),
            static_offset: Tensor::zeros([batch, num_vertices, 3], device),
        }
    }

    /// Batches host parameter sets (one row each) for a model with `n_shape`, `n_expr` and `num_vertices`:
    /// coefficients are truncated or zero-padded to the model's sizes, an empty `static_offset` means zero.
    /// Fails when a non-empty static offset does not have `num_vertices` rows.
    pub fn from_flame(
        values: &[&FlameParams],
        n_shape: usize,
        n_expr: usize,
        num_vertices: usize,
        device: &Device,
    ) -> Result<Self, HeadError> {
        if values.is_empty() {
            return Err(HeadError::NoParameterSets);
        }
        let b = values.len();
        let rows = |get: &dyn Fn(&FlameParams) -> Vec<f32>, n: usize| {
            let mut flat = Vec::with_capacity(b * n);
            for p in values {
                let mut row = get(p);
                row.resize(n, 0.0);
                flat.extend(row);
            }
            Tensor::<2>::from_data(TensorData::new(flat, [b, n]), device)
        };
        let mut offsets = Vec::with_capacity(b * num_vertices * 3);
        for p in values {
            match p.static_offset.len() {
                0 => offsets.extend(std::iter::repeat_n(0.0, num_vertices * 3)),
                n if n == num_vertices * 3 => offsets.extend_from_slice(&p.static_offset),
                n => return Err(HeadError::StaticOffsetVertices { got: n / 3, want: num_vertices }),
            }
        }
        Ok(Self {
            shape: rows(&|p| p.shape.clone(), n_shape),
            expr: rows(&|p| p.expr.clone(), n_expr),
            rotation: rows(&|p| p.rotation.to_vec(), 3),
            neck_pose: rows(&|p| p.neck_pose.to_vec(), 3),
            jaw_pose: rows(&|p| p.jaw_pose.to_vec(), 3),
            eyes_pose: rows(&|p| p.eyes_pose.to_vec(), 6),
            translation: rows(&|p| p.translation.to_vec(), 3),
            static_offset: Tensor::from_data(TensorData::new(offsets, [b, num_vertices, 3]), device),
        })
    }

    /// The batch size: the largest leading dimension over the fields.
    pub fn batch_size(&self) -> usize {
        [
            self.shape.dims()[0],
            self.expr.dims()[0],
            self.rotation.dims()[0],
            self.neck_pose.dims()[0],
            self.jaw_pose.dims()[0],
            self.eyes_pose.dims()[0],
            self.translation.dims()[0],
            self.static_offset.dims()[0],
        ]
        .into_iter()
        .max()
        .unwrap_or(1)
    }

    /// The 15-value pose (root, neck, jaw, eye L, eye R) per batch row \[B,15\].
    pub fn full_pose(&self, batch: usize) -> Tensor<2> {
        let parts = [&self.rotation, &self.neck_pose, &self.jaw_pose, &self.eyes_pose];
        Tensor::cat(parts.iter().map(|t| expand_rows((*t).clone(), batch)).collect(), 1)
    }

    /// The same parameters with every tensor moved to autodiff and marked `require_grad` (a fresh leaf each).
    pub fn require_grad(self) -> Self {
        let leaf2 = |t: Tensor<2>| t.detach().autodiff().require_grad();
        Self {
            shape: leaf2(self.shape),
            expr: leaf2(self.expr),
            rotation: leaf2(self.rotation),
            neck_pose: leaf2(self.neck_pose),
            jaw_pose: leaf2(self.jaw_pose),
            eyes_pose: leaf2(self.eyes_pose),
            translation: leaf2(self.translation),
            static_offset: self.static_offset.detach().autodiff().require_grad(),
        }
    }
}

/// Repeats a [1,N] tensor to [batch,N]; returns others unchanged.
pub(crate) fn expand_rows(t: Tensor<2>, batch: usize) -> Tensor<2> {
    if t.dims()[0] == 1 && batch > 1 {
        t.repeat_dim(0, batch)
    } else {
        t
    }
}

/// One timestep's parameters on the host, as stored in a `flame_param/NNNNN.npz` file.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FlameParams {
    /// Identity coefficients (300 for FLAME).
    pub shape: Vec<f32>,
    /// Expression coefficients (100 for FLAME).
    pub expr: Vec<f32>,
    /// Global axis-angle rotation.
    pub rotation: [f32; 3],
    /// Neck axis-angle.
    pub neck_pose: [f32; 3],
    /// Jaw axis-angle.
    pub jaw_pose: [f32; 3],
    /// Left then right eye axis-angle.
    pub eyes_pose: [f32; 6],
    /// Translation (metres).
    pub translation: [f32; 3],
    /// Static per-vertex offsets, V·3 values (empty = none).
    pub static_offset: Vec<f32>,
    /// Dynamic per-vertex offsets when the tracker stored them (V·3, often absent). GaussianAvatars never adds them.
    pub dynamic_offset: Option<Vec<f32>>,
}

impl FlameParams {
    /// Zero parameters with `n_shape`/`n_expr` coefficients and no static offset.
    pub fn zeros(n_shape: usize, n_expr: usize) -> Self {
        Self { shape: vec![0.0; n_shape], expr: vec![0.0; n_expr], ..Default::default() }
    }

    /// Whether every value is finite.
    pub fn is_finite(&self) -> bool {
        let fixed = self
            .rotation
            .iter()
            .chain(&self.neck_pose)
            .chain(&self.jaw_pose)
            .chain(&self.eyes_pose)
            .chain(&self.translation);
        fixed
            .chain(&self.shape)
            .chain(&self.expr)
            .chain(&self.static_offset)
            .chain(self.dynamic_offset.iter().flatten())
            .all(|x| x.is_finite())
    }
}
