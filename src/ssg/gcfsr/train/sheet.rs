//! The sample sheet: held-out views, one row each, as degraded input (low-resolution pixels repeated), bicubic
//! enlargement, refined image and ground truth.

use std::path::Path;

use image::RgbImage;

use super::batch::DegradedViews;
use super::degrade::nearest_enlarge;
use super::eval::refine;
use crate::avatar::plot::{contact_sheet, to_rgb8};
use crate::files::write_png;
use crate::ssg::gcfsr::{Gcfsr, HwcImage};

/// Rows of a sheet.
const SHEET_ROWS: usize = 4;

/// Seed of the sheet's StyleConv noise.
const SHEET_NOISE: u64 = 0x5ee7;

/// Which held-out views a sheet shows: one per subject, at a different yaw each.
pub fn sheet_indices(subjects: usize, views_per_subject: usize) -> Vec<usize> {
    (0..subjects.min(SHEET_ROWS)).map(|s| s * views_per_subject + s % views_per_subject).collect()
}

fn picture(img: &HwcImage) -> RgbImage {
    to_rgb8(&img.data, img.width as u32, img.height as u32)
}

/// Writes `samples/<name>.png` for the views `indices` of `views`, refined by `g` at factor `scale`.
pub fn write_sheet(
    dir: &Path,
    name: &str,
    g: &Gcfsr,
    views: &DegradedViews,
    indices: &[usize],
    scale: f32,
) -> anyhow::Result<()> {
    let device = g.device();
    let inputs: Vec<&HwcImage> = indices.iter().map(|&i| &views.degraded[i].bicubic).collect();
    let refined = refine(g, &inputs, scale, SHEET_NOISE, &device)?;
    let mut tiles = Vec::new();
    for (k, &i) in indices.iter().enumerate() {
        let (d, truth) = (&views.degraded[i], &views.sharp[i]);
        tiles.push(picture(&nearest_enlarge(&d.low, truth.height)));
        tiles.push(picture(&d.bicubic));
        tiles.push(picture(&refined[k]));
        tiles.push(picture(truth));
    }
    let dir = dir.join("samples");
    std::fs::create_dir_all(&dir)?;
    write_png(&dir.join(format!("{name}.png")), &contact_sheet(&tiles, 4))
}
