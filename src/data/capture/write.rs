//! Writing a captured subject: every view rendered (in parallel, with an optional progress bar) and saved as an
//! image on white plus a mask, the FLAME parameters per timestep and the canonical ones, the transforms files of
//! the splits, and `capture.json`.

use std::path::Path;

use anyhow::Context;
use rayon::prelude::*;

use super::config::{CaptureConfig, CaptureSummary};
use super::jobs::{make_jobs, split_jobs, Job};
use crate::data::flame_param::write_flame_params;
use crate::data::raster;
use crate::data::rig;
use crate::data::transforms::{matrix_rows, FrameEntry, TransformsFile};
use crate::head::FlameParams;
use crate::splat::Camera;

/// What [`write_subject`] needs besides the renderer.
pub(super) struct Subject<'a> {
    pub(super) params: &'a [FlameParams],
    pub(super) num_vertices: usize,
    pub(super) triangles: usize,
}

/// Renders every view with `render` and writes images, masks, parameters, transforms and `capture.json`.
pub(super) fn write_subject(
    cfg: &CaptureConfig,
    out_dir: &Path,
    subject: &Subject,
    render: &(dyn Fn(&Job) -> raster::RasterImage + Sync),
    extra: serde_json::Value,
) -> anyhow::Result<CaptureSummary> {
    for sub in ["images", "fg_masks", "flame_param"] {
        let dir = out_dir.join(sub);
        std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    let front = rig::front_rig(cfg.scale);
    let back = rig::back_rig(cfg.back_views, cfg.scale);
    let jobs = make_jobs(cfg.timesteps, &front, &back);
    let bar = crate::progress::bar(cfg.progress, "rendering", jobs.len() as u64, 0);
    jobs.par_iter().try_for_each(|job| -> anyhow::Result<()> {
        save_view(out_dir, job, &render(job))?;
        bar.inc(1);
        Ok(())
    })?;
    bar.finish_and_clear();

    let params = subject.params;
    let v = subject.num_vertices;
    for (t, p) in params.iter().enumerate() {
        write_flame_params(&out_dir.join(flame_param_rel(t)), p, v)?;
    }
    let n_expr = params[0].expr.len();
    let mut canonical = FlameParams { shape: params[0].shape.clone(), ..FlameParams::zeros(0, n_expr) };
    canonical.jaw_pose = [0.3, 0.0, 0.0];
    write_flame_params(&out_dir.join("canonical_flame_param.npz"), &canonical, v)?;

    let splits = split_jobs(&jobs, cfg.timesteps - cfg.test_timesteps);
    let files = [
        ("train", &splits.train),
        ("val", &splits.val),
        ("test", &splits.test),
        ("back", &splits.back),
        ("", &splits.all_front),
    ];
    for (name, list) in files {
        let file = if name.is_empty() { "transforms.json".to_string() } else { format!("transforms_{name}.json") };
        write_transforms(&out_dir.join(file), list)?;
    }
    let (width, height) = rig::scaled_size(cfg.scale);
    let summary = CaptureSummary {
        out_dir: out_dir.to_path_buf(),
        width,
        height,
        timesteps: cfg.timesteps,
        train_frames: splits.train.len(),
        val_frames: splits.val.len(),
        test_frames: splits.test.len(),
        back_frames: splits.back.len(),
        hairstyle: None,
        triangles: subject.triangles,
        seconds: 0.0,
        warnings: Vec::new(),
    };
    write_metadata(out_dir, cfg, &summary, &back, extra)?;
    Ok(summary)
}

fn image_rel(t: usize, c: usize) -> String {
    format!("images/{t:05}_{c:02}.png")
}

fn mask_rel(t: usize, c: usize) -> String {
    format!("fg_masks/{t:05}_{c:02}.png")
}

fn flame_param_rel(t: usize) -> String {
    format!("flame_param/{t:05}.npz")
}

/// Writes the RGB image (on white) and the mask PNG of one view.
fn save_view(out_dir: &Path, job: &Job, img: &raster::RasterImage) -> anyhow::Result<()> {
    let to_u8 = |x: f32| (x.clamp(0.0, 1.0) * 255.0 + 0.5) as u8;
    let rgb: Vec<u8> = img.rgb.iter().map(|&x| to_u8(x)).collect();
    let mask: Vec<u8> = img.alpha.iter().map(|&x| to_u8(x)).collect();
    let ip = out_dir.join(image_rel(job.timestep, job.camera_index));
    let mp = out_dir.join(mask_rel(job.timestep, job.camera_index));
    image::RgbImage::from_raw(img.width, img.height, rgb)
        .context("image buffer size")?
        .save(&ip)
        .with_context(|| format!("cannot write {}", ip.display()))?;
    image::GrayImage::from_raw(img.width, img.height, mask)
        .context("mask buffer size")?
        .save(&mp)
        .with_context(|| format!("cannot write {}", mp.display()))?;
    Ok(())
}

/// Writes a transforms file for `jobs`.
fn write_transforms(path: &Path, jobs: &[&Job]) -> anyhow::Result<()> {
    let frames: Vec<FrameEntry> = jobs.iter().map(|j| frame_entry(j)).collect();
    let mut ts: Vec<usize> = jobs.iter().map(|j| j.timestep).collect();
    ts.sort_unstable();
    ts.dedup();
    let mut cs: Vec<usize> = jobs.iter().map(|j| j.camera_index).collect();
    cs.sort_unstable();
    cs.dedup();
    let first = jobs.first().map(|j| j.camera);
    let file = TransformsFile {
        camera_angle_x: first.map(|c| 2.0 * (c.width as f32 / (2.0 * c.fx)).atan()),
        camera_angle_y: first.map(|c| 2.0 * (c.height as f32 / (2.0 * c.fy)).atan()),
        fl_x: first.map(|c| c.fx),
        fl_y: first.map(|c| c.fy),
        cx: first.map(|c| c.cx),
        cy: first.map(|c| c.cy),
        w: first.map(|c| c.width),
        h: first.map(|c| c.height),
        timestep_indices: Some(ts),
        camera_indices: Some(cs),
        frames,
    };
    let text = serde_json::to_string_pretty(&file)?;
    std::fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))
}

