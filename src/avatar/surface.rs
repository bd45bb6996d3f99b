//! SurFhead's geometry losses on a surfel render (2DGS; docs/renderer.md §9, docs/avatar.md §10): the normal
//! consistency between the rendered normals and the normals of the rendered depth, and the depth distortion.
//!
//! The surface depth is (1 − r)·expected + r·median depth (`depth_ratio` r; SurFhead uses 1, the median). Its
//! normals come from back-projecting every pixel centre to camera space and crossing the central differences of
//! the neighbouring points (zero on the one-pixel border), oriented like the renderer's normals (towards the
//! camera), then weighted by the detached alpha as 2DGS does. The normal loss is the mean over pixels of
//! 1 − ⟨n_rendered, n_depth⟩ (n_rendered is the alpha-weighted normal sum), the distortion loss the mean of the
//! rendered distortion channel. Both are tensor ops on the render, so they train the surfels through the op's
//! backward.

use burn::prelude::*;

use super::binding::cross;
use super::config::SurfelTrainConfig;
use crate::splat::{Camera, SurfelOutput};

/// The weighted geometry losses of iteration `step` (`None` while neither is active yet).
pub fn geometry_loss(out: &SurfelOutput, camera: &Camera, cfg: &SurfelTrainConfig, step: u64) -> Option<Tensor<1>> {
    let normal = (cfg.lambda_normal > 0.0 && step > cfg.normal_from_iter)
        .then(|| normal_consistency(out, camera, cfg.depth_ratio).mul_scalar(cfg.lambda_normal));
    let distortion = (cfg.lambda_dist > 0.0 && step > cfg.dist_from_iter)
        .then(|| out.distortion.clone().mean().mul_scalar(cfg.lambda_dist));
    match (normal, distortion) {
        (Some(a), Some(b)) => Some(a + b),
        (a, b) => a.or(b),
    }
}

/// Mean over pixels of 1 − ⟨n_rendered, α̂·n(depth)⟩ with α̂ the detached alpha.
pub fn normal_consistency(out: &SurfelOutput, camera: &Camera, depth_ratio: f32) -> Tensor<1> {
    let [h, w] = out.alpha.dims();
    let depth = surface_depth(out, depth_ratio);
    let alpha = out.alpha.clone().detach().reshape([h, w, 1]);
    let from_depth = depth_normals(depth, camera) * alpha;
    let agreement = (out.normals.clone() * from_depth).sum_dim(2);
    agreement.neg().add_scalar(1.0).mean()
}

/// (1 − r)·Σwz/α + r·median depth.
pub fn surface_depth(out: &SurfelOutput, depth_ratio: f32) -> Tensor<2> {
    let r = depth_ratio.clamp(0.0, 1.0);
    let median = out.median_depth.clone();
    if r >= 1.0 {
        return median;
    }
    out.expected_depth().mul_scalar(1.0 - r) + median.mul_scalar(r)
}

/// Camera-space unit normals \[H,W,3\] of a depth map \[H,W\] seen by `camera` (pixel centres at +0.5), facing the
/// camera (negative z for a surface in front of it); zero on the border and where the difference vectors vanish.
pub fn depth_normals(depth: Tensor<2>, camera: &Camera) -> Tensor<3> {
    let [h, w] = depth.dims();
    let points = back_project(depth, camera);
    if h < 3 || w < 3 {
        return points.zeros_like();
    }
    let dx = points.clone().slice(s![1..h - 1, 2..w, ..]) - points.clone().slice(s![1..h - 1, 0..w - 2, ..]);
    let dy = points.clone().slice(s![2..h, 1..w - 1, ..]) - points.slice(s![0..h - 2, 1..w - 1, ..]);
    // x right, y down, z forward: dx × dy points away from the camera, so dy × dx faces it.
    let m = (h - 2) * (w - 2);
    let n: Tensor<3> = cross(dy.reshape([m, 3]), dx.reshape([m, 3])).reshape([h - 2, w - 2, 3]);
    let len = (n.clone() * n.clone()).sum_dim(2).clamp_min(1e-20).sqrt();
    let inner = n / len;
    let device = inner.device();
    let column = Tensor::<3>::zeros([h - 2, 1, 3], &device);
    let padded_cols = Tensor::cat(vec![column.clone(), inner, column], 1);
    let row = Tensor::<3>::zeros([1, w, 3], &device);
    Tensor::cat(vec![row.clone(), padded_cols, row], 0)
}

/// Camera-space points \[H,W,3\]: z·((x + ½ − cx)/fx, (y + ½ − cy)/fy, 1).
fn back_project(depth: Tensor<2>, camera: &Camera) -> Tensor<3> {
    let [h, w] = depth.dims();
    let device = depth.device();
    let xs: Vec<f32> = (0..w).map(|x| (x as f32 + 0.5 - camera.cx) / camera.fx).collect();
    let ys: Vec<f32> = (0..h).map(|y| (y as f32 + 0.5 - camera.cy) / camera.fy).collect();
    let rx = Tensor::<2>::from_data(TensorData::new(xs, [1, w]), &device).expand([h, w]);
    let ry = Tensor::<2>::from_data(TensorData::new(ys, [h, 1]), &device).expand([h, w]);
    let rays: Tensor<3> = Tensor::stack(vec![rx, ry, Tensor::ones([h, w], &device)], 2);
    rays * depth.reshape([h, w, 1])
}
