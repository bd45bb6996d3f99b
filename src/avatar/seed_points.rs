//! Adding primitives at given world points to a fresh avatar, each bound to the triangle whose centroid is nearest,
//! with the local offset, scale and colour that put it there at the given timestep (used for the visual-hull seeding
//! of `avatar::hull`).
//!
//! A GaussianAvatars Gaussian sits at T_f + k_f·R_f·μ in its posed face's frame, so its local mean follows from the
//! posed frame directly. A SurFhead surfel sits at T_f + J·(k_f·R_f·μ) with the *canonical* face frame and the
//! Jacobian J that carries the canonical triangle onto the posed one (blended over the face's neighbours with
//! Jacobian blend skinning). The surfels are first appended at their faces' centroids (μ = 0), the avatar is posed
//! once to read each one's J exactly as training will see it, and μ = R_fᵀ·J⁻¹·(p − T_f)/k_f is then written.

use burn::prelude::*;
use glam::{Mat3, Vec3};

use super::binding::face_frames;
use super::model::{group, initial_logit_opacity, Avatar, BLEND_WEIGHTS_GROUP, GAUSSIAN_GROUPS};
use super::optim::ParamGroup;
use super::posed::Posed;
use super::surfhead::{canonical_vertices, INITIAL_BLEND_LOGITS};
use crate::data::point_cloud::nearest;
use crate::splat::math::SH_C0;

/// Why points cannot be added.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SeedError {
    /// A surfel's Jacobian has no inverse, so no local offset puts it at its point.
    #[error("face {face} is degenerate at timestep {timestep}: its deformation Jacobian has no inverse")]
    DegenerateFace {
        /// The face the point was bound to.
        face: usize,
        /// The timestep the points are placed at.
        timestep: usize,
    },
}

/// Host copy of a tensor's values.
fn host<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.try_into_vec_as::<f32>().expect("f32")
}

/// The head model's faces, flattened \[3F\].
fn faces_flat(avatar: &Avatar) -> Tensor<1, Int> {
    avatar.head.faces_tensor().reshape([avatar.head.num_faces() * 3])
}

/// The 3×3 matrix at `i` of a row-major \[N,3,3\] buffer.
fn matrix_at(values: &[f32], i: usize) -> Mat3 {
    Mat3::from_cols_slice(&values[i * 9..i * 9 + 9]).transpose()
}

impl Avatar {
    /// Appends one primitive per point (world position at `timestep`, RGB colour), each of world radius `radius`
    /// (a Gaussian's three scales, a surfel's two before its Jacobian), opacity 0.1 as GaussianAvatars starts its
    /// own, SH DC from the colour and no higher bands. SurFhead surfels lie in their face's plane and start with
    /// the initial blend weights.
    pub fn add_bound_points(&mut self, points: &[(Vec3, Vec3)], radius: f32, timestep: usize) -> Result<(), SeedError> {
        if points.is_empty() {
            return Ok(());
        }
        if self.kind().is_surfhead() {
            return self.add_bound_surfels(points, radius, timestep);
        }
        let params = self.head_params_at(&self.head_values(), timestep);
        let vertices = self.head.forward_single(&params);
        let frames = face_frames(vertices, faces_flat(self));
        let centroids: Vec<Vec3> = host(frames.centroid).chunks(3).map(Vec3::from_slice).collect();
        let rotations = host(frames.rotation);
        let scales = host(frames.scale);

        let faces: Vec<usize> = points.iter().map(|&(p, _)| nearest(&centroids, p).0).collect();
        let means = points.iter().zip(&faces).flat_map(|(&(p, _), &f)| {
            // R_f is stored row-major, so reading its 9 values as columns gives R_fᵀ: local = R_fᵀ (p − T_f) / k_f.
            let r_transposed = Mat3::from_cols_slice(&rotations[f * 9..f * 9 + 9]);
            (r_transposed * (p - centroids[f]) / scales[f]).to_array()
        });
        self.append_bound(points, &faces, means.collect(), radius, &scales);
        Ok(())
    }

    /// SurFhead's case of [`Avatar::add_bound_points`]; on an error the avatar is left as it was.
    fn add_bound_surfels(&mut self, points: &[(Vec3, Vec3)], radius: f32, timestep: usize) -> Result<(), SeedError> {
        let mut seeded = self.clone();
        seeded.place_bound_surfels(points, radius, timestep)?;
        *self = seeded;
        Ok(())
    }

