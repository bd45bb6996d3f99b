//! One `avatarback export`: open the run's avatar, check the options against it, write the chosen format.
//!
//! Options are checked before anything is written; the single-file formats are written atomically and the
//! GaussianAvatars folder through a temporary folder renamed when complete, so the output is complete or absent.

use std::path::{Path, PathBuf};

use burn::prelude::*;

use super::gaussian_avatars::{write_gaussian_avatars, POINT_CLOUD};
use super::mesh::write_obj;
use super::posed::{export_frame, posed_cloud, read_expression};
use crate::animate::frame::posed_vertices;
use crate::error::input_error;
use crate::head::vertices_to_host;
use crate::pipeline::run_avatar::{OpenRun, Variant};

/// The export formats.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum ExportFormat {
    /// A GaussianAvatars folder: local `point_cloud.ply` with `binding_0` and `flame_param.npz`.
    GaussianAvatars,
    /// A world-space INRIA 3DGS PLY posed at a timestep.
    Ply,
    /// The posed head-model mesh as OBJ, grouped by region.
    Mesh,
}

/// What to export.
#[derive(Debug, Clone)]
pub struct ExportOptions {
    /// The run folder.
    pub run: PathBuf,
    /// The format.
    pub format: ExportFormat,
    /// Output folder (`gaussian-avatars`) or file (`ply`, `mesh`; an existing folder receives
    /// `point_cloud.ply` / `mesh.obj`).
    pub out: PathBuf,
    /// Timestep to pose (`ply`, `mesh`; default 0).
    pub timestep: Option<usize>,
    /// A one-frame FLAME parameter file whose expression (and jaw, eyes, neck) to pose with (`ply`, `mesh`).
    pub expression: Option<PathBuf>,
    /// SH degree of the PLY (default: 3 for `gaussian-avatars`, the avatar's own for `ply`).
    pub sh_degree: Option<u32>,
    /// Which of the run's avatars.
    pub variant: Variant,
    /// The compute device.
    pub device: Device,
}

/// Exports per `opts` and returns the path written.
pub fn export(opts: &ExportOptions) -> anyhow::Result<PathBuf> {
    if let Some(d) = opts.sh_degree.filter(|&d| d > 3) {
        return Err(input_error("--sh-degree", format!("{d} is not between 0 and 3")));
    }
    let posing = opts.timestep.is_some() || opts.expression.is_some();
    if opts.format == ExportFormat::GaussianAvatars && posing {
        return Err(input_error(
            "--timestep/--expression",
            "apply to the ply and mesh formats; a gaussian-avatars folder holds every timestep",
        ));
    }
    let run = OpenRun::open(&opts.run)?;
    let head = run.head(&opts.device)?;
    let avatar = run.load_avatar(opts.variant, head)?;
    if opts.format == ExportFormat::GaussianAvatars && avatar.kind().is_surfhead() {
        return Err(input_error(
            "--format",
            "gaussian-avatars holds 3D Gaussians; this run's avatar is SurFhead surfels: export `ply` (2DGS layout) \
             or `mesh`, or read the run's avatar.safetensors",
        ));
    }
    let expression = opts.expression.as_deref().map(|p| read_expression(p, avatar.head.n_expr())).transpose()?;
    let frame = export_frame(&avatar, opts.timestep.unwrap_or(0), expression.as_ref())?;
    match opts.format {
        ExportFormat::GaussianAvatars => {
            check_folder(&opts.out)?;
            let degree = opts.sh_degree.unwrap_or(3);
            crate::files::write_dir_atomically(&opts.out, |tmp| write_gaussian_avatars(tmp, &avatar, degree))?;
            Ok(opts.out.clone())
        }
        ExportFormat::Ply => {
            let path = file_in(&opts.out, "point_cloud.ply")?;
            let cloud = posed_cloud(&avatar, &frame, opts.sh_degree.unwrap_or(avatar.sh_degree));
            cloud.write(&path)?;
            Ok(path)
        }
        ExportFormat::Mesh => {
            let path = file_in(&opts.out, "mesh.obj")?;
            let vertices = vertices_to_host(posed_vertices(&avatar, &frame).unsqueeze_dim(0));
            let what = match &opts.expression {
                Some(e) => format!("timestep {} with the expression of {}", opts.timestep.unwrap_or(0), e.display()),
                None => format!("timestep {}", opts.timestep.unwrap_or(0)),
            };
            let comment =
                format!("avatarback head-model mesh of {} ({} avatar), {what}", run.dir.display(), opts.variant);
            write_obj(&path, &vertices, avatar.head.faces(), avatar.head.face_regions(), &comment)?;
            Ok(path)
        }
    }
}

/// `out` itself, or `out/<name>` when `out` is an existing folder; its parent folder is created.
fn file_in(out: &Path, name: &str) -> anyhow::Result<PathBuf> {
    let path = if out.is_dir() { out.join(name) } else { out.to_path_buf() };
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(|e| input_error(parent, format!("cannot create: {e}")))?;
    }
    Ok(path)
}

/// Refuses to replace a file, or a folder with contents that is not an earlier GaussianAvatars export.
fn check_folder(out: &Path) -> anyhow::Result<()> {
    if out.is_file() {
        return Err(input_error(out, "is a file; the gaussian-avatars format writes a folder"));
    }
    let has_entries = std::fs::read_dir(out).into_iter().flatten().flatten().next().is_some();
    if has_entries && !out.join(POINT_CLOUD).is_file() {
        return Err(input_error(out, "exists and is not a GaussianAvatars folder; give a new or empty --out"));
    }
    Ok(())
}
