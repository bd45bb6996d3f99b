//! The procedural subject: a complete GaussianAvatars-layout dataset made from the built-in head.
//!
//! [`make_procedural_subject`] draws an appearance and an animation from the seed (identity, expressions, jaw,
//! head and eye motion over the timesteps), poses the built-in head model plus a hair shell with the head model's
//! own LBS, renders every timestep from the 16-camera frontal rig and the back views with the CPU rasteriser, and
//! writes images, masks, FLAME parameters and the transforms files: `train` = cameras ≠ 8 on the training
//! timesteps, `val` = camera 8 on them, `test` = all 16 cameras on the held-out (self-reenactment) timesteps,
//! `back` = azimuths 90°–270° on every timestep (evaluation only).

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use burn::prelude::*;
use glam::Vec3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use super::appearance::{hair_shell, material_of, shade, Appearance, Hairstyle, Material};
use super::flame_param::write_flame_params;
use super::raster;
use super::rig;
use super::transforms::{matrix_rows, FrameEntry, TransformsFile};
use crate::error::input_error;
use crate::head::arrays::vertex_normals;
use crate::head::procedural::{generated, ProceduralHead};
use crate::head::{vertices_to_host, FlameParams, HeadModel, ModelArrays};
use crate::splat::Camera;

/// Settings of a procedural capture.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct CaptureConfig {
    /// Seed of the appearance, identity and animation.
    pub seed: u64,
    /// Image size as a fraction of 802×550.
    pub scale: f32,
    /// Number of timesteps (training + held-out).
    pub timesteps: usize,
    /// How many of the last timesteps are held out for self-reenactment (the test split).
    pub test_timesteps: usize,
    /// Hairstyle; `None` draws one from the seed.
    pub hairstyle: Option<Hairstyle>,
    /// Number of back views (azimuths 90°–270°).
    pub back_views: usize,
    /// Samples per pixel along each axis; 0 picks 3 below scale 0.5 and 2 otherwise.
    pub supersample: u32,
    /// Show a progress bar.
    pub progress: bool,
}

impl Default for CaptureConfig {
    fn default() -> Self {
        Self {
            seed: 0,
            scale: 1.0,
            timesteps: 8,
            test_timesteps: 2,
            hairstyle: None,
            back_views: 8,
            supersample: 0,
            progress: false,
        }
    }
}

impl CaptureConfig {
    /// A small, fast capture for demos and tests (scale 0.25, 4 timesteps, 4 back views).
    pub fn small(seed: u64) -> Self {
        Self { seed, scale: 0.25, timesteps: 4, test_timesteps: 1, back_views: 4, ..Self::default() }
    }

    fn validate(&self) -> anyhow::Result<()> {
        if !(self.scale.is_finite() && self.scale > 0.0 && self.scale <= 4.0) {
            return Err(input_error("--scale", format!("must be in (0, 4], got {}", self.scale)));
        }
        if self.timesteps < 2 || self.timesteps > 10_000 {
            return Err(input_error("--timesteps", format!("must be between 2 and 10000, got {}", self.timesteps)));
        }
        if self.test_timesteps == 0 || self.test_timesteps >= self.timesteps {
            return Err(input_error(
                "--test-timesteps",
                format!("must be at least 1 and below --timesteps ({}), got {}", self.timesteps, self.test_timesteps),
            ));
        }
        Ok(())
    }

    fn samples(&self) -> u32 {
        match self.supersample {
            0 if self.scale < 0.5 => 3,
            0 => 2,
            s => s.min(8),
        }
    }
}

/// What a capture produced.
#[derive(Debug, Clone, serde::Serialize)]
pub struct CaptureSummary {
    pub out_dir: PathBuf,
    pub width: u32,
    pub height: u32,
    pub timesteps: usize,
    pub train_frames: usize,
    pub val_frames: usize,
    pub test_frames: usize,
    pub back_frames: usize,
    /// The hairstyle (procedural subjects).
    pub hairstyle: Option<Hairstyle>,
    /// Triangles rendered per view (head, eyes and hair shell).
    pub triangles: usize,
    pub seconds: f64,
}

/// One view to render.
struct Job {
    timestep: usize,
    camera_index: usize,
    camera: Camera,
}

