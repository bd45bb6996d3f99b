//! The files of a prior run: sample sheets (fixed training subjects, ground truth over generated, and the mean
//! latent), the training curve, and at the end the generator in PanoHead's format with its `w_avg` set to the mean
//! mapped code, the codes, and a summary.

use std::path::{Path, PathBuf};

use burn::prelude::*;
use image::RgbImage;

use super::codes::CodeBook;
use super::config::TrainPriorConfig;
use super::sheet::{generated_row, generated_row_ws, sheet, sheet_yaws, truth_row};
use super::state::RunHistory;
use super::step::{Optimisers, StepLosses};
use crate::avatar::plot::training_curve;
use crate::avatar::train::CurvePoint;
use crate::data::population::render::SubjectRenderer;
use crate::data::population::views::View;
use crate::data::population::PopulationSubject;
use crate::files::write_png;
use crate::head::procedural::generated;
use crate::prior::generator::Generator;
use crate::prior::weights::{HostTensor, WeightMap};

/// Subjects shown on a sample sheet.
const SHEET_SUBJECTS: usize = 4;

/// Ground-truth rows of the sheet's subjects (the first training subjects).
pub fn sheet_truth(cfg: &TrainPriorConfig) -> anyhow::Result<Vec<Vec<RgbImage>>> {
    let head = generated();
    let p = &cfg.population;
    p.seeds()
        .into_iter()
        .take(SHEET_SUBJECTS)
        .map(|seed| {
            let subject = PopulationSubject::sample(seed, head.arrays.n_shape, head.arrays.n_expr);
            let renderer = SubjectRenderer::new(subject)?;
            let views = sheet_yaws()
                .iter()
                .map(|&yaw| {
                    let label = View::new(yaw, 0.0, p.views.radius).label;
                    renderer.render(&label, &p.frame, p.resolution, p.supersample, p.background)
                })
                .collect::<anyhow::Result<Vec<_>>>()?;
            Ok(truth_row(&views))
        })
        .collect()
}

fn code_tensor(codes: &CodeBook, row: usize, device: &Device) -> Tensor<2> {
    Tensor::from_data(TensorData::new(codes.gather(&[row]), [1, codes.dim]), device)
}

/// Writes `samples/<name>.png`: per sheet subject a ground-truth and a generated row, then the mean latent's row.
pub fn write_sheet(
    dir: &Path,
    name: &str,
    g: &Generator,
    codes: &CodeBook,
    truth: &[Vec<RgbImage>],
) -> anyhow::Result<()> {
    let device = g.mapping.w_avg.device();
    let yaws = sheet_yaws();
    let mut rows = Vec::new();
    for (i, t) in truth.iter().enumerate() {
        rows.push(t.clone());
        rows.push(generated_row(g, code_tensor(codes, i, &device), &yaws));
    }
    let ws = mean_ws(g, codes);
    rows.push(generated_row_ws(g, ws, &yaws));
    let dir = dir.join("samples");
    std::fs::create_dir_all(&dir)?;
    write_png(&dir.join(format!("{name}.png")), &sheet(rows))
}

/// ws \[1, num_ws, w_dim\] of the mean mapped code.
pub fn mean_ws(g: &Generator, codes: &CodeBook) -> Tensor<3> {
    let device = g.mapping.w_avg.device();
    let n = codes.len();
    let z = Tensor::<2>::from_data(TensorData::new(codes.values.clone(), [n, codes.dim]), &device);
    let ws = g.mapping(z, Tensor::zeros([n, 25], &device), 1.0, None).detach();
    let [_, num_ws, wd] = ws.dims();
    ws.mean_dim(0).reshape([1, num_ws, wd])
}

/// Mean of each loss term over `points`.
pub fn mean_losses(points: &[(u64, StepLosses)]) -> StepLosses {
    let n = points.len().max(1) as f64;
    let sum = |f: fn(&StepLosses) -> f64| points.iter().map(|(_, l)| f(l)).sum::<f64>() / n;
    StepLosses {
        total: sum(|l| l.total),
        image_l1: sum(|l| l.image_l1),
        raw_l1: sum(|l| l.raw_l1),
        mask_l1: sum(|l| l.mask_l1),
        dssim: sum(|l| l.dssim),
        psnr: sum(|l| l.psnr),
    }
}

/// The final files: `generator.safetensors` (w_avg = mean mapped code), `codes.safetensors`, `curve.png` and
/// `samples/final.png`. Returns the generator's path.
pub fn finish(
    dir: &Path,
    cfg: &TrainPriorConfig,
    g: &mut Generator,
    opt: &Optimisers,
    history: &RunHistory,
    truth: &[Vec<RgbImage>],
) -> anyhow::Result<PathBuf> {
    let ws = mean_ws(g, &opt.codes);
    let wd = ws.dims()[2];
    g.mapping.w_avg = ws.narrow(1, 0, 1).reshape([wd]).inner();
    let path = dir.join("generator.safetensors");
    let mut weights = g.export_weights();
    weights.metadata.insert("trained_by".into(), "avatarback train-prior (auto-decoder)".into());
    weights.metadata.insert("train_config".into(), serde_json::to_string(cfg)?);
    weights.save(&path)?;
    let mut codes = WeightMap::default();
    codes
        .tensors
        .insert("z".into(), HostTensor { shape: vec![opt.codes.len(), opt.codes.dim], data: opt.codes.values.clone() });
    codes.metadata.insert("seeds".into(), serde_json::to_string(&cfg.population.seeds())?);
    codes.save(&dir.join("codes.safetensors"))?;
    let curve: Vec<CurvePoint> = history
        .curve
        .iter()
        .map(|(step, l)| CurvePoint { step: *step, loss: l.total, psnr: l.psnr, gaussians: 0 })
        .collect();
    write_png(&dir.join("curve.png"), &training_curve(&curve, &[], cfg.steps))?;
    write_sheet(dir, "final", g, &opt.codes, truth)?;
    Ok(path)
}
