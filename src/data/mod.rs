//! Datasets and files: the VHAP/GaussianAvatars capture layout, NumPy archives, and the procedural capture.
//!
//! A dataset folder holds `transforms_{train,val,test}.json` (plus our `transforms_back.json`), `images/`,
//! `fg_masks/`, `flame_param/NNNNN.npz` and `canonical_flame_param.npz` (docs/avatar.md §5). [`dataset`] reads a
//! split with full validation, [`flame_param`] and [`npy`] handle the parameter archives, [`transforms`] the JSON
//! schema. [`capture`] makes a complete procedural subject — the built-in head with a procedural appearance,
//! rendered by the CPU mesh rasteriser in [`raster`] from a NeRSemble-like rig ([`rig`]) — in the same layout.

pub mod appearance;
pub mod capture;
pub mod dataset;
mod error;
pub mod flame_param;
pub mod hair;
pub mod npy;
pub mod point_cloud;
pub mod population;
pub mod procedural_scene;
pub mod raster;
pub mod register;
pub mod rig;
pub mod scan;
pub mod torso;
pub mod transforms;

pub use capture::{make_procedural_subject, make_scan_subject, CaptureConfig, CaptureSummary};
pub use dataset::{Dataset, Frame, FrameImage, Split};
pub use error::DatasetError;
pub use flame_param::{read_flame_params, write_flame_params};
