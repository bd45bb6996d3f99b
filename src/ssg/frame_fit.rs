//! Finding the generator frame of a head model: the similarity `p_gen = s·(p − c)` that places a head model's
//! canonical face on a generator's mean head, for pairs (FLAME with PanoHead) whose frame is not documented.
//!
//! The generator at its mean latent w_avg is rendered from frontal orbit cameras; every pixel its mask covers is
//! back-projected at its expected depth, which gives a point cloud of the mean head's visible surface in the
//! generator frame. The head model's face and lips (its `Face`/`Lips` regions, hair-free in any generator) are then
//! registered to that cloud by trimmed iterative closest points with a closed-form scale-and-translation step: no
//! rotation, as [`GeneratorFrame`] has none (the adaptive alignment learns what is left). Only the face is matched,
//! because the generator's scalp is under hair the head model does not have.

use burn::prelude::*;
use glam::Vec3;

use crate::data::point_cloud::{bounds, nearest};
use crate::data::population::GeneratorFrame;
use crate::head::{HeadModel, Region};
use crate::prior::camera::orbit_label;
use crate::prior::renderer::rays_from_label;
use crate::prior::{Generator, NoiseMode, Sampling, SynthesisOptions};

/// Azimuths (degrees) and elevations (radians) of the cameras the mean head is rendered from: the face and its
/// sides, where the head model's face is.
const VIEWS: [(f32, f32); 9] = [
    (-50.0, 0.0),
    (-25.0, 0.0),
    (0.0, 0.0),
    (25.0, 0.0),
    (50.0, 0.0),
    (0.0, -0.25),
    (0.0, 0.25),
    (-25.0, 0.2),
    (25.0, 0.2),
];

/// Pixels whose mask is at least this are surface.
const MIN_MASK: f32 = 0.95;

/// Fraction of the closest correspondences kept in each direction.
const KEEP: f32 = 0.8;

/// The fitted frame and how well the face sits on the mean head.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct FrameFit {
    /// The similarity, in `[avatarback] frame`'s form.
    pub frame: GeneratorFrame,
    /// Root-mean-square distance of the kept face vertices to the mean head's surface, head-model units (metres).
    pub rms: f32,
    /// Face vertices matched.
    pub face_vertices: usize,
    /// Surface points of the mean head.
    pub surface_points: usize,
}

/// Fewest surface points or face vertices a fit accepts.
const MIN_POINTS: usize = 100;

/// Why no frame can be fitted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FrameFitError {
    /// The mean head covers (almost) no pixel of the frontal views.
    #[error("the generator's mean head covers only {0} pixels of its frontal views (is it a trained generator?)")]
    NoSurface(usize),
    /// The head model labels (almost) no face.
    #[error("the head model has only {0} vertices in its face and lips regions")]
    NoFace(usize),
    /// The fit did not converge to a finite, positive scale.
    #[error("the registration diverged (scale {0})")]
    Diverged(f32),
}

/// Fits the frame of `head` for `generator` (`iterations` ICP steps; 60 is ample).
pub fn fit_frame(
    generator: &Generator,
    head: &HeadModel,
    resolution: usize,
    iterations: usize,
) -> Result<FrameFit, FrameFitError> {
    let cloud = mean_head_surface(generator, head.device(), resolution);
    if cloud.len() < MIN_POINTS {
        return Err(FrameFitError::NoSurface(cloud.len()));
    }
    let face = face_vertices(head);
    if face.len() < MIN_POINTS {
        return Err(FrameFitError::NoFace(face.len()));
    }
    let (s, t, rms) = register_scale_translation(&face, &cloud, iterations);
    if !(s.is_finite() && s > 0.0 && t.is_finite()) {
        return Err(FrameFitError::Diverged(s));
    }
    Ok(FrameFit {
        frame: GeneratorFrame { scale: s, centre: (-t / s).to_array() },
        rms: rms / s,
        face_vertices: face.len(),
        surface_points: cloud.len(),
    })
}

/// The mean head's visible surface from `VIEWS`, generator frame, at neural rendering resolution `resolution`.
pub fn mean_head_surface(generator: &Generator, device: &Device, resolution: usize) -> Vec<Vec3> {
    let settings = &generator.settings;
    let (pivot, radius) = (Vec3::from(settings.avg_camera_pivot), settings.avg_camera_radius);
    let z = Tensor::<2>::zeros([1, generator.arch.z_dim], device);
    let front = label_tensor(&orbit_label(0.0, 0.0, pivot, radius), device);
    let ws = generator.mapping(z.clone(), front, 0.0, None);
    let opts = SynthesisOptions {
        noise: NoiseMode::Const,
        sampling: Sampling::Deterministic,
        neural_rendering_resolution: Some(resolution),
        return_planes: false,
        seed: 0,
    };
    let planes = generator.planes(ws.clone(), opts.noise);
    let mut points = Vec::new();
    for (azimuth, elevation) in VIEWS {
        let label = label_tensor(&orbit_label(azimuth.to_radians(), elevation, pivot, radius), device);
        let label = generator.adapt_camera(z.clone(), label, 0.0, None);
        let host_label = label.clone().try_into_vec_as::<f32>().expect("f32 label");
        let out = generator.render_planes(planes.clone(), ws.clone(), label, &opts);
        let depth = out.image_depth.try_into_vec_as::<f32>().expect("f32 depth");
        let mask = out.image_mask.try_into_vec_as::<f32>().expect("f32 mask");
        let rays = rays_from_label(&host_label, resolution);
        for (i, (&d, &m)) in depth.iter().zip(&mask).enumerate() {
            if m >= MIN_MASK && d.is_finite() {
                points.push(Vec3::from(rays.origins[i]) + Vec3::from(rays.dirs[i]) * d);
            }
        }
    }
    points
}

