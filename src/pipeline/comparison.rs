//! The back-view figure of an AvatarBack run (`comparison.png`): one column per ground-truth view of the capture —
//! the front validation camera, then the held-out back views by azimuth — and the rows ground truth, the
//! GaussianAvatars baseline, the AvatarBack avatar, and the pseudo view nearest in azimuth (blank when none).

use std::path::Path;

use burn::prelude::*;
use image::{imageops::FilterType, RgbImage};

use super::artifacts::PseudoViews;
use crate::avatar::evaluate::render_view;
use crate::avatar::plot::{contact_sheet, to_rgb8};
use crate::avatar::train::View;
use crate::avatar::Avatar;
use crate::splat::RenderOptions;

/// Back-view azimuths of a capture (`capture.json`), in the order of its back views; empty when unknown.
pub fn back_azimuths(data_dir: &Path) -> Vec<f32> {
    let text = std::fs::read_to_string(data_dir.join("capture.json")).unwrap_or_default();
    let value: serde_json::Value = serde_json::from_str(&text).unwrap_or_default();
    value["back_azimuths_deg"]
        .as_array()
        .map(|a| a.iter().filter_map(serde_json::Value::as_f64).map(|x| x as f32).collect())
        .unwrap_or_default()
}

fn image_of(t: &Tensor<3>) -> RgbImage {
    let [h, w, _] = t.dims();
    to_rgb8(&t.try_to_vec_as::<f32>().expect("f32 image"), w as u32, h as u32)
}

/// The figure for `columns` (view, azimuth in degrees).
pub fn comparison_sheet(
    columns: &[(View, f32)],
    baseline: &Avatar,
    completed: &Avatar,
    pseudo: Option<&PseudoViews>,
    background: &Tensor<1>,
    opts: &RenderOptions,
) -> RgbImage {
    let (w, h) = columns.first().map_or((1, 1), |(v, _)| (v.camera.width, v.camera.height));
    let mut rows: Vec<Vec<RgbImage>> = vec![Vec::new(); 4];
    for (view, az) in columns {
        rows[0].push(image_of(&view.image));
        rows[1].push(image_of(&render_view(baseline, view, background, opts)));
        rows[2].push(image_of(&render_view(completed, view, background, opts)));
        rows[3].push(nearest_pseudo_cell(pseudo, *az, w, h));
    }
    contact_sheet(&rows.concat(), columns.len().max(1) as u32)
}

/// The pseudo view nearest to `azimuth` (within 25°), centred on a white `w × h` cell; blank when none is.
pub fn nearest_pseudo_cell(pseudo: Option<&PseudoViews>, azimuth: f32, w: u32, h: u32) -> RgbImage {
    let best = pseudo.and_then(|p| {
        p.views.iter().min_by(|a, b| angle_gap(a.azimuth_deg, azimuth).total_cmp(&angle_gap(b.azimuth_deg, azimuth)))
    });
    let mut cell = RgbImage::from_pixel(w, h, image::Rgb([255, 255, 255]));
    if let Some(v) = best.filter(|v| angle_gap(v.azimuth_deg, azimuth) <= 25.0) {
        let side = w.min(h);
        let square = image::imageops::resize(&v.image, side, side, FilterType::Triangle);
        image::imageops::overlay(&mut cell, &square, i64::from((w - side) / 2), i64::from((h - side) / 2));
    }
    cell
}

fn angle_gap(a: f32, b: f32) -> f32 {
    let d = (a - b).rem_euclid(360.0);
    d.min(360.0 - d)
}