fn frame_entry(j: &Job) -> FrameEntry {
    let c = j.camera;
    FrameEntry {
        file_path: image_rel(j.timestep, j.camera_index),
        fg_mask_path: Some(mask_rel(j.timestep, j.camera_index)),
        transform_matrix: matrix_rows(c.c2w_opengl()),
        fl_x: Some(c.fx),
        fl_y: Some(c.fy),
        cx: Some(c.cx),
        cy: Some(c.cy),
        w: Some(c.width),
        h: Some(c.height),
        camera_angle_x: Some(2.0 * (c.width as f32 / (2.0 * c.fx)).atan()),
        camera_angle_y: Some(2.0 * (c.height as f32 / (2.0 * c.fy)).atan()),
        timestep_index: j.timestep,
        camera_index: Some(j.camera_index),
        flame_param_path: Some(flame_param_rel(j.timestep)),
        timestep_index_original: Some(j.timestep),
        timestep_id: Some(format!("frame_{:05}", j.timestep)),
        camera_id: Some(format!("procedural_{:02}", j.camera_index)),
    }
}

/// `capture.json`: how the subject was made (the head model, seed, style or scan, splits, back-view azimuths).
fn write_metadata(
    out_dir: &Path,
    cfg: &CaptureConfig,
    s: &CaptureSummary,
    back: &[Camera],
    extra: serde_json::Value,
) -> anyhow::Result<()> {
    let mut meta = serde_json::json!({
        "generator": "avatarback capture",
        "config": cfg,
        "width": s.width,
        "height": s.height,
        "timesteps": s.timesteps,
        "train_timesteps": (0..cfg.timesteps - cfg.test_timesteps).collect::<Vec<_>>(),
        "test_timesteps": (cfg.timesteps - cfg.test_timesteps..cfg.timesteps).collect::<Vec<_>>(),
        "validation_camera": rig::VALIDATION_CAMERA,
        "back_camera_indices": (rig::FRONT_CAMERAS..rig::FRONT_CAMERAS + back.len()).collect::<Vec<_>>(),
        "back_azimuths_deg": rig::back_azimuths(back.len()),
        "triangles": s.triangles,
    });
    if let (Some(m), serde_json::Value::Object(e)) = (meta.as_object_mut(), extra) {
        m.extend(e);
    }
    let path = out_dir.join("capture.json");
    std::fs::write(&path, serde_json::to_string_pretty(&meta)?)
        .with_context(|| format!("cannot write {}", path.display()))
}