/// Makes the procedural subject in `out_dir` (created if missing).
pub fn make_procedural_subject(cfg: &CaptureConfig, out_dir: &Path) -> anyhow::Result<CaptureSummary> {
    cfg.validate()?;
    let start = Instant::now();
    let head = generated();
    let look = Appearance::from_seed(cfg.seed, cfg.hairstyle);
    let (scene, materials) = capture_scene(head, look.hairstyle);
    let params = animate(cfg, &head.arrays);
    let posed = pose_all(&scene, &params)?;

    let render = |job: &Job| {
        let (pos, normals) = &posed[job.timestep];
        render_view(&job.camera, pos, normals, &scene, &materials, &look, head, cfg.samples())
    };
    let extra = serde_json::json!({ "head_model": "procedural", "hairstyle": look.hairstyle });
    let out = Subject { params: &params, num_vertices: head.arrays.num_vertices(), triangles: scene.num_faces() };
    let mut summary = write_subject(cfg, out_dir, &out, &render, extra)?;
    summary.hairstyle = Some(look.hairstyle);
    summary.seconds = start.elapsed().as_secs_f64();
    Ok(summary)
}

/// Captures a textured head scan (OBJ + MTL or binary glTF; +y up, facing +z): the procedural head model is
/// registered to it (similarity + shape, chamfer fit), the scan is mapped into the model's frame and rendered,
/// static, at every timestep from the same rig; the FLAME parameters carry the fitted shape.
pub fn make_scan_subject(cfg: &CaptureConfig, mesh: &Path, out_dir: &Path) -> anyhow::Result<CaptureSummary> {
    cfg.validate()?;
    let start = Instant::now();
    let scan = super::scan::load_scan(mesh)?;
    let device = Device::flex();
    let model = HeadModel::procedural(&device);
    let stride = (scan.positions.len() / 1500).max(1);
    let samples: Vec<Vec3> = scan.positions.iter().step_by(stride).copied().collect();
    let reg = super::register::register(&model, &samples, 80);
    let positions: Vec<Vec3> = scan.positions.iter().map(|p| reg.apply(*p)).collect();
    let flat: Vec<[f32; 3]> = positions.iter().map(|p| p.to_array()).collect();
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
    Ok(summary)
}

/// What [`write_subject`] needs besides the renderer.
struct Subject<'a> {
    params: &'a [FlameParams],
    num_vertices: usize,
    triangles: usize,
}

/// Renders every view with `render` and writes images, masks, parameters, transforms and `capture.json`.
fn write_subject(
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
    let bar = progress_bar(cfg.progress, jobs.len());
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

    let n_train = cfg.timesteps - cfg.test_timesteps;
    let split = |filter: &dyn Fn(&Job) -> bool| jobs.iter().filter(|j| filter(j)).collect::<Vec<_>>();
    let is_front = |j: &Job| j.camera_index < rig::FRONT_CAMERAS;
    let train = split(&|j| is_front(j) && j.timestep < n_train && j.camera_index != rig::VALIDATION_CAMERA);
    let val = split(&|j| is_front(j) && j.timestep < n_train && j.camera_index == rig::VALIDATION_CAMERA);
    let test = split(&|j| is_front(j) && j.timestep >= n_train);
    let back_jobs = split(&|j| !is_front(j));
    let all_front = split(&is_front);
    for (name, list) in [("train", &train), ("val", &val), ("test", &test), ("back", &back_jobs), ("", &all_front)] {
        let file = if name.is_empty() { "transforms.json".to_string() } else { format!("transforms_{name}.json") };
        write_transforms(&out_dir.join(file), list)?;
    }
    let (width, height) = rig::scaled_size(cfg.scale);
    let summary = CaptureSummary {
        out_dir: out_dir.to_path_buf(),
        width,
        height,
        timesteps: cfg.timesteps,
        train_frames: train.len(),
        val_frames: val.len(),
        test_frames: test.len(),
        back_frames: back_jobs.len(),
        hairstyle: None,
        triangles: subject.triangles,
        seconds: 0.0,
    };
    write_metadata(out_dir, cfg, &summary, &back, extra)?;
    Ok(summary)
}

