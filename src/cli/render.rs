//! `avatarback render`: one PLY, one camera, one PNG (and optionally the raw float image as safetensors). A PLY with
//! three scales is rendered by the 3D Gaussian renderer, one with two (the 2DGS layout) by the surfel renderer.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use burn::prelude::*;

use crate::device::{self, Backend};
use crate::error::input_error;
use crate::splat::camera::FrameCamera;
use crate::splat::surfel::{self, SurfelOptions};
use crate::splat::{self, ply, RenderOptions};

/// Arguments of `avatarback render`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// PLY to render: INRIA 3DGS (world-space Gaussians) or, with two scales per splat, 2DGS surfels.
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

/// A rendered frame in host memory: rgb \[H,W,3\] and alpha \[H,W\], row-major.
struct Frame {
    rgb: Vec<f32>,
    alpha: Vec<f32>,
}

/// The surfel renderer's options for `render`: the surfel defaults, with the near and far planes of the 3D
/// renderer's defaults and the command's max alpha, as a 3DGS PLY gets.
pub fn surfel_render_options(max_alpha: f32) -> SurfelOptions {
    let d3 = RenderOptions::default();
    SurfelOptions { max_alpha, near: d3.near, far: d3.far, ..SurfelOptions::default() }
}

/// Renders the PLY and writes the outputs. A PLY with two scales (2DGS layout) is rendered as surfels, any other
/// as 3D Gaussians.
pub fn run(args: Args) -> Result<()> {
    if !(args.max_alpha > 0.0 && args.max_alpha < 1.0) {
        return Err(input_error("--max-alpha", format!("{} is not in (0, 1)", args.max_alpha)));
    }
    let surfels = ply::ply_scale_count(&args.ply)? == 2;
    let (count, camera, frame) = if surfels { render_surfel_ply(&args)? } else { render_gaussian_ply(&args)? };
    write_outputs(&args, &camera, &frame)?;
    let noun = if surfels { "surfels" } else { "Gaussians" };
    println!("rendered {count} {noun} to {} ({}x{})", args.out.display(), camera.width, camera.height);
    Ok(())
}

/// Reads and renders a 3DGS PLY: the Gaussian count, the camera and the frame.
fn render_gaussian_ply(args: &Args) -> Result<(usize, splat::Camera, Frame)> {
    let cloud = ply::read_ply(&args.ply)?;
    let (camera, background) = camera_and_background(args)?;
    let device = device::open(args.device)?;
    let options = RenderOptions { max_alpha: args.max_alpha, ..RenderOptions::default() };
    let bg = Tensor::<1>::from_floats(background, &device);
    let out = splat::render(&cloud.to_gaussians(&device), &camera, bg, &options, None);
    Ok((cloud.len(), camera, Frame { rgb: host(out.rgb), alpha: host(out.alpha) }))
}

/// Reads and renders a 2DGS surfel PLY: the surfel count, the camera and the frame.
fn render_surfel_ply(args: &Args) -> Result<(usize, splat::Camera, Frame)> {
    let (cloud, _) = surfel::read_surfel_ply(&args.ply)?;
    let (camera, background) = camera_and_background(args)?;
    let device = device::open(args.device)?;
    let options = surfel_render_options(args.max_alpha);
    let bg = Tensor::<1>::from_floats(background, &device);
    let out = surfel::render_surfels(&cloud.to_surfels(&device), &camera, bg, &options, None);
    Ok((cloud.len(), camera, Frame { rgb: host(out.rgb), alpha: host(out.alpha) }))
}

/// The camera and the background: `--background`, else the camera file's, else black.
fn camera_and_background(args: &Args) -> Result<(splat::Camera, [f32; 3])> {
    let (camera, file_bg) = read_camera_file(&args.camera)?;
    Ok((camera, args.background.or(file_bg).unwrap_or([0.0; 3])))
}

/// A tensor's values in host memory, row-major.
fn host<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().convert::<f32>().try_into_vec::<f32>().expect("f32 image")
}

/// Writes the PNG and, with `--raw`, the float image.
fn write_outputs(args: &Args, camera: &splat::Camera, frame: &Frame) -> Result<()> {
    let (w, h) = (camera.width, camera.height);
    crate::files::write_float_png(&args.out, &frame.rgb, w, h)?;
    if let Some(raw) = &args.raw {
        crate::splat::image_io::write_raw_safetensors(
            raw,
            &[
                ("rgb", &frame.rgb, vec![h as usize, w as usize, 3]),
                ("alpha", &frame.alpha, vec![h as usize, w as usize]),
            ],
        )
        .with_context(|| format!("cannot write {}", raw.display()))?;
    }
    Ok(())
}
