//! The procedural subject: a complete GaussianAvatars-layout dataset made from the built-in head.
//!
//! [`make_procedural_subject`] draws an appearance and an animation from the seed (identity, expressions, jaw,
//! head and eye motion over the timesteps), poses the built-in head model plus a hair shell with the head model's
//! own LBS, renders every timestep from the 16-camera frontal rig and the back views with the CPU rasteriser, and
//! writes images, masks, FLAME parameters and the transforms files: `train` = cameras ≠ 8 on the training
//! timesteps, `val` = camera 8 on them, `test` = all 16 cameras on the held-out (self-reenactment) timesteps,
//! `back` = azimuths 90°–270° on every timestep (evaluation only).
//!
//! The work follows the data flow: `config` holds the settings and the summary of a capture, `jobs` the list of
//! views to render and its split into the transforms files, `write` renders every view and writes the dataset
//! files, and `procedural_subject` and `scan_subject` are the two entry points, which differ in the scene they
//! pose and render.

mod config;
mod jobs;
mod procedural_subject;
mod scan_subject;
mod write;

pub use config::{CaptureConfig, CaptureSummary};
pub use procedural_subject::make_procedural_subject;
pub use scan_subject::make_scan_subject;