    /// Appends the surfels at their faces' centroids, poses once, then writes the local means through each one's J.
    fn place_bound_surfels(&mut self, points: &[(Vec3, Vec3)], radius: f32, timestep: usize) -> Result<(), SeedError> {
        let params = self.head_params_at(&self.head_values(), timestep);
        let posed_centroids: Vec<Vec3> =
            host(face_frames(self.head.forward_single(&params), faces_flat(self)).centroid)
                .chunks(3)
                .map(Vec3::from_slice)
                .collect();
        let canonical = face_frames(canonical_vertices(&self.head, &params), faces_flat(self));
        let (rotations, scales) = (host(canonical.rotation), host(canonical.scale));

        let before = self.len();
        let faces: Vec<usize> = points.iter().map(|&(p, _)| nearest(&posed_centroids, p).0).collect();
        self.append_bound(points, &faces, vec![0.0; points.len() * 3], radius, &scales);

        // At μ = 0 each new surfel sits at its face's posed centroid; its J is the one posing applies.
        let Posed::Surfels(posed) = self.pose_current(timestep) else {
            unreachable!("a SurFhead avatar poses surfels")
        };
        let centres = host(posed.means);
        let jacobians = host(posed.jacobians.expect("SurFhead surfels carry their Jacobians"));
        let mut means = host(self.gaussians[group::MEANS].value.clone());
        for (i, (&(p, _), &f)) in points.iter().zip(&faces).enumerate() {
            let j = before + i;
            let jacobian = matrix_at(&jacobians, j);
            if jacobian.determinant().abs() < 1e-12 {
                return Err(SeedError::DegenerateFace { face: f, timestep });
            }
            let centre = Vec3::from_slice(&centres[j * 3..j * 3 + 3]);
            let r_transposed = Mat3::from_cols_slice(&rotations[f * 9..f * 9 + 9]);
            let local = r_transposed * (jacobian.inverse() * (p - centre)) / scales[f];
            means[j * 3..j * 3 + 3].copy_from_slice(&local.to_array());
        }
        let device = self.head.device().clone();
        let rows = self.len();
        self.gaussians[group::MEANS] = ParamGroup::new(
            GAUSSIAN_GROUPS[group::MEANS],
            Tensor::from_data(TensorData::new(means, [rows, 3]), &device),
        );
        Ok(())
    }

    /// Appends one primitive per point, bound to its face in `faces`, to every group and the binding: the given
    /// local means, the kind's initial rotation, log scales ln(radius/k_f) on each of the kind's scale axes (`k` the
    /// face scales of the frame the means are in), opacity 0.1, SH DC from the point's colour, zero higher bands, and
    /// the initial blend weights when the avatar blends.
    fn append_bound(&mut self, points: &[(Vec3, Vec3)], faces: &[usize], means: Vec<f32>, radius: f32, k: &[f32]) {
        let device = self.head.device().clone();
        let kind = self.kind();
        let n = points.len();
        let rows = |data: Vec<f32>, cols: usize| Tensor::<2>::from_data(TensorData::new(data, [n, cols]), &device);
        let scale_cols = kind.scale_dims();
        let log_scales: Vec<f32> = faces.iter().flat_map(|&f| vec![(radius / k[f]).ln(); scale_cols]).collect();
        let dc: Vec<f32> = points.iter().flat_map(|&(_, c)| ((c - Vec3::splat(0.5)) / SH_C0).to_array()).collect();
        let rest_cols = self.gaussians[group::SH_REST].value.dims()[1];
        let mut extra = vec![
            rows(means, 3),
            rows(kind.initial_quaternion().repeat(n), 4),
            rows(log_scales, scale_cols),
            Tensor::<2>::full([n, 1], initial_logit_opacity(), &device),
            rows(dc, 3),
            Tensor::<2>::zeros([n, rest_cols], &device),
        ];
        if kind.blends() {
            extra.push(rows(INITIAL_BLEND_LOGITS.repeat(n), 4));
        }
        let names = GAUSSIAN_GROUPS.iter().copied().chain([BLEND_WEIGHTS_GROUP]);
        for ((i, add), name) in extra.into_iter().enumerate().zip(names) {
            let value = Tensor::cat(vec![self.gaussians[i].value.clone(), add], 0);
            self.gaussians[i] = ParamGroup::new(name, value);
        }
        let mut binding = self.binding().to_vec();
        binding.extend(faces.iter().map(|&f| f as u32));
        self.set_binding(binding);
    }
}
