//! The documents of an evaluation: `metrics.json`, `report.md` and `report.html` with the comparison grid
//! (`comparison.png`), the per-azimuth plots (`back_psnr.svg`, `back_lpips.svg`) and the run's training curves
//! (`curves/`) beside them.

pub mod html;
pub mod markdown;
pub mod plot;
pub mod tables;

use std::path::Path;

use burn::prelude::*;

use super::grid::{comparison_grid, last_pseudo_views};
use super::record::EvalRecord;
use super::variants::Variant;
use crate::files::{write_atomically, write_json, write_png};
use plot::{azimuth_plot, Series};

/// The figures written beside the reports (paths relative to the output folder).
#[derive(Debug, Default)]
pub struct Figures {
    /// The comparison grid and its row labels.
    pub grid: Option<(String, Vec<String>)>,
    /// Per-azimuth plots (file, title).
    pub plots: Vec<(String, String)>,
    /// Training curves copied from the run (file, title).
    pub curves: Vec<(String, String)>,
}

/// Writes everything into `out`.
pub fn write_outputs(
    out: &Path,
    record: &EvalRecord,
    variants: &[Variant],
    data: &Path,
    run: Option<&Path>,
    background: &Tensor<1>,
) -> anyhow::Result<()> {
    write_json(&out.join("metrics.json"), record)?;
    let mut figures = Figures::default();
    let white = record.conventions.background == "white";
    let pseudo = run.and_then(last_pseudo_views);
    if let Ok((grid, rows, _)) = comparison_grid(data, variants, pseudo.as_ref(), white, background) {
        write_png(&out.join("comparison.png"), &grid)?;
        figures.grid = Some(("comparison.png".into(), rows));
    }
    let svgs = write_plots(out, record, &mut figures)?;
    if let Some(run) = run {
        copy_curves(run, out, &mut figures)?;
    }
    let mut tables = vec![tables::frontal(record), tables::back(record), tables::per_azimuth(record)];
    tables.extend(tables::judge(record));
    write_atomically(&out.join("report.md"), markdown::markdown(record, &tables, &figures).as_bytes())?;
    write_atomically(&out.join("report.html"), html::html(record, &tables, &figures, &svgs).as_bytes())?;
    Ok(())
}

/// Back-view PSNR (and LPIPS when computed) against azimuth, one line per avatar.
fn write_plots(out: &Path, record: &EvalRecord, figures: &mut Figures) -> anyhow::Result<Vec<String>> {
    let masked = record.conventions.protocol.masked();
    let pick = |p: &super::scores::MaskedPair| if masked { p.masked } else { p.unmasked };
    let series = |value: &dyn Fn(&super::scores::ScoreSet) -> Option<f64>| -> Vec<Series> {
        record
            .variants
            .iter()
            .map(|v| Series {
                label: v.label.clone(),
                points: v
                    .back_by_azimuth
                    .iter()
                    .filter_map(|a| Some((a.azimuth_deg, value(&pick(&a.mean))?)))
                    .collect(),
            })
            .filter(|s| !s.points.is_empty())
            .collect()
    };
    let mut svgs = Vec::new();
    let psnr = series(&|s| Some(s.psnr_mean_of_channels));
    let lpips = series(&|s| s.lpips.map(|l| l.zero_one_quirk));
    for (file, title, axis, lines) in [
        ("back_psnr.svg", "Back-view PSNR per azimuth", "PSNR (dB)", psnr),
        ("back_lpips.svg", "Back-view LPIPS per azimuth", "LPIPS", lpips),
    ] {
        if lines.is_empty() {
            continue;
        }
        let svg = azimuth_plot(title, axis, &lines);
        write_atomically(&out.join(file), svg.as_bytes())?;
        figures.plots.push((file.into(), title.into()));
        svgs.push(svg);
    }
    Ok(svgs)
}

/// Copies the training curve of each stage that drew one into `curves/`.
fn copy_curves(run: &Path, out: &Path, figures: &mut Figures) -> anyhow::Result<()> {
    let mut found = Vec::new();
    let mut stages: Vec<_> = std::fs::read_dir(run)
        .map(|d| d.flatten().map(|e| e.path()).filter(|p| p.join("training_curve.png").is_file()).collect())
        .unwrap_or_default();
    stages.sort();
    for s in stages {
        let name = s.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        found.push((s.join("training_curve.png"), name));
    }
    if found.is_empty() {
        // A run made before stages drew their own curves: the run's single curve.
        found.push((run.join("training_curve.png"), "run".to_string()));
    }
    for (src, name) in found.into_iter().filter(|(p, _)| p.is_file()) {
        let dst = out.join("curves").join(format!("{name}.png"));
        std::fs::create_dir_all(dst.parent().expect("a parent"))?;
        std::fs::copy(&src, &dst)?;
        figures.curves.push((format!("curves/{name}.png"), format!("training curve: {name}")));
    }
    Ok(())
}
