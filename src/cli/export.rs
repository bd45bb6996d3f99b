//! `avatarback export`: a run's avatar as a GaussianAvatars folder, a posed INRIA 3DGS PLY, or the posed
//! head-model mesh as OBJ (formats documented in [`crate::export`]).

use std::path::PathBuf;

use crate::device::{open, Backend};
use crate::export::{export, ExportFormat, ExportOptions};
use crate::pipeline::run_avatar::Variant;

/// Arguments of `avatarback export`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The run folder (e.g. runs/demo).
    #[arg(long)]
    pub run: PathBuf,
    /// What to write.
    #[arg(long, value_enum)]
    pub format: ExportFormat,
    /// Output folder (gaussian-avatars) or file (ply, mesh; an existing folder gets point_cloud.ply / mesh.obj).
    #[arg(long)]
    pub out: PathBuf,
    /// Timestep to pose (ply, mesh).
    #[arg(long)]
    pub timestep: Option<usize>,
    /// A one-frame FLAME parameter file whose expression, jaw, eyes and neck to pose with (ply, mesh).
    #[arg(long)]
    pub expression: Option<PathBuf>,
    /// SH degree written, 0..3 (default: 3 for gaussian-avatars, the avatar's own for ply); missing bands are zero.
    #[arg(long)]
    pub sh_degree: Option<u32>,
    /// Which avatar to export.
    #[arg(long, value_enum, default_value_t = Variant::Final)]
    pub variant: Variant,
    /// Compute backend.
    #[arg(long, value_enum, default_value_t = Backend::Cpu)]
    pub device: Backend,
}

/// Runs `export` and prints what it wrote.
pub fn run(args: Args) -> anyhow::Result<()> {
    let opts = ExportOptions {
        run: args.run,
        format: args.format,
        out: args.out,
        timestep: args.timestep,
        expression: args.expression,
        sh_degree: args.sh_degree,
        variant: args.variant,
        device: open(args.device)?,
    };
    let path = export(&opts)?;
    println!("exported the {} avatar of {} -> {}", opts.variant, opts.run.display(), path.display());
    Ok(())
}