/// Renders one view of a scan: texture albedo under a soft version of the studio light (scans carry baked light).
fn render_scan_view(
    camera: &Camera,
    pos: &[Vec3],
    normals: &[Vec3],
    scan: &super::scan::Scan,
    ss: u32,
) -> raster::RasterImage {
    let shader = |f: raster::Fragment| {
        let tri = scan.faces[f.face as usize];
        let n: Vec3 = (0..3).map(|k| normals[tri[k] as usize] * f.bary[k]).sum();
        let albedo = scan.albedo(f.face as usize, f.bary);
        let key = n.normalize_or_zero().dot(Vec3::new(0.45, 0.55, 0.8).normalize()).max(0.0);
        (albedo * (0.78 + 0.22 * key)).clamp(Vec3::ZERO, Vec3::ONE).to_array()
    };
    raster::render(camera, pos, &scan.faces, ss, [1.0; 3], &shader)
}

/// The rendered scene: the head model with a hair shell appended (same topology as the skin, same blend data,
/// so one forward pass poses both), and a material per face.
fn capture_scene(head: &ProceduralHead, style: Hairstyle) -> (ModelArrays, Vec<Material>) {
    let a = &head.arrays;
    let v = a.num_vertices();
    let ns = head.num_skin_vertices;
    let hair = hair_shell(head, style);
    let mut s = a.clone();
    s.name = format!("procedural + {} hair", style.name());
    s.v_template.extend(hair.iter().map(|p| p.to_array()));
    let extend_rows = |data: &[f32], rows: usize, per_vertex: usize| -> Vec<f32> {
        let stride = v * per_vertex;
        let mut out = Vec::with_capacity(rows * (v + ns) * per_vertex);
        for k in 0..rows {
            let row = &data[k * stride..(k + 1) * stride];
            out.extend_from_slice(row);
            out.extend_from_slice(&row[..ns * per_vertex]);
        }
        out
    };
    s.shapedirs = extend_rows(&a.shapedirs, a.n_shape, 3);
    s.exprdirs = extend_rows(&a.exprdirs, a.n_expr, 3);
    s.posedirs = extend_rows(&a.posedirs, crate::head::lbs::POSE_FEATURES, 3);
    s.j_regressor =
        a.j_regressor.chunks(v).flat_map(|row| row.iter().copied().chain(std::iter::repeat_n(0.0, ns))).collect();
    s.weights.extend_from_slice(&a.weights[..ns * crate::head::NUM_JOINTS]);
    // Hair faces sunk entirely under the skin are never visible: leave them out (the shell is only rendered).
    let origin = head.landmarks.ray_origin;
    let grows: Vec<bool> = (0..ns)
        .map(|i| (hair[i] - origin).length() - (Vec3::from(a.v_template[i]) - origin).length() > -0.001)
        .collect();
    let hair_faces: Vec<[u32; 3]> = a.faces[..head.num_skin_faces]
        .iter()
        .filter(|f| f.iter().any(|&i| grows[i as usize]))
        .map(|f| f.map(|i| i + v as u32))
        .collect();
    s.face_regions.extend(std::iter::repeat_n(crate::head::Region::Scalp, hair_faces.len()));
    s.faces.extend(hair_faces);
    let eye_of_face = |fi: usize| {
        let i = a.faces.get(fi)?[0] as usize;
        head.eye_vertex_ranges.iter().position(|r| r.contains(&i))
    };
    let materials = (0..s.num_faces())
        .map(|fi| {
            let is_hair = fi >= a.num_faces();
            material_of(s.face_regions[fi], is_hair, if is_hair { None } else { eye_of_face(fi) })
        })
        .collect();
    (s, materials)
}

