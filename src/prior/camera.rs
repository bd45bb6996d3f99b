//! PanoHead's camera conventions: the LookAt pose sampler, the normalised intrinsics, the 25-float label, and the
//! conversion to and from the pixel-intrinsics OpenCV [`Camera`] the rest of AvatarBack uses.
//!
//! A label is 16 floats of cam2world (row-major, OpenCV camera axes: x right, y down, z forward) and 9 floats of
//! intrinsics normalised by the image size ([[4.2647, 0, 0.5], [0, 4.2647, 0.5], [0, 0, 1]] for PanoHead). The LookAt
//! sampler places the camera at φ = arccos(1 − 2v/π), origin = (r sinφ cos(π − h), r cosφ, r sinφ sin(π − h)) about a
//! pivot and looks at it with world up +y; azimuth a maps to h = π/2 + a (a = 0 is the front, 180° the back).

use glam::{Mat4, Vec3, Vec4};

use crate::splat::Camera;

/// PanoHead's normalised focal length (both axes).
pub const PANOHEAD_FOCAL: f32 = 4.2647;
/// PanoHead's default camera radius.
pub const PANOHEAD_RADIUS: f32 = 2.7;

/// cam2world (OpenCV axes) looking from `origin` at `target`, world up +y (EG3D's `create_cam2world_matrix`).
pub fn cam2world_look_at(origin: Vec3, target: Vec3) -> Mat4 {
    let forward = (target - origin).normalize();
    let right = -Vec3::Y.cross(forward).normalize();
    let up = forward.cross(right).normalize();
    Mat4::from_cols(right.extend(0.0), up.extend(0.0), forward.extend(0.0), origin.extend(1.0))
}

/// `LookAtPoseSampler.sample(h, v, pivot, radius)` without noise: cam2world in OpenCV axes.
pub fn look_at_pose(h: f32, v: f32, pivot: Vec3, radius: f32) -> Mat4 {
    let v = v.clamp(1e-5, std::f32::consts::PI - 1e-5);
    let phi = (1.0 - 2.0 * v / std::f32::consts::PI).clamp(-1.0, 1.0).acos();
    let theta = std::f32::consts::PI - h;
    let origin =
        pivot + Vec3::new(radius * phi.sin() * theta.cos(), radius * phi.cos(), radius * phi.sin() * theta.sin());
    cam2world_look_at(origin, pivot)
}

/// The sampler's v for an elevation angle (radians, camera above the pivot for positive values).
pub fn v_from_elevation(elevation: f32) -> f32 {
    std::f32::consts::FRAC_PI_2 * (1.0 - elevation.sin())
}

/// cam2world of a camera at `azimuth` (0 = front) and `elevation` (radians) around `pivot`.
pub fn orbit_pose(azimuth: f32, elevation: f32, pivot: Vec3, radius: f32) -> Mat4 {
    look_at_pose(std::f32::consts::FRAC_PI_2 + azimuth, v_from_elevation(elevation), pivot, radius)
}

/// cam2world of PanoHead's own view convention: `LookAtPoseSampler.sample(π/2 + yaw, π/2 + pitch_offset, pivot,
/// radius)`. The vertical angle is `π/2 + pitch_offset`, so a positive offset moves the camera *below* the pivot's
/// horizon (the sampler's v grows downwards); this is the convention of PanoHead's scripts and of the reference vectors.
pub fn sampler_pose(yaw: f32, pitch_offset: f32, pivot: Vec3, radius: f32) -> Mat4 {
    look_at_pose(std::f32::consts::FRAC_PI_2 + yaw, std::f32::consts::FRAC_PI_2 + pitch_offset, pivot, radius)
}

/// The label of [`sampler_pose`] with PanoHead's intrinsics.
pub fn sampler_label(yaw: f32, pitch_offset: f32, pivot: Vec3, radius: f32) -> [f32; 25] {
    label(sampler_pose(yaw, pitch_offset, pivot, radius), panohead_intrinsics())
}

/// PanoHead's normalised intrinsics, row-major.
pub fn panohead_intrinsics() -> [f32; 9] {
    [PANOHEAD_FOCAL, 0.0, 0.5, 0.0, PANOHEAD_FOCAL, 0.5, 0.0, 0.0, 1.0]
}

/// The 25-float label of a cam2world and normalised intrinsics (row-major).
pub fn label(cam2world: Mat4, intrinsics: [f32; 9]) -> [f32; 25] {
    let mut out = [0.0; 25];
    out[..16].copy_from_slice(&cam2world.transpose().to_cols_array());
    out[16..].copy_from_slice(&intrinsics);
    out
}

/// The label of PanoHead's camera at `azimuth`, `elevation` (radians), default radius and focal.
pub fn orbit_label(azimuth: f32, elevation: f32, pivot: Vec3, radius: f32) -> [f32; 25] {
    label(orbit_pose(azimuth, elevation, pivot, radius), panohead_intrinsics())
}

/// The label of a pixel-intrinsics OpenCV camera, with its world mapped into the generator's frame by the similarity
/// `world_to_generator` (identity when the frames already agree).
pub fn label_from_camera(camera: &Camera, world_to_generator: Mat4) -> [f32; 25] {
    let c2w = world_to_generator * camera.world_to_camera.inverse();
    let (w, h) = (camera.width as f32, camera.height as f32);
    let k = [camera.fx / w, 0.0, camera.cx / w, 0.0, camera.fy / h, camera.cy / h, 0.0, 0.0, 1.0];
    label(normalise_rotation(c2w), k)
}

/// The OpenCV camera of a label at `width` × `height` pixels (inverse of [`label_from_camera`] with identity frames).
pub fn camera_from_label(label: &[f32; 25], width: u32, height: u32) -> Option<Camera> {
    let rows: [f32; 16] = label[..16].try_into().ok()?;
    let c2w = Mat4::from_cols_array(&rows).transpose();
    let det = c2w.determinant();
    if !det.is_finite() || det.abs() < 1e-12 {
        return None;
    }
    let (w, h) = (width as f32, height as f32);
    Some(Camera {
        width,
        height,
        fx: label[16] * w,
        fy: label[20] * h,
        cx: label[18] * w,
        cy: label[21] * h,
        world_to_camera: c2w.inverse(),
    })
}

/// Removes a uniform scale from the rotation part (a similarity frame change must not scale the camera axes).
fn normalise_rotation(m: Mat4) -> Mat4 {
    let cols = [m.x_axis, m.y_axis, m.z_axis].map(|c| {
        let v = c.truncate();
        let len = v.length();
        if len > 0.0 {
            (v / len).extend(0.0)
        } else {
            Vec4::ZERO
        }
    });
    Mat4::from_cols(cols[0], cols[1], cols[2], m.w_axis)
}
