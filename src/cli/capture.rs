//! `avatarback capture`: makes a procedural subject — a complete GaussianAvatars-layout dataset with back views.
//!
//! The built-in head model gets a seeded appearance and animation and is rendered from a NeRSemble-like 16-camera
//! frontal rig plus held-out back views (see `data::capture`). With `--mesh`, a textured head scan (OBJ+MTL or
//! binary glTF, +y up, facing +z) is captured instead, with the head model registered to it.

use std::path::{Path, PathBuf};

use crate::data::appearance::Hairstyle;
use crate::data::capture::{make_procedural_subject, make_scan_subject, CaptureConfig};
use crate::data::scan::TextureOptions;
use crate::error::input_error;
use crate::files::write_dir_atomically;

/// Arguments of `avatarback capture`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Output dataset folder. It is written complete or not at all (the capture goes to a temporary sibling folder
    /// that is renamed at the end). An existing capture there is replaced; any other non-empty folder is refused.
    #[arg(long)]
    pub out: PathBuf,
    /// Replace `--out` even when it is a non-empty folder that is not a capture.
    #[arg(long)]
    pub force: bool,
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
    /// Capture this population subject (appearance and identity; held-out seeds start at 1000000) instead of the
    /// one `--seed` draws; `--seed` still draws the animation.
    #[arg(long, conflicts_with = "mesh")]
    pub population_seed: Option<u64>,
    /// Number of back views at azimuths 90°–270°.
    #[arg(long, default_value_t = 8)]
    pub back_views: usize,
    /// Samples per pixel along each axis (0 = automatic).
    #[arg(long, default_value_t = 0)]
    pub supersample: u32,
    /// Give the procedural subject shoulders and an upper chest (a bust, as real captures and scans are).
    #[arg(long, conflicts_with = "mesh")]
    pub torso: bool,
    /// A textured head scan (OBJ+MTL or binary glTF) to capture instead of the procedural head.
    #[arg(long)]
    pub mesh: Option<PathBuf>,
    /// With --mesh: the scan's base-colour image (PNG or JPEG), for scans whose colour map is a separate file.
    #[arg(long, requires = "mesh")]
    pub texture: Option<PathBuf>,
    /// With --mesh: read the UVs' v axis the other way (default: v up for OBJ, v down for glTF).
    #[arg(long, requires = "mesh")]
    pub flip_v: bool,
}

/// Runs the capture and prints a summary.
pub fn run(args: Args) -> anyhow::Result<()> {
    let cfg = CaptureConfig {
        seed: args.seed,
        scale: args.scale,
        timesteps: args.timesteps,
        test_timesteps: args.test_timesteps,
        hairstyle: args.hairstyle,
        population_seed: args.population_seed,
        back_views: args.back_views,
        supersample: args.supersample,
        progress: true,
        torso: args.torso,
    };
    check_out_folder(&args.out, args.force)?;
    let mut s = write_dir_atomically(&args.out, |tmp| match &args.mesh {
        Some(mesh) => {
            let texture = TextureOptions { texture: args.texture.clone(), flip_v: args.flip_v };
            make_scan_subject(&cfg, mesh, &texture, tmp)
        }
        None => make_procedural_subject(&cfg, tmp),
    })?;
    s.out_dir = args.out.clone();
    for w in &s.warnings {
        eprintln!("warning: {w}");
    }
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

/// Refuses an `--out` that is a file, or a non-empty folder that is not a capture (unless `force`).
fn check_out_folder(out: &Path, force: bool) -> anyhow::Result<()> {
    if !out.exists() {
        return Ok(());
    }
    if !out.is_dir() {
        return Err(input_error(out, "exists and is not a folder"));
    }
    let empty = std::fs::read_dir(out).map_err(|e| input_error(out, e.to_string()))?.next().is_none();
    let capture = out.join("transforms_train.json").is_file();
    if empty || capture || force {
        Ok(())
    } else {
        Err(input_error(out, "is a non-empty folder that is not a capture; pass --force to replace it"))
    }
}