/// Identity and per-timestep animation drawn from the seed.
fn animate(cfg: &CaptureConfig, a: &ModelArrays) -> Vec<FlameParams> {
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ 0xa11a);
    let shape: Vec<f32> = (0..a.n_shape).map(|_| rng.random_range(-1.0f32..1.0)).collect();
    let tau = std::f32::consts::TAU;
    let mut wave = |amp: f32| {
        let (f, ph) = (rng.random_range(0.6f32..1.6), rng.random_range(0.0..tau));
        move |u: f32| amp * (tau * f * u + ph).sin()
    };
    let expr_waves: Vec<_> =
        (0..a.n_expr).map(|k| wave([0.5, 1.0, 1.0][k.min(2)] * if k < 3 { 1.0 } else { 0.6 })).collect();
    let (jaw, yaw, pitch, roll, neck_x, neck_y) =
        (wave(1.0), wave(0.30), wave(0.12), wave(0.06), wave(0.08), wave(0.10));
    let (gaze_x, gaze_y, tx, ty) = (wave(0.12), wave(0.20), wave(0.006), wave(0.004));
    (0..cfg.timesteps)
        .map(|t| {
            let u = t as f32 / (cfg.timesteps - 1).max(1) as f32;
            let expr = expr_waves.iter().map(|w| w(u).max(0.0)).collect();
            let eyes = [gaze_x(u), gaze_y(u), 0.0, gaze_x(u), gaze_y(u), 0.0];
            FlameParams {
                shape: shape.clone(),
                expr,
                rotation: [pitch(u), yaw(u), roll(u)],
                neck_pose: [neck_x(u), neck_y(u), 0.0],
                jaw_pose: [0.14 * jaw(u).max(0.0), 0.0, 0.0],
                eyes_pose: eyes,
                translation: [tx(u), ty(u), 0.0],
                static_offset: Vec::new(),
                dynamic_offset: None,
            }
        })
        .collect()
}

/// Posed vertices and normals of the scene for every timestep (one batched forward pass on the CPU).
fn pose_all(scene: &ModelArrays, params: &[FlameParams]) -> anyhow::Result<Vec<(Vec<Vec3>, Vec<Vec3>)>> {
    let device = Device::flex();
    let model = HeadModel::from_arrays(scene.clone(), &device).map_err(anyhow::Error::msg)?;
    let refs: Vec<&FlameParams> = params.iter().collect();
    let hp = model.params_from_flame(&refs).map_err(anyhow::Error::msg)?;
    let verts = model.forward(&hp);
    let v = model.num_vertices();
    let mut out = Vec::with_capacity(params.len());
    for t in 0..params.len() {
        let pos: Vec<[f32; 3]> = vertices_to_host(verts.clone().slice(s![t..t + 1, .., ..]).reshape([1, v, 3]));
        let normals = vertex_normals(&pos, &scene.faces);
        out.push((pos.into_iter().map(Vec3::from).collect(), normals.into_iter().map(Vec3::from).collect()));
    }
    Ok(out)
}

fn make_jobs(timesteps: usize, front: &[Camera], back: &[Camera]) -> Vec<Job> {
    let mut jobs = Vec::new();
    for t in 0..timesteps {
        let cams = front.iter().chain(back).enumerate();
        jobs.extend(cams.map(|(c, cam)| Job { timestep: t, camera_index: c, camera: *cam }));
    }
    jobs
}

/// Renders one view of the posed scene.
#[allow(clippy::too_many_arguments)]
fn render_view(
    camera: &Camera,
    pos: &[Vec3],
    normals: &[Vec3],
    scene: &ModelArrays,
    materials: &[Material],
    look: &Appearance,
    head: &ProceduralHead,
    ss: u32,
) -> raster::RasterImage {
    let eye = camera.center();
    let rest = &scene.v_template;
    let shader = |f: raster::Fragment| {
        let tri = scene.faces[f.face as usize];
        let mut p = Vec3::ZERO;
        let mut n = Vec3::ZERO;
        let mut c = Vec3::ZERO;
        for k in 0..3 {
            let i = tri[k] as usize;
            p += pos[i] * f.bary[k];
            n += normals[i] * f.bary[k];
            c += Vec3::from(rest[i]) * f.bary[k];
        }
        let material = materials[f.face as usize];
        let albedo = look.albedo(material, c, &head.landmarks);
        shade(albedo, n.normalize_or_zero(), (eye - p).normalize_or_zero(), material).to_array()
    };
    raster::render(camera, pos, &scene.faces, ss, [1.0; 3], &shader)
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

fn progress_bar(show: bool, len: usize) -> indicatif::ProgressBar {
    if !show {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::new(len as u64);
    if let Ok(style) = indicatif::ProgressStyle::with_template("rendering {bar:40} {pos}/{len} views ({eta})") {
        bar.set_style(style);
    }
    bar
}
