//! The procedural subject: an appearance and an animation drawn from the seed, the built-in head plus a hair shell
//! posed with the head model's own LBS at every timestep, and each view shaded by material.

use std::path::Path;
use std::time::Instant;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::config::{CaptureConfig, CaptureSummary};
use super::jobs::Job;
use super::write::{write_subject, Subject};
use crate::data::appearance::Appearance;
use crate::data::population::PopulationSubject;
use crate::data::procedural_scene::ProceduralScene;
use crate::head::procedural::generated;
use crate::head::{FlameParams, ModelArrays};

/// Makes the procedural subject in `out_dir` (created if missing).
pub fn make_procedural_subject(cfg: &CaptureConfig, out_dir: &Path) -> anyhow::Result<CaptureSummary> {
    cfg.validate()?;
    let start = Instant::now();
    let head = generated();
    let (look, identity) = subject_of(cfg, &head.arrays);
    let scene = ProceduralScene::new(head, &look.hair_style);
    let scene = if cfg.torso { scene.with_torso() } else { scene };
    let mut params = animate(cfg, &head.arrays);
    if let Some(subject) = identity {
        for p in &mut params {
            p.shape.clone_from(&subject.params.shape);
            for (e, base) in p.expr.iter_mut().zip(&subject.params.expr) {
                *e += base;
            }
        }
    }
    let posed = scene.pose(&params)?;

    let render = |job: &Job| scene.render(&job.camera, &posed[job.timestep], &look, head, cfg.samples(), [1.0; 3]);
    let extra = serde_json::json!({
        "head_model": "procedural",
        "hairstyle": look.hair_style.style,
        "hair": look.hair_style,
        "population_seed": cfg.population_seed,
    });
    let out = Subject { params: &params, num_vertices: head.arrays.num_vertices(), triangles: scene.num_faces() };
    let mut summary = write_subject(cfg, out_dir, &out, &render, extra)?;
    summary.hairstyle = Some(look.hair_style.style);
    summary.seconds = start.elapsed().as_secs_f64();
    Ok(summary)
}

/// The appearance to capture, and the population subject when the capture is of one.
fn subject_of(cfg: &CaptureConfig, a: &ModelArrays) -> (Appearance, Option<PopulationSubject>) {
    match cfg.population_seed {
        Some(seed) => {
            let subject = PopulationSubject::sample(seed, a.n_shape, a.n_expr);
            let mut look = subject.appearance.clone();
            if let Some(style) = cfg.hairstyle {
                look.hair_style.style = style;
            }
            (look, Some(subject))
        }
        None => (Appearance::from_seed(cfg.seed, cfg.hairstyle), None),
    }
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
