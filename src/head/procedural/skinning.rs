//! Skinning and joints of the procedural head: the skinning weights (eyes rigid to their joints; skin blending
//! root → neck down the neck and neck → jaw below the mouth, with the seam rows forced to neck and jaw) and the
//! joint regressor, which averages vertex sets around each joint.

use glam::Vec3;

use super::seam::Seam;
use super::shaping::smoothstep;
use super::{Landmarks, NECK_BOTTOM};
use crate::head::lbs::NUM_JOINTS;

/// How much a skin point belongs to the lower jaw (0–1), ignoring the seam rows.
pub(super) fn jaw_field(p: Vec3, lm: &Landmarks) -> f32 {
    let in_mouth = 1.0 - smoothstep(lm.mouth_half_width - 0.002, lm.mouth_half_width + 0.012, p.x.abs());
    let rise = 0.026 + (0.004 - 0.026) * in_mouth;
    let below = smoothstep(-0.3, 0.7, (lm.mouth_y - p.y) / rise);
    let front = smoothstep(-0.012, 0.022, p.z);
    // Below the mandible's lower border (from the jaw angle back at z ≈ 0 down to the chin) is neck.
    let border = -0.058 - 0.045 * (p.z / 0.07).clamp(0.0, 1.0);
    let above_border = smoothstep(border - 0.010, border + 0.004, p.y);
    below * front * above_border
}

/// Skinning weights [V][5]: eyes rigid to their joints; skin blends root → neck down the neck and neck → jaw below
/// the mouth; the seam rows are forced to neck (upper lip) and jaw (lower lip).
pub(super) fn skinning_weights(
    positions: &[Vec3],
    seam: &Seam,
    eye_of: &dyn Fn(usize) -> Option<usize>,
    lm: &Landmarks,
) -> Vec<f32> {
    let mut w = vec![0.0f32; positions.len() * NUM_JOINTS];
    for (i, p) in positions.iter().enumerate() {
        let row = &mut w[i * NUM_JOINTS..(i + 1) * NUM_JOINTS];
        if let Some(k) = eye_of(i) {
            row[3 + k] = 1.0;
            continue;
        }
        let mut jaw = jaw_field(*p, lm);
        if seam.upper.contains(&(i as u32)) {
            jaw = 0.0;
        } else if seam.lower.contains(&(i as u32)) {
            jaw = 1.0;
        }
        let neck = smoothstep(-0.185, -0.10, p.y);
        row[2] = jaw;
        row[1] = (1.0 - jaw) * neck;
        row[0] = (1.0 - jaw) * (1.0 - neck);
    }
    w
}

/// Joint regressor [5][V]: each joint is the mean of a vertex set (neck base ring, a ring below the skull,
/// the two jaw hinges, each eyeball).
pub(super) fn joint_regressor(positions: &[Vec3], num_skin: usize, eyes: &[std::ops::Range<usize>; 2]) -> Vec<f32> {
    let v = positions.len();
    let skin = 0..num_skin;
    let root: Vec<usize> = skin.clone().filter(|&i| positions[i].y < NECK_BOTTOM + 0.02).collect();
    let neck: Vec<usize> = skin
        .clone()
        .filter(|&i| {
            let p = positions[i];
            p.x.abs() > 0.05 && (-0.06..-0.03).contains(&p.y) && (-0.035..0.005).contains(&p.z)
        })
        .collect();
    let jaw: Vec<usize> = skin
        .filter(|&i| {
            let p = positions[i];
            p.x.abs() > 0.055 && (-0.03..-0.01).contains(&p.y) && (0.0..0.03).contains(&p.z)
        })
        .collect();
    let sets: [Vec<usize>; 5] = [root, neck, jaw, eyes[0].clone().collect(), eyes[1].clone().collect()];
    let mut reg = vec![0.0f32; NUM_JOINTS * v];
    for (k, set) in sets.iter().enumerate() {
        assert!(!set.is_empty(), "procedural joint {k} has no vertices");
        for &i in set {
            reg[k * v + i] = 1.0 / set.len() as f32;
        }
    }
    reg
}
