//! The shape and expression components of the procedural head: analytic displacement fields (head length, jaw
//! width, …; mouth open, smile, brows, …) sampled at every template vertex into component-major blendshapes.

use glam::Vec3;

use super::shaping::{bump, smoothstep};
use super::skinning::jaw_field;
use super::Landmarks;

/// Displacement of component `k` of the shape space at skin point `p` with normal `n`.
pub(super) fn shape_field(k: usize, p: Vec3, n: Vec3, lm: &Landmarks) -> Vec3 {
    let sx = p.x.signum();
    let not_neck = smoothstep(-0.13, -0.09, p.y);
    match k {
        0 => Vec3::new(0.0, 0.0, 0.12 * p.z.min(0.0) * smoothstep(-0.10, -0.05, p.y)),
        1 => {
            let region = smoothstep(-0.015, -0.055, p.y) * smoothstep(-0.03, 0.0, p.z) * not_neck;
            Vec3::new(0.15 * p.x * region, 0.0, 0.0)
        }
        2 => Vec3::new(0.08 * p.x * smoothstep(-0.03, 0.02, p.y), 0.0, 0.0),
        3 => (p - Vec3::new(0.0, -0.004, 0.084)) * 0.3 * bump(p, Vec3::new(0.0, -0.008, 0.100), 0.013),
        4 => {
            let below = smoothstep(lm.mouth_y - 0.004, lm.mouth_y - 0.03, p.y) * smoothstep(-0.01, 0.03, p.z);
            Vec3::new(0.0, -0.008 * below * not_neck, 0.0)
        }
        5 => n * 0.005 * bump(p, Vec3::new(0.045 * sx, -0.030, 0.055), 0.02),
        6 => {
            let band = bump(Vec3::new(0.0, p.y, p.z), Vec3::new(0.0, 0.041, 0.082), 0.009)
                * (1.0 - smoothstep(0.035, 0.055, p.x.abs()));
            Vec3::new(0.0, 0.0, 0.004 * band)
        }
        7 => Vec3::new(0.0, 0.08 * p.y.max(0.0) * smoothstep(0.0, 0.04, p.y), 0.0),
        _ => Vec3::ZERO,
    }
}

/// Displacement of component `k` of the expression space at skin point `p` with normal `n`.
pub(super) fn expr_field(k: usize, p: Vec3, n: Vec3, lm: &Landmarks) -> Vec3 {
    let sx = p.x.signum();
    let mouth = Vec3::new(0.0, lm.mouth_y, lm.mouth_z);
    let corner = Vec3::new(lm.mouth_half_width * sx, lm.mouth_y + 0.001, lm.mouth_z - 0.008);
    match k {
        0 => {
            let lower = jaw_field(p, lm) * bump(p, mouth - Vec3::Y * 0.02, 0.03);
            let upper = (1.0 - jaw_field(p, lm)) * bump(p, mouth + Vec3::Y * 0.004, 0.008);
            Vec3::new(0.0, -0.007 * lower + 0.0015 * upper, -0.001 * lower)
        }
        1 => {
            Vec3::new(0.003 * sx, 0.005, -0.003) * bump(p, corner, 0.011)
                + Vec3::new(0.0, 0.002, 0.001) * bump(p, Vec3::new(0.035 * sx, -0.02, 0.07), 0.015)
        }
        2 => {
            Vec3::new(0.0, 0.005, 0.0) * bump(p, Vec3::new(0.032 * sx, 0.043, 0.084), 0.015)
                + Vec3::new(0.0, 0.003, 0.0) * bump(p, Vec3::new(0.0, 0.062, 0.080), 0.025)
        }
        3 => Vec3::new(-0.002 * sx, -0.003, 0.001) * bump(p, Vec3::new(0.013 * sx, 0.040, 0.087), 0.010),
        4 => {
            Vec3::new(0.0, 0.0, 0.005) * bump(p, mouth, 0.012)
                + Vec3::new(-0.004 * sx, 0.0, 0.0) * bump(p, corner, 0.008)
        }
        5 => Vec3::new(0.0, -0.004, 0.0) * bump(p, corner, 0.010),
        6 => n * 0.005 * bump(p, Vec3::new(0.040 * sx, -0.035, 0.060), 0.016),
        7 => Vec3::new(0.0, 0.003, 0.0) * bump(p, Vec3::new(0.012 * sx, lm.mouth_y + 0.010, 0.088), 0.008),
        _ => Vec3::ZERO,
    }
}

type Field = fn(usize, Vec3, Vec3, &Landmarks) -> Vec3;

/// Component-major blendshapes [count][V·3]; eyeballs move rigidly with the field at their centre.
pub(super) fn blendshapes(
    positions: &[Vec3],
    normals: &[Vec3],
    eye_of: &dyn Fn(usize) -> Option<usize>,
    lm: &Landmarks,
    field: Field,
    count: usize,
) -> Vec<f32> {
    let v = positions.len();
    let mut out = vec![0.0f32; count * v * 3];
    for k in 0..count {
        let eye_disp = lm.eye_centres.map(|c| field(k, c, Vec3::Z, lm));
        for i in 0..v {
            let d = match eye_of(i) {
                Some(e) => eye_disp[e],
                None => field(k, positions[i], normals[i], lm),
            };
            out[k * v * 3 + i * 3..k * v * 3 + i * 3 + 3].copy_from_slice(&d.to_array());
        }
    }
    out
}
