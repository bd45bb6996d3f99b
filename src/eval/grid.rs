//! The report's comparison grid: one column per ground-truth view at the first timestep — the novel-view front
//! camera, then the held-out back views by azimuth — and the rows ground truth, each avatar under evaluation, and
//! the run's pseudo view nearest in azimuth (when the run synthesised any).

use std::path::Path;

use burn::prelude::*;
use image::RgbImage;

use super::splits::{camera_azimuths, ground_truth};
use super::variants::Variant;
use crate::avatar::plot::contact_sheet;
use crate::data::{Dataset, Split};
use crate::pipeline::artifacts::PseudoViews;
use crate::pipeline::comparison::nearest_pseudo_cell;

/// The grid's columns: (split, frame index, azimuth) of the front camera and every back view at the first timestep.
fn columns(data: &Path) -> anyhow::Result<Vec<(Dataset, usize, f32)>> {
    let mut cols = Vec::new();
    let first = |ds: &Dataset| ds.frames.iter().map(|f| f.timestep).min();
    if let Ok(val) = Dataset::open(data, Split::Val) {
        if let Some(t0) = first(&val) {
            let i = val.frames.iter().position(|f| f.timestep == t0).expect("a frame at t0");
            cols.push((val, i, 0.0));
        }
    }
    if data.join(Split::Back.file_name()).is_file() {
        let azimuths = camera_azimuths(data);
        let back = Dataset::open(data, Split::Back)?;
        if let Some(t0) = first(&back) {
            let mut frames: Vec<(usize, f32)> = (0..back.len())
                .filter(|&i| back.frames[i].timestep == t0)
                .map(|i| (i, azimuths.get(&back.frames[i].camera_index).copied().unwrap_or(180.0)))
                .collect();
            frames.sort_by(|a, b| a.1.total_cmp(&b.1));
            for (i, az) in frames {
                cols.push((back.clone(), i, az));
            }
        }
    }
    Ok(cols)
}

/// The grid image and its row labels, top to bottom.
pub fn comparison_grid(
    data: &Path,
    variants: &[Variant],
    pseudo: Option<&PseudoViews>,
    white: bool,
    background: &Tensor<1>,
) -> anyhow::Result<(RgbImage, Vec<String>, Vec<f32>)> {
    let cols = columns(data)?;
    if cols.is_empty() {
        return Err(crate::error::input_error(data, "no validation or back views to show"));
    }
    let mut rows: Vec<Vec<RgbImage>> = vec![Vec::new(); variants.len() + 2];
    for (ds, i, az) in &cols {
        let frame = &ds.frames[*i];
        let (truth, _) = ground_truth(ds, *i, white)?;
        let size = (truth.width as u32, truth.height as u32);
        rows[0].push(truth.to_image());
        for (k, v) in variants.iter().enumerate() {
            rows[k + 1].push(v.render(&frame.camera, frame.timestep, background).to_image());
        }
        rows[variants.len() + 1].push(nearest_pseudo_cell(pseudo, *az, size.0, size.1));
    }
    let mut labels: Vec<String> = std::iter::once("ground truth".to_string())
        .chain(variants.iter().map(|v| v.label.clone()))
        .chain(std::iter::once("pseudo view (nearest azimuth)".to_string()))
        .collect();
    if pseudo.is_none() {
        rows.pop();
        labels.pop();
    }
    let azimuths = cols.iter().map(|c| c.2).collect();
    Ok((contact_sheet(&rows.concat(), cols.len() as u32), labels, azimuths))
}

/// The pseudo views of the run's last synthesis round, if it has any.
pub fn last_pseudo_views(run: &Path) -> Option<PseudoViews> {
    let mut dirs: Vec<(usize, std::path::PathBuf)> = std::fs::read_dir(run)
        .ok()?
        .flatten()
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            let round = match name.strip_prefix("synthesize") {
                Some("") => 1,
                Some(rest) => rest.strip_prefix('-')?.parse().ok()?,
                None => return None,
            };
            e.path().join("views.json").is_file().then(|| (round, e.path()))
        })
        .collect();
    dirs.sort();
    PseudoViews::load(&dirs.last()?.1).ok()
}
