//! `avatarback eval`: scores a finished run (its baseline and AvatarBack avatars) or another tool's 3DGS PLY the
//! way the papers do, and writes `metrics.json`, a Markdown and an HTML report with the figures beside them.
//!
//! Frontal fidelity: PSNR (both modes), SSIM and LPIPS on the novel-view camera and the held-out timesteps, over
//! whole images and inside the foreground mask ([`splits`], [`scores`]). Back of the head: the same scores per
//! azimuth against held-out ground truth where the capture has it, and distribution metrics of renders at
//! 90°–270° against reference back images ([`distribution`]). The tables' headline numbers follow a published
//! protocol ([`record::Protocol`]); every variant is recorded. [`views`] makes the extra renders, [`grid`] the
//! comparison figure, [`judge`] the VLM judge's packets, [`report`] the documents. The output folder is written atomically.

pub mod distribution;
pub mod grid;
pub mod judge;
pub mod record;
pub mod report;
pub mod scores;
pub mod splits;
pub mod variants;
pub mod views;

mod run;

pub use record::{EvalRecord, Protocol};
pub use run::{evaluate, EvalOptions};
