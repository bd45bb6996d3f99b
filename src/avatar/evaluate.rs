//! Evaluation of a trained avatar: PSNR/SSIM over a split of views (GA's protocol: clamped renders, mean of
//! per-channel PSNRs, 3DGS SSIM, mean over the images of the split) and turntable renders for the figures.

use burn::prelude::*;
use glam::Vec3;
use image::RgbImage;

use super::config::EvalConfig;
use super::model::Avatar;
use super::plot::to_rgb8;
use super::train::View;
use crate::metrics::{mean_scores, score_image, ImageScores};
use crate::splat::{Camera, RenderOptions};

/// Mean scores of one split.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SplitScores {
    /// Mean PSNR (dB, mean of per-channel PSNRs).
    pub psnr: f64,
    /// Mean SSIM (3DGS variant).
    pub ssim: f64,
    /// Number of images.
    pub images: usize,
}

/// Renders every view of a split and scores it; `None` for an empty split.
pub fn evaluate_views(
    avatar: &Avatar,
    views: &[View],
    background: &Tensor<1>,
    opts: &RenderOptions,
) -> Option<SplitScores> {
    let scores = score_views(avatar, views, background, opts);
    mean_scores(&scores).map(|m| SplitScores { psnr: m.psnr, ssim: m.ssim, images: scores.len() })
}

/// The scores of each view, in order.
pub fn score_views(avatar: &Avatar, views: &[View], background: &Tensor<1>, opts: &RenderOptions) -> Vec<ImageScores> {
    views.iter().map(|view| score_image_of(&render_view(avatar, view, background, opts), view)).collect()
}

/// The avatar rendered at a view's camera and timestep, \[H, W, 3\] in \[0, 1\] (not clamped).
pub fn render_view(avatar: &Avatar, view: &View, background: &Tensor<1>, opts: &RenderOptions) -> Tensor<3> {
    avatar.pose_current(view.timestep).render(&view.camera, background.clone(), opts, None).rgb
}

fn score_image_of(rgb: &Tensor<3>, view: &View) -> ImageScores {
    let [h, w, c] = rgb.dims();
    let a = rgb.try_to_vec_as::<f32>().expect("f32 image");
    let b = view.image.try_to_vec_as::<f32>().expect("f32 image");
    score_image(&a, &b, h, w, c)
}

/// Turntable cameras around `centre`: `frames` azimuths from the front (+z) turning towards +x, level with the
/// centre, looking at it with +y up.
pub fn turntable_cameras(centre: Vec3, cfg: &EvalConfig) -> Vec<(f32, Camera)> {
    let n = cfg.turntable_frames.max(1);
    (0..n)
        .map(|i| {
            let azimuth = 360.0 * i as f32 / n as f32;
            (azimuth, orbit_camera(centre, azimuth, cfg.turntable_resolution, cfg))
        })
        .collect()
}

/// The turntable's camera at `azimuth_deg` (0° = facing the face, +z; 90° = from +x) rendering `resolution`²
/// pixels, its focal length scaled from the turntable's so the head fills the frame alike at any size.
pub fn orbit_camera(centre: Vec3, azimuth_deg: f32, resolution: u32, cfg: &EvalConfig) -> Camera {
    let a = azimuth_deg.to_radians();
    let eye = centre + cfg.turntable_distance * Vec3::new(a.sin(), 0.0, a.cos());
    let focal = cfg.turntable_focal * resolution as f32 / cfg.turntable_resolution.max(1) as f32;
    Camera::look_at(eye, centre, Vec3::Y, resolution, resolution, focal, focal)
}

/// Mean world position of the avatar's Gaussians at `timestep` (the turntable centre).
pub fn avatar_centre(avatar: &Avatar, timestep: usize) -> Vec3 {
    avatar.pose_current(timestep).centre()
}

/// Turntable frames of the avatar at `timestep`, with their azimuths in degrees.
pub fn turntable(
    avatar: &Avatar,
    timestep: usize,
    cfg: &EvalConfig,
    background: &Tensor<1>,
    opts: &RenderOptions,
) -> Vec<(f32, RgbImage)> {
    let posed = avatar.pose_current(timestep);
    let centre = posed.centre();
    turntable_cameras(centre, cfg)
        .into_iter()
        .map(|(az, cam)| {
            let rgb = posed.render(&cam, background.clone(), opts, None).rgb;
            let data = rgb.try_into_vec_as::<f32>().expect("f32 image");
            (az, to_rgb8(&data, cam.width, cam.height))
        })
        .collect()
}

/// For a SurFhead avatar, turntable frames of its rendered world-space normals (colour (n/α + 1)/2 over white,
/// n the alpha-weighted normal sum): the surface the surfels form. `None` for Gaussians, which render no normals.
pub fn normal_turntable(
    avatar: &Avatar,
    timestep: usize,
    cfg: &EvalConfig,
    opts: &RenderOptions,
) -> Option<Vec<RgbImage>> {
    let posed = avatar.pose_current(timestep);
    posed.gaussians().is_none().then(|| {
        let centre = posed.centre();
        let background = Tensor::<1>::ones([3], avatar.head.device());
        let form = crate::splat::surfel::DistortionForm::MappedDepth;
        turntable_cameras(centre, cfg)
            .into_iter()
            .map(|(_, cam)| {
                let (_, surface) = posed.render_surface(&cam, background.clone(), opts, form, None);
                let surface = surface.expect("surfels render their normals");
                to_rgb8(&normal_colours(&surface.normals_world(&cam), &surface.alpha), cam.width, cam.height)
            })
            .collect()
    })
}

/// (n/α + 1)/2 where α > 0, blended over white by α, as interleaved RGB.
fn normal_colours(normals: &Tensor<3>, alpha: &Tensor<2>) -> Vec<f32> {
    let n = normals.try_to_vec_as::<f32>().expect("f32 normals");
    let a = alpha.try_to_vec_as::<f32>().expect("f32 alpha");
    let mut out = Vec::with_capacity(n.len());
    for (px, &alpha) in n.chunks_exact(3).zip(&a) {
        let len = (px[0] * px[0] + px[1] * px[1] + px[2] * px[2]).sqrt().max(1e-8);
        for c in px {
            let colour = 0.5 * (c / len + 1.0);
            out.push(alpha * colour + (1.0 - alpha));
        }
    }
    out
}
