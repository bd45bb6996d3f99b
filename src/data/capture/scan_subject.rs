//! The scan subject: a textured head scan registered to the procedural head model (similarity + shape), mapped
//! into the model's frame and rendered, static, at every timestep.

use std::path::Path;
use std::time::Instant;

use burn::prelude::*;
use glam::Vec3;

use super::config::{CaptureConfig, CaptureSummary};
use super::jobs::Job;
use super::write::{write_subject, Subject};
use crate::data::scan::{apply_texture_options, load_scan, Scan, TextureOptions};
use crate::data::{raster, register};
use crate::head::arrays::vertex_normals;
use crate::head::{FlameParams, HeadModel};
use crate::splat::Camera;

/// Captures a textured head scan (OBJ + MTL or binary glTF; +y up, facing +z): the procedural head model is
/// registered to it (similarity + shape, chamfer fit), the scan is mapped into the model's frame and rendered,
/// static, at every timestep from the same rig; the FLAME parameters carry the fitted shape.
pub fn make_scan_subject(
    cfg: &CaptureConfig,
    mesh: &Path,
    texture: &TextureOptions,
    out_dir: &Path,
) -> anyhow::Result<CaptureSummary> {
    cfg.validate()?;
    let start = Instant::now();
    let mut scan = load_scan(mesh)?;
    let warning = apply_texture_options(&mut scan, mesh, texture)?;
    let device = Device::flex();
    let model = HeadModel::procedural(&device);
    let stride = (scan.positions.len() / 1500).max(1);
    let samples: Vec<Vec3> = scan.positions.iter().step_by(stride).copied().collect();
    let reg = register::register(&model, &samples, 80);
    let positions: Vec<Vec3> = scan.positions.iter().map(|p| reg.apply(*p)).collect();
    let flat: Vec<[f32; 3]> = positions.iter().map(glam::Vec3::to_array).collect();
    let normals: Vec<Vec3> = vertex_normals(&flat, &scan.faces).into_iter().map(Vec3::from).collect();
    let params: Vec<FlameParams> = (0..cfg.timesteps)
        .map(|_| FlameParams { shape: reg.shape.clone(), ..FlameParams::zeros(model.n_shape(), model.n_expr()) })
        .collect();
    let ss = cfg.samples();
    let render = |job: &Job| render_scan_view(&job.camera, &positions, &normals, &scan, ss);
    let extra = serde_json::json!({
        "head_model": "procedural",
        "scan": mesh.file_name().map(|n| n.to_string_lossy().into_owned()),
        "registration": reg,
    });
    let out = Subject { params: &params, num_vertices: model.num_vertices(), triangles: scan.faces.len() };
    let mut summary = write_subject(cfg, out_dir, &out, &render, extra)?;
    summary.seconds = start.elapsed().as_secs_f64();
    summary.warnings.extend(warning);
    Ok(summary)
}

/// Renders one view of a scan: texture albedo under a soft version of the studio light (scans carry baked light).
fn render_scan_view(camera: &Camera, pos: &[Vec3], normals: &[Vec3], scan: &Scan, ss: u32) -> raster::RasterImage {
    let shader = |f: raster::Fragment| {
        let tri = scan.faces[f.face as usize];
        let n: Vec3 = (0..3).map(|k| normals[tri[k] as usize] * f.bary[k]).sum();
        let albedo = scan.albedo(f.face as usize, f.bary);
        let key = n.normalize_or_zero().dot(Vec3::new(0.45, 0.55, 0.8).normalize()).max(0.0);
        (albedo * (0.78 + 0.22 * key)).clamp(Vec3::ZERO, Vec3::ONE).to_array()
    };
    raster::render(camera, pos, &scan.faces, ss, [1.0; 3], &shader)
}
