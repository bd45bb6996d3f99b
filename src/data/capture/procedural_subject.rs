//! The procedural subject: an appearance and an animation drawn from the seed, the built-in head plus a hair shell
//! posed with the head model's own LBS at every timestep, and each view shaded by material.

use std::path::Path;
use std::time::Instant;

use burn::prelude::*;
use glam::Vec3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::config::{CaptureConfig, CaptureSummary};
use super::jobs::Job;
use super::write::{write_subject, Subject};
use crate::data::appearance::{hair_shell, material_of, shade, Appearance, Hairstyle, Material};
use crate::data::raster;
use crate::head::arrays::vertex_normals;
use crate::head::procedural::{generated, ProceduralHead};
use crate::head::{vertices_to_host, FlameParams, HeadModel, ModelArrays};
use crate::splat::Camera;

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

/// The rendered scene: the head model with a hair shell appended (same topology as the skin, same blend data,
/// so one forward pass poses both), and a material per face.
fn capture_scene(head: &ProceduralHead, style: Hairstyle) -> (ModelArrays, Vec<Material>) {
    let a = &head.arrays;
    let v = a.num_vertices();
    let ns = head.num_skin_vertices;
    let hair = hair_shell(head, style);
    let mut s = a.clone();
    s.name = format!("procedural + {} hair", style.name());
    s.v_template.extend(hair.iter().map(glam::Vec3::to_array));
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
    let model = HeadModel::from_arrays(scene.clone(), &device)?;
    let refs: Vec<&FlameParams> = params.iter().collect();
    let hp = model.params_from_flame(&refs)?;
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
