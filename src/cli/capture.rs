//! `avatarback capture`: makes a procedural subject — a complete GaussianAvatars-layout dataset with back views.
//!
//! The built-in head model gets a seeded appearance and animation and is rendered from a NeRSemble-like 16-camera
//! frontal rig plus held-out back views (see `data::capture`). With `--mesh`, a textured head scan (OBJ+MTL or
//! binary glTF, +y up, facing +z) is captured instead, with the head model registered to it.

use std::path::PathBuf;

use crate::data::appearance::Hairstyle;
use crate::data::capture::{make_procedural_subject, make_scan_subject, CaptureConfig};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Output dataset folder (created; existing files are overwritten).
    #[arg(long)]
    pub out: PathBuf,
    /// Seed of the subject's appearance, identity and animation.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Image size as a fraction of 802×550.
    #[arg(long, default_value_t = 1.0)]
    pub scale: f32,
    /// Number of timesteps (training + held-out).
    #[arg(long, default_value_t = 8)]
    pub timesteps: usize,
    /// Held-out timesteps at the end (the self-reenactment test split).
    #[arg(long, default_value_t = 2)]
    pub test_timesteps: usize,
    /// Hairstyle (default: drawn from the seed).
    #[arg(long, value_enum)]
    pub hairstyle: Option<Hairstyle>,
    /// Number of back views at azimuths 90°–270°.
    #[arg(long, default_value_t = 8)]
    pub back_views: usize,
    /// Samples per pixel along each axis (0 = automatic).
    #[arg(long, default_value_t = 0)]
    pub supersample: u32,
    /// A textured head scan (OBJ+MTL or binary glTF) to capture instead of the procedural head.
    #[arg(long)]
    pub mesh: Option<PathBuf>,
}

/// Runs the capture and prints a summary.
pub fn run(args: Args) -> anyhow::Result<()> {
    let cfg = CaptureConfig {
        seed: args.seed,
        scale: args.scale,
        timesteps: args.timesteps,
        test_timesteps: args.test_timesteps,
        hairstyle: args.hairstyle,
        back_views: args.back_views,
        supersample: args.supersample,
        progress: true,
    };
    let s = match &args.mesh {
        Some(mesh) => make_scan_subject(&cfg, mesh, &args.out)?,
        None => make_procedural_subject(&cfg, &args.out)?,
    };
    println!(
        "wrote {}: {}x{} px, {} timesteps, {}, {} triangles; frames train {} / val {} / test {} / back {} in {:.1} s",
        s.out_dir.display(),
        s.width,
        s.height,
        s.timesteps,
        s.hairstyle.map(|h| format!("{} hair", h.name())).unwrap_or_else(|| "scan".into()),
        s.triangles,
        s.train_frames,
        s.val_frames,
        s.test_frames,
        s.back_frames,
        s.seconds
    );
    Ok(())
}
