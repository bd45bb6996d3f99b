//! `avatarback render`: one PLY, one camera, one PNG (and optionally the raw float image as safetensors).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use burn::prelude::*;

use crate::device::{self, Backend};
use crate::error::input_error;
use crate::splat::camera::FrameCamera;
use crate::splat::{self, ply, RenderOptions};

/// Arguments of `avatarback render`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// INRIA 3DGS PLY to render (world-space Gaussians).
    #[arg(long)]
    pub ply: PathBuf,
    /// One transforms.json frame: {"w","h","fl_x","fl_y","cx","cy","transform_matrix"} (camera-to-world, OpenGL).
    #[arg(long)]
    pub camera: PathBuf,
    /// Output PNG (rgb clamped to \[0,1\]).
    #[arg(long)]
    pub out: PathBuf,
    /// Also write float32 "rgb" \[H,W,3\] and "alpha" \[H,W\] to this safetensors file.
    #[arg(long)]
    pub raw: Option<PathBuf>,
    /// Background colour R,G,B in \[0,1\]; defaults to the camera file's "background", else black.
    #[arg(long, value_parser = parse_rgb)]
    pub background: Option<[f32; 3]>,
    /// Maximum alpha of one splat: 0.99 (INRIA / GaussianAvatars) or 0.999 (gsplat ≤ 1.5, brush).
    #[arg(long, default_value_t = 0.99)]
    pub max_alpha: f32,
    /// Compute backend.
    #[arg(long, value_enum, default_value_t = Backend::Cpu)]
    pub device: Backend,
}

/// Parses "r,g,b".
pub fn parse_rgb(s: &str) -> Result<[f32; 3], String> {
    let parts: Vec<&str> = s.split(',').collect();
    if parts.len() != 3 {
        return Err(format!("expected R,G,B, got `{s}`"));
    }
    let mut rgb = [0.0f32; 3];
    for (v, p) in rgb.iter_mut().zip(parts) {
        *v = p.trim().parse().map_err(|_| format!("`{p}` is not a number"))?;
        if !v.is_finite() {
            return Err(format!("`{p}` is not finite"));
        }
    }
    Ok(rgb)
}

/// A camera file: one frame, optionally with a background colour.
#[derive(Debug, serde::Deserialize)]
struct CameraFile {
    #[serde(flatten)]
    frame: FrameCamera,
    background: Option<[f32; 3]>,
}

/// Reads a camera JSON file, with errors naming the file.
pub fn read_camera_file(path: &Path) -> Result<(splat::Camera, Option<[f32; 3]>)> {
    let text = std::fs::read_to_string(path).map_err(|e| input_error(path, format!("cannot read: {e}")))?;
    let file: CameraFile =
        serde_json::from_str(&text).map_err(|e| input_error(path, format!("bad camera JSON: {e}")))?;
    let cam = file.frame.to_camera().map_err(|e| input_error(path, e.to_string()))?;
    Ok((cam, file.background))
}

/// Renders the PLY and writes the outputs.
pub fn run(args: Args) -> Result<()> {
    if !(args.max_alpha > 0.0 && args.max_alpha < 1.0) {
        return Err(input_error("--max-alpha", format!("{} is not in (0, 1)", args.max_alpha)));
    }
    let cloud = ply::read_ply(&args.ply)?;
    let (camera, file_bg) = read_camera_file(&args.camera)?;
    let background = args.background.or(file_bg).unwrap_or([0.0; 3]);
    let device = device::open(args.device)?;
    let gaussians = cloud.to_gaussians(&device);
    let options = RenderOptions { max_alpha: args.max_alpha, ..RenderOptions::default() };
    let bg = Tensor::<1>::from_floats(background, &device);
    let out = splat::render(&gaussians, &camera, bg, &options, None);
    let (w, h) = (camera.width, camera.height);
    let rgb: Vec<f32> = out.rgb.into_data().convert::<f32>().try_into_vec::<f32>().expect("f32 image");
    let alpha: Vec<f32> = out.alpha.into_data().convert::<f32>().try_into_vec::<f32>().expect("f32 alpha");
    crate::files::write_float_png(&args.out, &rgb, w, h)?;
    if let Some(raw) = &args.raw {
        crate::splat::image_io::write_raw_safetensors(
            raw,
            &[("rgb", &rgb, vec![h as usize, w as usize, 3]), ("alpha", &alpha, vec![h as usize, w as usize])],
        )
        .with_context(|| format!("cannot write {}", raw.display()))?;
    }
    println!("rendered {} Gaussians to {} ({w}x{h})", cloud.len(), args.out.display());
    Ok(())
}
