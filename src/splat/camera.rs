//! Pinhole cameras in the renderer's convention.
//!
//! The renderer works in OpenCV camera axes (x right, y down, z forward) with pixel intrinsics and pixel centres at
//! (col + 0.5, row + 0.5). Datasets in the transforms.json layout (GaussianAvatars, VHAP, nerfstudio) store
//! camera-to-world matrices in OpenGL axes (y up, z backward); [`Camera::from_c2w_opengl`] converts them.

use glam::{Mat3, Mat4, Vec3, Vec4};

/// A pinhole camera: image size, pixel intrinsics and the world-to-camera transform in OpenCV axes.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Camera {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Horizontal focal length in pixels.
    pub fx: f32,
    /// Vertical focal length in pixels.
    pub fy: f32,
    /// Principal point x in pixels (pixel centres at col + 0.5).
    pub cx: f32,
    /// Principal point y in pixels (pixel centres at row + 0.5).
    pub cy: f32,
    /// World to camera, OpenCV axes; the last row is (0, 0, 0, 1).
    pub world_to_camera: Mat4,
}

/// Flips y and z: OpenGL camera axes to OpenCV camera axes (and back).
const GL_TO_CV: Mat4 = Mat4::from_cols(
    Vec4::new(1.0, 0.0, 0.0, 0.0),
    Vec4::new(0.0, -1.0, 0.0, 0.0),
    Vec4::new(0.0, 0.0, -1.0, 0.0),
    Vec4::new(0.0, 0.0, 0.0, 1.0),
);

impl Camera {
    /// A camera from a camera-to-world matrix in OpenGL axes, as stored in transforms.json frames.
    /// Returns `None` when the matrix is not invertible.
    pub fn from_c2w_opengl(c2w: Mat4, width: u32, height: u32, fx: f32, fy: f32, cx: f32, cy: f32) -> Option<Self> {
        let c2w_cv = c2w * GL_TO_CV;
        let det = c2w_cv.determinant();
        if !det.is_finite() || det.abs() < 1e-12 {
            return None;
        }
        Some(Self { width, height, fx, fy, cx, cy, world_to_camera: c2w_cv.inverse() })
    }

    /// The camera-to-world matrix in OpenGL axes (the inverse of [`Camera::from_c2w_opengl`]).
    pub fn c2w_opengl(&self) -> Mat4 {
        self.world_to_camera.inverse() * GL_TO_CV
    }

    /// A camera at `eye` looking at `target` with the world `up` direction, in OpenCV axes.
    pub fn look_at(eye: Vec3, target: Vec3, up: Vec3, width: u32, height: u32, fx: f32, fy: f32) -> Self {
        let z = (target - eye).normalize();
        let x = z.cross(up).normalize();
        let y = z.cross(x);
        let rot = Mat3::from_cols(x, y, z).transpose();
        let t = -(rot * eye);
        let world_to_camera =
            Mat4::from_cols(rot.x_axis.extend(0.0), rot.y_axis.extend(0.0), rot.z_axis.extend(0.0), t.extend(1.0));
        Self { width, height, fx, fy, cx: width as f32 / 2.0, cy: height as f32 / 2.0, world_to_camera }
    }

    /// The camera centre in world coordinates.
    pub fn center(&self) -> Vec3 {
        self.world_to_camera.inverse().w_axis.truncate()
    }

    /// The 3×3 world-to-camera rotation.
    pub fn rotation(&self) -> Mat3 {
        Mat3::from_mat4(self.world_to_camera)
    }

    /// The world-to-camera translation.
    pub fn translation(&self) -> Vec3 {
        self.world_to_camera.w_axis.truncate()
    }

    /// The same camera with its image (and intrinsics) scaled by `factor`.
    pub fn scaled(&self, factor: f32) -> Self {
        let width = ((self.width as f32 * factor).round() as u32).max(1);
        let height = ((self.height as f32 * factor).round() as u32).max(1);
        let sx = width as f32 / self.width as f32;
        let sy = height as f32 / self.height as f32;
        Self { width, height, fx: self.fx * sx, fy: self.fy * sy, cx: self.cx * sx, cy: self.cy * sy, ..*self }
    }
}

