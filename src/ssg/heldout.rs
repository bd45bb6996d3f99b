//! The built-in prior's acceptance measurement on held-out population seeds: invert from the frontal rig's views
//! only, then score back views (azimuths 90°–270°) and held-out frontal views against the ground-truth renders,
//! for the inverted generator and for the generator at w_avg.
//!
//! Every camera is exact in the generator frame: the frontal rig's 16 (azimuth, elevation) pairs placed at PanoHead's
//! radius around the pivot, the back views every 22.5° at pitch 0, the held-out frontal views between rig cameras.
//! Ground truth is the subject's mesh rendered by the rasteriser from the same cameras ([`SubjectRenderer`]).

use burn::prelude::*;
use image::RgbImage;

use super::invert::engine::render_views;
use super::invert::{invert, InversionView, InvertConfig};
use crate::data::population::render::SubjectRenderer;
use crate::data::population::{GeneratorFrame, PopulationSubject, SeedSplit};
use crate::data::rig::{front_angles, FRONT_CAMERAS};
use crate::head::procedural::generated;
use crate::metrics::psnr::{psnr, PsnrMode};
use crate::metrics::ssim::ssim;
use crate::prior::camera::orbit_label;
use crate::prior::generator::Generator;
use crate::prior::train::sheet::planar_to_image;
use crate::ssg::gcfsr::restore::restore_raw;
use crate::ssg::gcfsr::Gcfsr;

/// Azimuths (degrees) of the scored back views: 90°, 112.5°, …, 270°.
pub fn back_azimuths() -> Vec<f32> {
    (0..9).map(|i| 90.0 + 22.5 * i as f32).collect()
}

/// Held-out frontal views (azimuth, elevation in degrees): between the rig's cameras, never inverted on.
pub const HELD_OUT_FRONT: [(f32, f32); 4] = [(-35.0, 6.0), (-5.0, 8.0), (12.0, 5.0), (48.0, 6.0)];

/// Scores of one latent on one subject.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Scores {
    /// Mean PSNR over the back views (dB).
    pub back_psnr: f64,
    /// Mean SSIM over the back views.
    pub back_ssim: f64,
    /// Mean PSNR over the held-out frontal views (dB).
    pub front_psnr: f64,
}

/// One subject's result.
#[derive(Debug, Clone, serde::Serialize)]
pub struct SubjectResult {
    /// The held-out seed.
    pub seed: u64,
    /// Its hairstyle.
    pub hairstyle: String,
    /// The generator at w_avg (no inversion).
    pub w_avg: Scores,
    /// The inverted generator.
    pub inverted: Scores,
    /// The inverted generator's raw back views restored by the refiner (when one is given).
    pub refined: Option<RefinedScores>,
    /// `fit`'s avatars of this subject's capture from the same back cameras (when a run is given): the
    /// GaussianAvatars baseline and the final avatar.
    pub fitted: Option<[RefinedScores; 2]>,
    /// PSNR per back azimuth of the inverted generator.
    pub inverted_back_psnr: Vec<f64>,
}

/// Back-view scores of the refiner's restoration of the inverted generator's raw views.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct RefinedScores {
    /// Mean PSNR over the back views (dB).
    pub back_psnr: f64,
    /// Mean SSIM over the back views.
    pub back_ssim: f64,
}

/// Settings of the measurement.
#[derive(Debug, Clone)]
pub struct HeldOutOptions {
    /// Index of the first held-out subject.
    pub first: u64,
    /// Number of subjects.
    pub subjects: usize,
    /// The inversion.
    pub invert: InvertConfig,
    /// Supersampling of the ground truth.
    pub supersample: u32,
    /// Head-model → generator frame.
    pub frame: GeneratorFrame,
    /// A refiner (GCFSR) to score on the inverted generator's raw back views.
    pub refiner: Option<Gcfsr>,
    /// `fit` run folders of held-out seeds (`capture --population-seed`), scored from the same back cameras.
    pub runs: std::collections::BTreeMap<u64, std::path::PathBuf>,
}

fn label(az: f32, el: f32, g: &Generator) -> [f32; 25] {
    orbit_label(
        az.to_radians(),
        el.to_radians(),
        glam::Vec3::from(g.settings.avg_camera_pivot),
        g.settings.avg_camera_radius,
    )
}

fn ground_truth(
    r: &SubjectRenderer,
    cams: &[[f32; 25]],
    frame: &GeneratorFrame,
    res: usize,
    ss: u32,
) -> anyhow::Result<Vec<InversionView>> {
    cams.iter()
        .enumerate()
        .map(|(i, c)| {
            let v = r.render(c, frame, res, ss, [1.0; 3])?;
            let image = v.rgb.iter().map(|x| x * 2.0 - 1.0).collect();
            Ok(InversionView { name: format!("view {i}"), resolution: res, image, mask: Some(v.alpha), label: *c })
        })
        .collect()
}

fn render_all(g: &Generator, ws: &Tensor<3>, cams: &[[f32; 25]]) -> Vec<Vec<f32>> {
    let device = ws.device();
    cams.iter()
        .map(|c| {
            let t = Tensor::<2>::from_data(TensorData::new(c.to_vec(), [1, 25]), &device);
            let img = render_views(g, ws.clone(), t).image.detach().add_scalar(1.0).mul_scalar(0.5);
            img.try_into_vec_as::<f32>().expect("f32 image")
        })
        .collect()
}

