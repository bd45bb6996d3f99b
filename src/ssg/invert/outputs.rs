//! The files of an inversion: `w.safetensors` (the latent, \[1, num_ws, w_dim\]), `generator.safetensors` (the tuned
//! generator, PanoHead names), `novel_views.png` (yaw 0°–330°), `fit.png` (each view over its render) and
//! `losses.json` (per-view final losses and every step).

use std::path::Path;

use burn::prelude::*;

use super::engine::{render_views, Inversion};
use super::views::InversionView;
use crate::files::{write_json, write_png};
use crate::prior::train::sheet::{generated_row_ws, planar_to_image, sheet, sheet_yaws};
use crate::prior::weights::{HostTensor, WeightMap};

/// Writes the inversion's files into `dir` (created if missing).
pub fn write_inversion(dir: &Path, inv: &Inversion, views: &[InversionView]) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir)?;
    let [_, rows, wd] = inv.ws.dims();
    let mut w = WeightMap::default();
    let data = inv.ws.clone().try_into_vec_as::<f32>().expect("f32 ws");
    w.tensors.insert("ws".into(), HostTensor { shape: vec![1, rows, wd], data });
    w.save(&dir.join("w.safetensors"))?;
    inv.generator.export_weights().save(&dir.join("generator.safetensors"))?;
    write_png(
        &dir.join("novel_views.png"),
        &sheet(vec![generated_row_ws(&inv.generator, inv.ws.clone(), &sheet_yaws())]),
    )?;
    write_png(&dir.join("fit.png"), &fit_sheet(inv, views))?;
    let per_view: Vec<_> = inv.per_view.iter().map(|(n, l)| serde_json::json!({ "view": n, "loss": l })).collect();
    write_json(&dir.join("losses.json"), &serde_json::json!({ "per_view": per_view, "steps": inv.curve }))
}

/// Two rows: the views, and the inverted generator rendered from their cameras.
fn fit_sheet(inv: &Inversion, views: &[InversionView]) -> image::RgbImage {
    let device = inv.ws.device();
    let unit = |x: &[f32]| x.iter().map(|v| (v + 1.0) * 0.5).collect::<Vec<f32>>();
    let truth = views.iter().map(|v| planar_to_image(&unit(&v.image), v.resolution)).collect();
    let renders = inv
        .labels
        .iter()
        .map(|label| {
            let c = Tensor::<2>::from_data(TensorData::new(label.to_vec(), [1, 25]), &device);
            let img = render_views(&inv.generator, inv.ws.clone(), c).image.detach();
            let r = img.dims()[3];
            planar_to_image(&unit(&img.try_into_vec_as::<f32>().expect("f32 image")), r)
        })
        .collect();
    sheet(vec![truth, renders])
}
