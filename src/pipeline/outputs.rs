//! The final outputs of a fit: scores of every split (back views read only now, after all training), the PLY,
//! the bound avatar, the turntable with its contact sheet (and, for SurFhead, the rendered normals' sheet
//! `normals.png`) and the training curve.

use std::path::Path;

use burn::prelude::*;

use super::resources::TrainingHistory;
use crate::avatar::config::FitConfig;
use crate::avatar::evaluate::{evaluate_views, normal_turntable, score_views, turntable, SplitScores};
use crate::avatar::export::{faces_covered, write_avatar, write_point_cloud};
use crate::avatar::model::Avatar;
use crate::avatar::plot::{contact_sheet, training_curve};
use crate::avatar::subject::{load_back_views, Subject};
use crate::avatar::train::background_color;
use crate::files::{write_json, write_png};
use crate::metrics::ImageScores;
use crate::splat::RenderOptions;

/// Scores written to `metrics.json`.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Metrics {
    /// PSNR convention (GA parity: mean of per-channel PSNRs, images clamped to \[0,1\]).
    pub psnr_mode: String,
    /// SSIM variant.
    pub ssim_variant: String,
    /// Novel-view validation (camera 8, training timesteps).
    pub val: Option<SplitScores>,
    /// Self-reenactment (held-out timesteps).
    pub test: Option<SplitScores>,
    /// Back views from `transforms_back.json` (never used in training), reported separately.
    pub back: Option<SplitScores>,
    /// Each back view's scores, in the order of `transforms_back.json` (azimuths in `capture.json`).
    #[serde(default)]
    pub back_per_view: Vec<ImageScores>,
    /// Final number of Gaussians (or surfels, see `primitives`).
    pub gaussians: usize,
    /// What the avatar is made of: `gaussians` (GaussianAvatars) or `surfels` (SurFhead).
    #[serde(default = "default_primitives")]
    pub primitives: String,
    /// Faces with at least one Gaussian.
    pub faces_covered: usize,
    /// Faces of the head model.
    pub faces: usize,
}

fn default_primitives() -> String {
    "gaussians".into()
}

/// Metrics, PLY, avatar, turntable and curve of the final avatar.
pub fn export_outputs(
    run_dir: &Path,
    config: &FitConfig,
    subject: &Subject,
    avatar: &Avatar,
    data_dir: &Path,
    history: Option<&TrainingHistory>,
) -> anyhow::Result<Metrics> {
    let device = avatar.head.device().clone();
    let white = config.train.white_background;
    let background = Tensor::<1>::from_floats(background_color(white), &device);
    let opts = final_render_options(config);
    // Back views are read only now, after all training.
    let back = load_back_views(data_dir, &device, white)?;
    let metrics = Metrics {
        psnr_mode: "mean_of_channels".into(),
        ssim_variant: "3dgs (11x11 gaussian, sigma 1.5, zero padding)".into(),
        val: evaluate_views(avatar, &subject.val, &background, &opts),
        test: evaluate_views(avatar, &subject.test, &background, &opts),
        back: evaluate_views(avatar, &back, &background, &opts),
        back_per_view: score_views(avatar, &back, &background, &opts),
        gaussians: avatar.len(),
        primitives: if avatar.kind().is_surfhead() { "surfels" } else { "gaussians" }.into(),
        faces_covered: faces_covered(avatar),
        faces: avatar.head.num_faces(),
    };
    write_json(&run_dir.join("metrics.json"), &metrics)?;
    let timestep = subject.train.first().map_or(0, |v| v.timestep);
    write_point_cloud(&run_dir.join("point_cloud.ply"), avatar, timestep)?;
    write_avatar(&run_dir.join("avatar.safetensors"), avatar)?;
    let frames = turntable(avatar, timestep, &config.eval, &background, &opts);
    let tt_dir = run_dir.join("turntable");
    std::fs::create_dir_all(&tt_dir)?;
    for (az, img) in &frames {
        write_png(&tt_dir.join(format!("az_{:03}.png", az.round() as u32)), img)?;
    }
    let images: Vec<image::RgbImage> = frames.into_iter().map(|(_, i)| i).collect();
    write_png(&run_dir.join("turntable.png"), &contact_sheet(&images, 6))?;
    if let Some(normals) = normal_turntable(avatar, timestep, &config.eval, &opts) {
        write_png(&run_dir.join("normals.png"), &contact_sheet(&normals, 6))?;
    }
    if let Some(h) = history {
        write_png(&run_dir.join("training_curve.png"), &training_curve(&h.curve, &h.evals, h.iterations))?;
    }
    Ok(metrics)
}

/// The SH degree active at the end of training.
/// Renderer options of a trained avatar: the config's near and far planes and the SH degree training ended with.
pub fn final_render_options(config: &FitConfig) -> RenderOptions {
    RenderOptions {
        near: config.render.near,
        far: config.render.far,
        sh_degree: config.train.sh_degree.min(final_sh_degree(config)),
        ..RenderOptions::default()
    }
}

fn final_sh_degree(config: &FitConfig) -> u32 {
    crate::avatar::schedule::sh_degree_at(
        config.train.iterations,
        config.train.sh_increase_interval,
        config.train.sh_degree,
    )
}
