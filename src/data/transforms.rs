//! The `transforms_*.json` files of the VHAP/GaussianAvatars (NeRF-style) dataset layout.
//!
//! Field names follow docs/avatar.md §5.2. Per-frame intrinsics (`fl_x`, `fl_y`, `cx`, `cy`, `w`, `h`) fall back to
//! the top-level values and finally to `camera_angle_x` with a centred principal point, as the GaussianAvatars
//! loader assumes. `transform_matrix` is camera-to-world in OpenGL axes, stored as four rows.

use serde::{Deserialize, Serialize};

use super::DatasetError;

/// One `transforms_*.json` file.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TransformsFile {
    /// Horizontal field of view (radians), when shared by all frames.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera_angle_x: Option<f32>,
    /// Vertical field of view (radians).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera_angle_y: Option<f32>,
    /// Shared horizontal focal length (pixels).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fl_x: Option<f32>,
    /// Shared vertical focal length (pixels); defaults to `fl_x`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fl_y: Option<f32>,
    /// Shared principal point x (pixels); defaults to w / 2.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cx: Option<f32>,
    /// Shared principal point y (pixels); defaults to h / 2.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cy: Option<f32>,
    /// Shared image width (pixels).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub w: Option<u32>,
    /// Shared image height (pixels).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub h: Option<u32>,
    /// All timestep indices of the file.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub timestep_indices: Option<Vec<usize>>,
    /// All camera indices of the file.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera_indices: Option<Vec<usize>>,
    /// The frames.
    pub frames: Vec<FrameEntry>,
}

/// One frame: an image of one camera at one timestep.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct FrameEntry {
    /// Image path relative to the JSON's folder ("images/00000_00.png").
    pub file_path: String,
    /// Foreground mask path ("fg_masks/00000_00.png").
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fg_mask_path: Option<String>,
    /// Camera-to-world, OpenGL axes, four rows.
    pub transform_matrix: [[f32; 4]; 4],
    /// Horizontal focal length (pixels); overrides the file's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fl_x: Option<f32>,
    /// Vertical focal length (pixels); overrides the file's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fl_y: Option<f32>,
    /// Principal point x (pixels); overrides the file's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cx: Option<f32>,
    /// Principal point y (pixels); overrides the file's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cy: Option<f32>,
    /// Image width (pixels); overrides the file's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub w: Option<u32>,
    /// Image height (pixels); overrides the file's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub h: Option<u32>,
    /// Horizontal field of view (radians), used for the focal length when no `fl_x` is given.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera_angle_x: Option<f32>,
    /// Vertical field of view (radians); not used to resolve the intrinsics.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera_angle_y: Option<f32>,
    /// Index of the timestep (re-based over the whole dataset).
    pub timestep_index: usize,
    /// Index of the camera (0–15 on NeRSemble; ours add 16+ for the back views).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera_index: Option<usize>,
    /// FLAME parameters of the timestep ("flame_param/00000.npz").
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub flame_param_path: Option<String>,
    /// Original timestep index before re-basing (VHAP, ignored).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub timestep_index_original: Option<usize>,
    /// Timestep id string (VHAP, ignored).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub timestep_id: Option<String>,
    /// Camera serial (VHAP, ignored).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera_id: Option<String>,
}

/// Resolved pinhole intrinsics of a frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Intrinsics {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Horizontal focal length in pixels.
    pub fx: f32,
    /// Vertical focal length in pixels.
    pub fy: f32,
    /// Principal point x in pixels.
    pub cx: f32,
    /// Principal point y in pixels.
    pub cy: f32,
}

impl TransformsFile {
    /// The intrinsics of `frame`, from its own fields, the file's shared fields or the field of view.
    /// `image_size` supplies w/h when neither level has them.
    pub fn intrinsics(&self, frame: &FrameEntry, image_size: Option<(u32, u32)>) -> Result<Intrinsics, DatasetError> {
        let width = frame.w.or(self.w).or(image_size.map(|s| s.0)).ok_or(DatasetError::MissingImageSize("w"))?;
        let height = frame.h.or(self.h).or(image_size.map(|s| s.1)).ok_or(DatasetError::MissingImageSize("h"))?;
        if width == 0 || height == 0 {
            return Err(DatasetError::EmptyImage { width, height });
        }
        let from_angle = frame.camera_angle_x.or(self.camera_angle_x).map(|a| width as f32 / (2.0 * (a / 2.0).tan()));
        let fx = frame.fl_x.or(self.fl_x).or(from_angle).ok_or(DatasetError::MissingFocalLength)?;
        let fy = frame.fl_y.or(self.fl_y).unwrap_or(fx);
        let cx = frame.cx.or(self.cx).unwrap_or(width as f32 / 2.0);
        let cy = frame.cy.or(self.cy).unwrap_or(height as f32 / 2.0);
        let all_finite = [fx, fy, cx, cy].iter().all(|v| v.is_finite());
        if !all_finite || fx <= 0.0 || fy <= 0.0 {
            return Err(DatasetError::InvalidIntrinsics { fx, fy, cx, cy });
        }
        Ok(Intrinsics { width, height, fx, fy, cx, cy })
    }
}

impl FrameEntry {
    /// The camera-to-world matrix as a glam matrix (the JSON stores rows).
    pub fn c2w(&self) -> glam::Mat4 {
        glam::Mat4::from_cols_array_2d(&self.transform_matrix).transpose()
    }
}

/// Rows of a glam matrix, for writing `transform_matrix`.
pub fn matrix_rows(m: glam::Mat4) -> [[f32; 4]; 4] {
    m.transpose().to_cols_array_2d()
}
