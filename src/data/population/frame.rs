//! The similarity that places a head-model subject in the generator's canonical frame.
//!
//! The generator's world has +y up and the face looking along +z, like the head model, so the map is a uniform scale
//! and a translation: `p_gen = s·(p − c)`, with `c` the head-model point put at the generator's origin (the camera
//! pivot). For the built-in head, `c` sits on the mid-line at eye level between the front of the face and the back of
//! the skull, and `s` = 1.6 generator units per metre: from PanoHead's camera (radius 2.7, normalised focal 4.2647)
//! the frame spans ±0.198 m around `c`, which holds the crown with voluminous hair and the neck down to the collar, as
//! PanoHead's aligned crops hold a whole head; every part of a subject stays inside the tri-grid's cube
//! (|x|, |z| < 0.4 units with PanoHead's crop, |y| < 0.5).

use glam::{Mat4, Vec3};

use crate::prior::camera::camera_from_label;
use crate::splat::Camera;

/// A head-model → generator similarity.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct GeneratorFrame {
    /// Generator units per head-model metre.
    pub scale: f32,
    /// The head-model point mapped to the generator's origin.
    pub centre: [f32; 3],
}

impl GeneratorFrame {
    /// The frame of the built-in procedural head.
    pub const PROCEDURAL: GeneratorFrame = GeneratorFrame { scale: 1.6, centre: [0.0, 0.01, 0.0] };

    /// The 4×4 matrix of the similarity (head model → generator).
    pub fn matrix(&self) -> Mat4 {
        Mat4::from_scale(Vec3::splat(self.scale)) * Mat4::from_translation(-Vec3::from(self.centre))
    }

    /// Maps a head-model point into the generator frame.
    pub fn to_generator(&self, p: Vec3) -> Vec3 {
        (p - Vec3::from(self.centre)) * self.scale
    }

    /// Maps a generator point back to head-model coordinates.
    pub fn to_head(&self, q: Vec3) -> Vec3 {
        q / self.scale + Vec3::from(self.centre)
    }

    /// The pinhole camera of a generator label at `resolution`², as a camera of the head-model world (its
    /// world-to-camera includes the similarity; projection is unchanged by the uniform scale).
    pub fn camera_of_label(&self, label: &[f32; 25], resolution: u32) -> Option<Camera> {
        let mut camera = camera_from_label(label, resolution, resolution)?;
        camera.world_to_camera *= self.matrix();
        Some(camera)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::prior::camera::sampler_label;

    #[test]
    fn the_pivot_projects_to_the_image_centre_from_every_yaw() {
        let frame = GeneratorFrame::PROCEDURAL;
        for yaw in [0.0f32, 1.0, 2.5, 4.0] {
            let label = sampler_label(yaw, 0.1, Vec3::ZERO, 2.7);
            let cam = frame.camera_of_label(&label, 64).unwrap();
            let q = cam.world_to_camera.transform_point3(Vec3::from(frame.centre));
            let (u, v) = (cam.fx * q.x / q.z + cam.cx, cam.fy * q.y / q.z + cam.cy);
            assert!((u - 32.0).abs() < 1e-3 && (v - 32.0).abs() < 1e-3, "{u} {v}");
            // The camera sits 2.7 generator units = 2.7 / scale metres from the centre.
            assert!((q.z - 2.7).abs() < 1e-4, "{}", q.z);
        }
        let p = Vec3::new(0.05, -0.1, 0.08);
        assert!((frame.to_head(frame.to_generator(p)) - p).length() < 1e-6);
    }
}
