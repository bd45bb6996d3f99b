//! `avatarback animate`: drive a trained avatar with FLAME parameters from elsewhere and write the frames.
//!
//! The data flow follows the submodules: [`motion`] reads the source (a dataset's `flame_param/` sequence, a stacked
//! GaussianAvatars `flame_param.npz`, or another run's avatar) into [`frame::MotionFrame`]s; [`retarget`] applies
//! them to the subject — as they are for a self-reenactment, with the rigid head pose re-anchored to the subject's
//! first frame for a cross-reenactment — and resamples them to the requested length; [`camera`] gives each frame
//! its camera (a JSON camera, a dataset camera, or an orbit); [`run`] poses and renders the avatar (or the baseline
//! and the final avatar side by side) frame by frame and hands each frame to [`sinks`], which streams it into
//! numbered PNGs, an animated GIF and, when `ffmpeg` is available, an MP4. Memory stays flat in the sequence length.

pub mod camera;
pub mod frame;
pub mod motion;
pub mod retarget;
pub mod run;
pub mod sinks;

pub use camera::CameraChoice;
pub use frame::{avatar_frames, pose_avatar, posed_vertices, MotionFrame};
pub use motion::{read_motion, Motion, MotionKind};
pub use retarget::Reenactment;
pub use run::{animate, AnimateOptions, AnimateSummary};