fn refine_all(g: &Generator, ws: &Tensor<3>, cams: &[[f32; 25]], refiner: &Gcfsr) -> anyhow::Result<Vec<Vec<f32>>> {
    let device = ws.device();
    let res = refiner.config.out_size;
    cams.iter()
        .map(|c| {
            let t = Tensor::<2>::from_data(TensorData::new(c.to_vec(), [1, 25]), &device);
            let raw = render_views(g, ws.clone(), t).image_raw;
            let img = restore_raw(refiner, raw, res)?.detach().add_scalar(1.0).mul_scalar(0.5);
            Ok(img.try_into_vec_as::<f32>().expect("f32 image"))
        })
        .collect()
}

fn interleave(planar: &[f32]) -> Vec<f32> {
    let n = planar.len() / 3;
    (0..n).flat_map(|i| [planar[i], planar[n + i], planar[2 * n + i]]).collect()
}

fn score(renders: &[Vec<f32>], truth: &[InversionView]) -> (Vec<f64>, f64) {
    let res = truth[0].resolution;
    let mut ssims = 0.0;
    let psnrs = renders
        .iter()
        .zip(truth)
        .map(|(r, t)| {
            let gt: Vec<f32> = t.image.iter().map(|x| (x + 1.0) * 0.5).collect();
            let (a, b) = (interleave(r), interleave(&gt));
            ssims += ssim(&a, &b, res, res, 3);
            psnr(&a, &b, 3, PsnrMode::WholeImage)
        })
        .collect::<Vec<_>>();
    (psnrs, ssims / truth.len() as f64)
}

/// Runs the measurement; returns per-subject results and, per subject, a sheet (rows: ground truth, w_avg,
/// inverted, refined when a refiner is given, then the run's baseline and final avatar when a run is given;
/// columns: the back azimuths).
pub fn evaluate_held_out(g: &Generator, opts: &HeldOutOptions) -> anyhow::Result<(Vec<SubjectResult>, Vec<RgbImage>)> {
    let head = generated();
    let res = g.output_resolution();
    let rig: Vec<[f32; 25]> = (0..FRONT_CAMERAS).map(front_angles).map(|(a, e)| label(a, e, g)).collect();
    let back: Vec<[f32; 25]> = back_azimuths().into_iter().map(|a| label(a, 0.0, g)).collect();
    let front: Vec<[f32; 25]> = HELD_OUT_FRONT.iter().map(|&(a, e)| label(a, e, g)).collect();
    let mut results = Vec::new();
    let mut sheets = Vec::new();
    for k in 0..opts.subjects as u64 {
        let seed = SeedSplit::HeldOut.seed(opts.first + k);
        let subject = PopulationSubject::sample(seed, head.arrays.n_shape, head.arrays.n_expr);
        let hairstyle = subject.appearance.hair_style.style.name().to_string();
        let renderer = SubjectRenderer::new(subject)?;
        let inputs = ground_truth(&renderer, &rig, &opts.frame, res, opts.supersample)?;
        let back_gt = ground_truth(&renderer, &back, &opts.frame, res, opts.supersample)?;
        let front_gt = ground_truth(&renderer, &front, &opts.frame, res, opts.supersample)?;
        let inv = invert(g.clone(), &inputs, &opts.invert, &mut |_| {})?;
        let stats = super::invert::engine::latent_statistics(g, opts.invert.w_avg_samples, opts.invert.w_avg_seed);
        let [_, rows, wd] = inv.ws.dims();
        let w_avg = Tensor::<1>::from_data(TensorData::new(stats.w_avg, [wd]), &inv.ws.device())
            .reshape([1, 1, wd])
            .expand([1, rows, wd]);
        let scores = |gen: &Generator, ws: &Tensor<3>| {
            let back_r = render_all(gen, ws, &back);
            let (bp, bs) = score(&back_r, &back_gt);
            let (fp, _) = score(&render_all(gen, ws, &front), &front_gt);
            let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
            (Scores { back_psnr: mean(&bp), back_ssim: bs, front_psnr: mean(&fp) }, bp, back_r)
        };
        let (at_avg, _, avg_r) = scores(g, &w_avg);
        let (inverted, per_az, inv_r) = scores(&inv.generator, &inv.ws);
        let unit = |x: &[f32]| x.iter().map(|v| (v + 1.0) * 0.5).collect::<Vec<f32>>();
        let row = |imgs: &[Vec<f32>]| imgs.iter().map(|x| planar_to_image(x, res)).collect::<Vec<_>>();
        let truth_row: Vec<_> = back_gt.iter().map(|v| planar_to_image(&unit(&v.image), res)).collect();
        let mut rows = vec![truth_row, row(&avg_r), row(&inv_r)];
        let mut refined = None;
        if let Some(refiner) = &opts.refiner {
            let images = refine_all(&inv.generator, &inv.ws, &back, refiner)?;
            let (rp, rs) = score(&images, &back_gt);
            refined = Some(RefinedScores { back_psnr: rp.iter().sum::<f64>() / rp.len() as f64, back_ssim: rs });
            rows.push(row(&images));
        }
        let mut fitted = None;
        if let Some(run) = opts.runs.get(&seed) {
            let device = inv.ws.device().inner();
            let mut pair = Vec::new();
            for ply in ["baseline/point_cloud.ply", "point_cloud.ply"] {
                let images = super::fitted_views::fitted_views(run, ply, &back, &opts.frame, res, &device)?;
                let (p, s) = score(&images, &back_gt);
                pair.push(RefinedScores { back_psnr: p.iter().sum::<f64>() / p.len() as f64, back_ssim: s });
                rows.push(row(&images));
            }
            fitted = Some([pair[0], pair[1]]);
        }
        sheets.push(crate::prior::train::sheet::sheet(rows));
        results.push(SubjectResult {
            seed,
            hairstyle,
            w_avg: at_avg,
            inverted,
            refined,
            fitted,
            inverted_back_psnr: per_az,
        });
    }
    Ok((results, sheets))
}
