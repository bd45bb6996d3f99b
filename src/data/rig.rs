//! The capture rig: 16 NeRSemble-like frontal cameras and the held-out back views.
//!
//! NeRSemble films the face with 16 cameras spread over a ≈120° frontal arc in two rows; camera 8 is the front
//! centre and serves as the novel-view validation camera of the GaussianAvatars protocol. Our rig reproduces that
//! (azimuth 0 = looking at the face from +z, positive azimuth towards the subject's left, +x), plus back views at
//! azimuths 90°–270° (indices 16 and up) that real rigs lack. All cameras look at a point near the head centre
//! from about 1 m with one shared focal length, like the GA preprocessed data (802×550 at full scale).

use glam::Vec3;

use crate::splat::Camera;

/// Number of frontal cameras.
pub const FRONT_CAMERAS: usize = 16;
/// The validation (front-centre) camera.
pub const VALIDATION_CAMERA: usize = 8;
/// Full-scale image size of the GA preprocessed NeRSemble data.
pub const FULL_SIZE: (u32, u32) = (802, 550);
/// Full-scale focal length (pixels).
pub const FULL_FOCAL: f32 = 1500.0;
/// Camera distance from the look-at point (metres).
pub const DISTANCE: f32 = 1.0;
/// The point every camera looks at.
pub const LOOK_AT: Vec3 = Vec3::new(0.0, -0.03, 0.0);

/// Azimuth and elevation (degrees) of camera `index` of the frontal rig.
pub fn front_angles(index: usize) -> (f32, f32) {
    // Upper row: 0–7, eight azimuths over −60°…60°. Lower row: 8 is the front centre, 9–14 spread over the arc,
    // 15 a low centre camera looking up at the chin.
    const UPPER: [f32; 8] = [-60.0, -43.0, -26.0, -9.0, 9.0, 26.0, 43.0, 60.0];
    const LOWER: [f32; 7] = [-55.0, -37.0, -18.0, 18.0, 37.0, 55.0, 0.0];
    match index {
        0..=7 => (UPPER[index], 14.0),
        8 => (0.0, 0.0),
        9..=14 => (LOWER[index - 9], -2.0),
        _ => (LOWER[6], -14.0),
    }
}

/// Azimuths (degrees) of `count` back views evenly over 90°–270° inclusive.
pub fn back_azimuths(count: usize) -> Vec<f32> {
    match count {
        0 => Vec::new(),
        1 => vec![180.0],
        n => (0..n).map(|i| 90.0 + 180.0 * i as f32 / (n - 1) as f32).collect(),
    }
}

/// A camera at `azimuth`/`elevation` (degrees) around [`LOOK_AT`] with the image scaled by `scale`.
pub fn orbit_camera(azimuth_deg: f32, elevation_deg: f32, scale: f32) -> Camera {
    let (az, el) = (azimuth_deg.to_radians(), elevation_deg.to_radians());
    let dir = Vec3::new(az.sin() * el.cos(), el.sin(), az.cos() * el.cos());
    let (w, h) = scaled_size(scale);
    let f = FULL_FOCAL * w as f32 / FULL_SIZE.0 as f32;
    Camera::look_at(LOOK_AT + dir * DISTANCE, LOOK_AT, Vec3::Y, w, h, f, f)
}

/// The image size at `scale` (at least 8×8).
pub fn scaled_size(scale: f32) -> (u32, u32) {
    let s = scale.max(0.0);
    (((FULL_SIZE.0 as f32 * s).round() as u32).max(8), ((FULL_SIZE.1 as f32 * s).round() as u32).max(8))
}

/// The 16 frontal cameras.
pub fn front_rig(scale: f32) -> Vec<Camera> {
    (0..FRONT_CAMERAS).map(front_angles).map(|(a, e)| orbit_camera(a, e, scale)).collect()
}

/// The back views (elevation 5°).
pub fn back_rig(count: usize, scale: f32) -> Vec<Camera> {
    back_azimuths(count).into_iter().map(|a| orbit_camera(a, 5.0, scale)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn camera_8_is_front_centre_and_the_arc_spans_120_degrees() {
        let rig = front_rig(0.25);
        let c8 = rig[VALIDATION_CAMERA].center();
        assert!(c8.x.abs() < 1e-4 && c8.z > 0.9, "{c8}");
        let az: Vec<f32> = (0..FRONT_CAMERAS).map(|i| front_angles(i).0).collect();
        let span = az.iter().copied().fold(f32::MIN, f32::max) - az.iter().copied().fold(f32::MAX, f32::min);
        assert!((110.0..=130.0).contains(&span));
        assert!(back_azimuths(7).iter().all(|a| (90.0..=270.0).contains(a)));
    }
}