/// The canonical (template) vertices of the head model's face and lips.
pub fn face_vertices(head: &HeadModel) -> Vec<Vec3> {
    let template = &head.arrays().v_template;
    let mut used = vec![false; template.len()];
    for (face, region) in head.faces().iter().zip(head.face_regions()) {
        if matches!(region, Region::Face | Region::Lips) {
            face.iter().for_each(|&v| used[v as usize] = true);
        }
    }
    template.iter().zip(used).filter(|(_, u)| *u).map(|(p, _)| Vec3::from(*p)).collect()
}

/// Trimmed ICP for `q = s·p + t` from `source` onto `target`: (s, t, RMS of the kept source distances, target
/// units). Starts from matching widths and the most forward points (the nose tips); each step pairs every source
/// point with its nearest target point and every target point in front of the source's box with its nearest source
/// point, keeps the closest `KEEP` of each, and solves for s and t in closed form.
pub fn register_scale_translation(source: &[Vec3], target: &[Vec3], iterations: usize) -> (f32, Vec3, f32) {
    let width = |pts: &[Vec3]| {
        let (lo, hi) = bounds(pts);
        (hi.x - lo.x).max(f32::EPSILON)
    };
    let mut s = width(target) / width(source) * 0.8;
    let front =
        |pts: &[Vec3]| pts.iter().copied().fold(Vec3::splat(f32::NEG_INFINITY), |a, p| if p.z > a.z { p } else { a });
    let mut t = front(target) - front(source) * s;
    let mut rms = f32::INFINITY;
    for _ in 0..iterations.max(1) {
        let moved: Vec<Vec3> = source.iter().map(|&p| p * s + t).collect();
        let mut pairs: Vec<(Vec3, Vec3)> = Vec::new();
        let forward = trimmed(moved.iter().enumerate().map(|(i, &q)| (i, nearest(target, q))).collect());
        rms = (forward.iter().map(|(_, (_, d2))| d2).sum::<f32>() / forward.len().max(1) as f32).sqrt();
        pairs.extend(forward.iter().map(|&(i, (j, _))| (source[i], target[j])));
        let (lo, hi) = bounds(&moved);
        let inside: Vec<(usize, (usize, f32))> = target
            .iter()
            .enumerate()
            .filter(|(_, g)| g.x >= lo.x && g.x <= hi.x && g.y >= lo.y && g.y <= hi.y && g.z >= lo.z)
            .map(|(j, &g)| (j, nearest(&moved, g)))
            .collect();
        pairs.extend(trimmed(inside).iter().map(|&(j, (i, _))| (source[i], target[j])));
        (s, t) = solve_scale_translation(&pairs);
    }
    (s, t, rms)
}

/// The closest `KEEP` of (index, (nearest, squared distance)) correspondences.
fn trimmed(mut pairs: Vec<(usize, (usize, f32))>) -> Vec<(usize, (usize, f32))> {
    pairs.sort_by(|a, b| a.1 .1.total_cmp(&b.1 .1));
    pairs.truncate(((pairs.len() as f32 * KEEP).ceil() as usize).max(1).min(pairs.len()));
    pairs
}

/// Least-squares s, t of `s·p + t ≈ q` over the pairs (p, q).
fn solve_scale_translation(pairs: &[(Vec3, Vec3)]) -> (f32, Vec3) {
    let n = pairs.len().max(1) as f32;
    let pm = pairs.iter().map(|p| p.0).sum::<Vec3>() / n;
    let qm = pairs.iter().map(|p| p.1).sum::<Vec3>() / n;
    let num: f32 = pairs.iter().map(|(p, q)| (*p - pm).dot(*q - qm)).sum();
    let den: f32 = pairs.iter().map(|(p, _)| (*p - pm).length_squared()).sum();
    let s = num / den.max(f32::MIN_POSITIVE);
    (s, qm - pm * s)
}

fn label_tensor(label: &[f32; 25], device: &Device) -> Tensor<2> {
    Tensor::from_data(TensorData::new(label.to_vec(), [1, 25]), device)
}
