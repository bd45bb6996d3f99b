//! Adding Gaussians at given world points to a fresh GaussianAvatars avatar, each bound to the triangle whose
//! centroid is nearest, with the local offset, scale and colour that put it there at the first timestep (used for
//! the visual-hull seeding of `avatar::hull`).

use burn::prelude::*;
use glam::{Mat3, Vec3};

use super::binding::face_frames;
use super::model::{group, initial_logit_opacity, Avatar, GAUSSIAN_GROUPS};
use super::optim::ParamGroup;
use crate::data::point_cloud::nearest;
use crate::splat::math::SH_C0;

/// Why points cannot be added.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SeedError {
    /// SurFhead's surfels are posed through canonical frames and Jacobians; seeding is for GaussianAvatars.
    #[error("seeding Gaussians from the visual hull is only implemented for the GaussianAvatars avatar")]
    NotGaussianAvatars,
}

impl Avatar {
    /// Appends one Gaussian per point (world position at `timestep`, RGB colour), each an isotropic blob of world
    /// radius `radius`, opacity 0.1 as GaussianAvatars starts its own, SH DC from the colour and no higher bands.
    pub fn add_bound_points(&mut self, points: &[(Vec3, Vec3)], radius: f32, timestep: usize) -> Result<(), SeedError> {
        if self.kind().is_surfhead() {
            return Err(SeedError::NotGaussianAvatars);
        }
        if points.is_empty() {
            return Ok(());
        }
        let device = self.head.device().clone();
        let params = self.head_params_at(&self.head_values(), timestep);
        let vertices = self.head.forward_single(&params);
        let faces_flat = self.head.faces_tensor().reshape([self.head.num_faces() * 3]);
        let frames = face_frames(vertices, faces_flat);
        let host = |t: Tensor<2>| t.try_into_vec_as::<f32>().expect("f32");
        let centroids: Vec<Vec3> = host(frames.centroid).chunks(3).map(Vec3::from_slice).collect();
        let rotations: Vec<f32> = frames.rotation.try_into_vec_as::<f32>().expect("f32");
        let scales: Vec<f32> = frames.scale.try_into_vec_as::<f32>().expect("f32");

        let mut binding = self.binding().to_vec();
        let (mut means, mut log_scales, mut dc) = (Vec::new(), Vec::new(), Vec::new());
        for &(p, colour) in points {
            let f = nearest(&centroids, p).0;
            // R_f is stored row-major, so reading its 9 values as columns gives R_fᵀ: local = R_fᵀ (p − T_f) / k_f.
            let r_transposed = Mat3::from_cols_slice(&rotations[f * 9..f * 9 + 9]);
            let local = r_transposed * (p - centroids[f]) / scales[f];
            means.extend(local.to_array());
            log_scales.extend([(radius / scales[f]).ln(); 3]);
            dc.extend(((colour - Vec3::splat(0.5)) / SH_C0).to_array());
            binding.push(f as u32);
        }
        let n = points.len();
        let rows = |data: Vec<f32>, cols: usize| Tensor::<2>::from_data(TensorData::new(data, [n, cols]), &device);
        let rest_cols = self.gaussians[group::SH_REST].value.dims()[1];
        let extra = [
            rows(means, 3),
            rows([1.0, 0.0, 0.0, 0.0].repeat(n), 4),
            rows(log_scales, 3),
            Tensor::<2>::full([n, 1], initial_logit_opacity(), &device),
            rows(dc, 3),
            Tensor::<2>::zeros([n, rest_cols], &device),
        ];
        for (i, add) in extra.into_iter().enumerate() {
            let value = Tensor::cat(vec![self.gaussians[i].value.clone(), add], 0);
            self.gaussians[i] = ParamGroup::new(GAUSSIAN_GROUPS[i], value);
        }
        self.set_binding(binding);
        Ok(())
    }
}
