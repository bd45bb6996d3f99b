//! Which generator cameras a subject is rendered from: PanoHead's LookAt convention around the pivot, yaw covering
//! the full 360° in stratified steps, pitch jittered.
//!
//! View k of V has yaw 2π(k + u)/V with u uniform in \[0, 1) (every subject sees every sector, at different
//! angles), and a pitch offset drawn from a normal of `pitch_std` radians clipped to ±`pitch_max` (PanoHead's
//! sampler convention: positive looks from below). Labels use PanoHead's radius and normalised focal length.

use glam::Vec3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::prior::camera::{sampler_label, PANOHEAD_RADIUS};
use crate::prior::weights::gaussian;

/// How each subject's views are drawn.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ViewSpec {
    /// Views per subject (yaw strata).
    pub views_per_subject: usize,
    /// Standard deviation of the pitch offset, radians.
    pub pitch_std: f32,
    /// Largest pitch offset, radians.
    pub pitch_max: f32,
    /// Camera distance from the pivot, generator units.
    pub radius: f32,
}

impl Default for ViewSpec {
    fn default() -> Self {
        Self { views_per_subject: 24, pitch_std: 0.15, pitch_max: 0.35, radius: PANOHEAD_RADIUS }
    }
}

/// One camera: yaw and pitch offset (radians) and its 25-value label.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct View {
    /// Yaw, 0 = front, π = back.
    pub yaw: f32,
    /// Pitch offset in PanoHead's sampler convention.
    pub pitch: f32,
    /// The label (cam2world row-major, then normalised intrinsics).
    pub label: [f32; 25],
}

impl ViewSpec {
    /// The views of subject `seed`.
    pub fn views(&self, seed: u64) -> Vec<View> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x71e3_5eed_0f0f);
        let n = self.views_per_subject.max(1);
        (0..n)
            .map(|k| {
                let yaw = std::f32::consts::TAU * (k as f32 + rng.random::<f32>()) / n as f32;
                let pitch = (gaussian(&mut rng) * self.pitch_std).clamp(-self.pitch_max, self.pitch_max);
                View::new(yaw, pitch, self.radius)
            })
            .collect()
    }
}

impl View {
    /// The camera at `yaw`, `pitch` and `radius` around the origin.
    pub fn new(yaw: f32, pitch: f32, radius: f32) -> Self {
        Self { yaw, pitch, label: sampler_label(yaw, pitch, Vec3::ZERO, radius) }
    }
}
