//! The final files of a refiner run: `refiner.safetensors`, the training curve `curve.png` and the last sample
//! sheet `samples/final.png`; and the mean losses a summary reports.

use std::path::{Path, PathBuf};

use super::batch::DegradedViews;
use super::config::TrainRefinerConfig;
use super::file::save_refiner;
use super::sheet::write_sheet;
use super::state::RunHistory;
use super::step::StepLosses;
use crate::avatar::plot::training_curve;
use crate::avatar::train::CurvePoint;
use crate::files::write_png;
use crate::ssg::gcfsr::Gcfsr;

/// Mean of each loss term over `points`.
pub fn mean_losses(points: &[(u64, StepLosses)]) -> StepLosses {
    let n = points.len().max(1) as f64;
    let sum = |f: fn(&StepLosses) -> f64| points.iter().map(|(_, l)| f(l)).sum::<f64>() / n;
    StepLosses { total: sum(|l| l.total), l1: sum(|l| l.l1), dssim: sum(|l| l.dssim), psnr: sum(|l| l.psnr) }
}

/// Writes the final files; returns the refiner's path.
pub fn finish(
    dir: &Path,
    cfg: &TrainRefinerConfig,
    g: &Gcfsr,
    history: &RunHistory,
    sheet: (&DegradedViews, &[usize]),
) -> anyhow::Result<PathBuf> {
    let path = dir.join("refiner.safetensors");
    save_refiner(g, cfg, &path)?;
    let curve: Vec<CurvePoint> = history
        .curve
        .iter()
        .map(|(step, l)| CurvePoint { step: *step, loss: l.total, psnr: l.psnr, gaussians: 0 })
        .collect();
    write_png(&dir.join("curve.png"), &training_curve(&curve, &[], cfg.steps))?;
    write_sheet(dir, "final", g, sheet.0, sheet.1, cfg.degradation.scale)?;
    Ok(path)
}