/// One camera as a transforms.json frame stores it: image size, pixel intrinsics and the camera-to-world matrix in
/// OpenGL axes. Extra keys (file paths, indices) are ignored here.
#[derive(Debug, Clone, serde::Deserialize, serde::Serialize)]
pub struct FrameCamera {
    /// Image width in pixels.
    pub w: u32,
    /// Image height in pixels.
    pub h: u32,
    /// Horizontal focal length in pixels.
    pub fl_x: f32,
    /// Vertical focal length in pixels.
    pub fl_y: f32,
    /// Principal point x in pixels.
    pub cx: f32,
    /// Principal point y in pixels.
    pub cy: f32,
    /// Camera-to-world matrix in OpenGL axes, row-major (`transform_matrix[row][col]`) as in the file.
    pub transform_matrix: [[f32; 4]; 4],
}

/// What is wrong with a camera frame.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum CameraError {
    /// Zero width or height.
    #[error("image size {w}x{h} is empty")]
    EmptyImage {
        /// Width in pixels.
        w: u32,
        /// Height in pixels.
        h: u32,
    },
    /// Non-finite or non-positive focal lengths, or a non-finite principal point.
    #[error("bad intrinsics fl_x {} fl_y {} cx {} cy {}", .0[0], .0[1], .0[2], .0[3])]
    BadIntrinsics([f32; 4]),
    /// NaN or infinite matrix entries.
    #[error("transform_matrix has non-finite entries")]
    NonFiniteTransform,
    /// A matrix without an inverse.
    #[error("transform_matrix is not invertible")]
    SingularTransform,
}

impl FrameCamera {
    /// The renderer camera, or what is wrong with the frame.
    pub fn to_camera(&self) -> Result<Camera, CameraError> {
        if self.w == 0 || self.h == 0 {
            return Err(CameraError::EmptyImage { w: self.w, h: self.h });
        }
        let intrinsics = [self.fl_x, self.fl_y, self.cx, self.cy];
        if !intrinsics.iter().all(|v| v.is_finite()) || self.fl_x <= 0.0 || self.fl_y <= 0.0 {
            return Err(CameraError::BadIntrinsics(intrinsics));
        }
        let m = &self.transform_matrix;
        if !m.iter().flatten().all(|v| v.is_finite()) {
            return Err(CameraError::NonFiniteTransform);
        }
        // Rows in the file; glam wants columns.
        let c2w = Mat4::from_cols_array_2d(m).transpose();
        Camera::from_c2w_opengl(c2w, self.w, self.h, self.fl_x, self.fl_y, self.cx, self.cy)
            .ok_or(CameraError::SingularTransform)
    }

    /// The frame of a renderer camera.
    pub fn from_camera(cam: &Camera) -> Self {
        let m = cam.c2w_opengl().transpose().to_cols_array_2d();
        Self { w: cam.width, h: cam.height, fl_x: cam.fx, fl_y: cam.fy, cx: cam.cx, cy: cam.cy, transform_matrix: m }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn opengl_frame_round_trips() {
        let c2w = Mat4::from_cols_array_2d(&[
            [1.0, 0.0, 0.0, 0.0],
            [0.0, -1.0, 0.0, 0.0],
            [0.0, 0.0, -1.0, 0.0],
            [0.123, 0.456, -8.0, 1.0],
        ]);
        let cam = Camera::from_c2w_opengl(c2w, 123, 82, 61.5, 61.5, 61.5, 41.0).unwrap();
        // The gsplat fixture camera: identity rotation, translation -(0.123, 0.456, -8).
        let expect = Mat4::from_translation(-Vec3::new(0.123, 0.456, -8.0));
        assert!(cam.world_to_camera.abs_diff_eq(expect, 1e-6), "{:?}", cam.world_to_camera);
        assert!(cam.c2w_opengl().abs_diff_eq(c2w, 1e-6));
        assert!((cam.center() - Vec3::new(0.123, 0.456, -8.0)).length() < 1e-6);
    }

    #[test]
    fn look_at_puts_target_on_the_optical_axis() {
        let cam = Camera::look_at(Vec3::new(1.0, 0.5, 2.0), Vec3::ZERO, Vec3::Y, 64, 48, 50.0, 50.0);
        let t = cam.world_to_camera.transform_point3(Vec3::ZERO);
        assert!(t.x.abs() < 1e-5 && t.y.abs() < 1e-5 && t.z > 0.0, "{t:?}");
        // world up projects to image up (negative y in OpenCV).
        let up = cam.rotation() * Vec3::Y;
        assert!(up.y < 0.0);
    }

    #[test]
    fn singular_transform_is_rejected() {
        assert!(Camera::from_c2w_opengl(Mat4::ZERO, 10, 10, 1.0, 1.0, 5.0, 5.0).is_none());
    }
}
