//! The camera of each animation frame: a fixed camera from a JSON file, one of the run's dataset cameras, or an
//! orbit around the head.
//!
//! The orbit is the turntable's (`avatar::evaluate`): level with the head centre, at the run's turntable distance,
//! starting in front of the face (+z) and turning towards +x by the given degrees per frame; its focal length is
//! the turntable's scaled by the image height, so the head fills the frame alike at any size. Fixed cameras keep
//! their own image size unless a resolution is asked for, in which case the intrinsics are scaled per axis.

use std::path::{Path, PathBuf};

use glam::Vec3;

use crate::avatar::config::EvalConfig;
use crate::cli::render::read_camera_file;
use crate::data::dataset::{Dataset, Split};
use crate::error::input_error;
use crate::splat::Camera;

/// Which camera the user asked for.
#[derive(Debug, Clone, PartialEq)]
pub enum CameraChoice {
    /// A camera JSON file (one transforms.json frame, as `avatarback render` takes).
    File(PathBuf),
    /// An orbit around the head, this many degrees per frame.
    Orbit(f32),
    /// The camera with this index in the run's dataset.
    Dataset(usize),
}

/// The camera of every frame.
#[derive(Debug, Clone)]
pub enum CameraPath {
    /// The same camera for every frame.
    Fixed(Camera),
    /// The turntable orbit around `centre`.
    Orbit {
        /// The point looked at (the head centre at the first frame).
        centre: Vec3,
        /// Distance from the centre (metres).
        distance: f32,
        /// Focal length in pixels.
        focal: f32,
        /// Image width and height.
        size: (u32, u32),
        /// Azimuth step per frame (degrees).
        degrees_per_frame: f32,
    },
}

impl CameraPath {
    /// Resolves `choice`: `data_dir` is the run's dataset, `turntable` the run's turntable settings, `centre` the
    /// head centre, `resolution` the requested image size (orbit default: the turntable's, square).
    pub fn resolve(
        choice: &CameraChoice,
        data_dir: &Path,
        turntable: &EvalConfig,
        centre: Vec3,
        resolution: Option<(u32, u32)>,
    ) -> anyhow::Result<Self> {
        match choice {
            CameraChoice::File(path) => Ok(Self::Fixed(resized(read_camera_file(path)?.0, resolution))),
            CameraChoice::Dataset(index) => Ok(Self::Fixed(resized(dataset_camera(data_dir, *index)?, resolution))),
            CameraChoice::Orbit(step) => {
                let side = turntable.turntable_resolution.max(1);
                let size = resolution.unwrap_or((side, side));
                Ok(Self::Orbit {
                    centre,
                    distance: turntable.turntable_distance,
                    focal: turntable.turntable_focal * size.1 as f32 / side as f32,
                    size,
                    degrees_per_frame: *step,
                })
            }
        }
    }

    /// The camera of frame `i`.
    pub fn camera(&self, i: usize) -> Camera {
        match self {
            Self::Fixed(c) => *c,
            Self::Orbit { centre, distance, focal, size, degrees_per_frame } => {
                let a = (degrees_per_frame * i as f32).to_radians();
                let eye = *centre + *distance * Vec3::new(a.sin(), 0.0, a.cos());
                Camera::look_at(eye, *centre, Vec3::Y, size.0, size.1, *focal, *focal)
            }
        }
    }

    /// Image width and height.
    pub fn size(&self) -> (u32, u32) {
        match self {
            Self::Fixed(c) => (c.width, c.height),
            Self::Orbit { size, .. } => *size,
        }
    }

    /// A short description for the summary file.
    pub fn describe(&self) -> String {
        match self {
            Self::Fixed(c) => format!("fixed camera at {:?}", c.center().to_array()),
            Self::Orbit { degrees_per_frame, distance, .. } => {
                format!("orbit of {degrees_per_frame} degrees per frame at {distance} m")
            }
        }
    }
}

/// `camera` with its image resized to `resolution` (intrinsics scaled per axis); unchanged when `None`.
fn resized(camera: Camera, resolution: Option<(u32, u32)>) -> Camera {
    let Some((w, h)) = resolution else { return camera };
    let (sx, sy) = (w as f32 / camera.width as f32, h as f32 / camera.height as f32);
    Camera {
        width: w,
        height: h,
        fx: camera.fx * sx,
        fy: camera.fy * sy,
        cx: camera.cx * sx,
        cy: camera.cy * sy,
        ..camera
    }
}

/// The first camera with index `index` in the dataset's train, val or test split.
fn dataset_camera(data_dir: &Path, index: usize) -> anyhow::Result<Camera> {
    let mut known = Vec::new();
    for split in [Split::Train, Split::Val, Split::Test] {
        if !data_dir.join(split.file_name()).is_file() {
            continue;
        }
        let ds = Dataset::open(data_dir, split)?;
        if let Some(frame) = ds.frames.iter().find(|f| f.camera_index == index) {
            return Ok(frame.camera);
        }
        known.extend(ds.camera_indices());
    }
    known.sort_unstable();
    known.dedup();
    let list = known.iter().map(ToString::to_string).collect::<Vec<_>>().join(", ");
    Err(input_error("--dataset-camera", format!("camera {index} is not in {} (cameras: {list})", data_dir.display())))
}
