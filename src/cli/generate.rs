//! `avatarback generate`: draws one head from the PanoHead prior and renders it around the yaw circle.
//!
//! z comes from `--seed` (ChaCha8 + Box–Muller, so seeds do not reproduce PanoHead's NumPy z), w from the mapping
//! with the frontal conditioning camera and truncation ψ; every view uses PanoHead's LookAt camera at azimuth `yaw`
//! (0 = front, 180 = back), elevation `--pitch`, radius and pivot from the weights file, adapted by the camera
//! self-adaptation δc as PanoHead's scripts do. One PNG per view plus a contact sheet (all views in a row).

use std::path::{Path, PathBuf};

use anyhow::Result;
use burn::prelude::*;
use burn::tensor::TensorData;
use glam::Vec3;
use image::RgbImage;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::avatar::plot::contact_sheet;
use crate::device::{self, Backend};
use crate::error::input_error;
use crate::prior::camera::orbit_label;
use crate::prior::weights::gaussian;
use crate::prior::{Generator, NoiseMode, Sampling, SynthesisOptions};

/// Values of `--noise`: how the noise inputs of the backbone and background are drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum NoiseArg {
    /// Fresh N(0, 1) noise (PanoHead's default at inference).
    Random,
    /// The noise_const buffers stored in the weights file (reproducible).
    Const,
    /// No noise.
    None,
}

/// Arguments of `avatarback generate`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Generator weights: safetensors with PanoHead's state_dict names (scripts/convert_panohead.py).
    #[arg(long)]
    pub prior: PathBuf,
    /// Seed of the latent z.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Azimuths in degrees (0 = front, 90 = the subject's left side seen from +x, 180 = back).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true, default_value = "0,45,90,135,180")]
    pub yaws: Vec<f32>,
    /// Camera elevation in degrees (positive = above the head).
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub pitch: f32,
    /// Truncation ψ.
    #[arg(long, default_value_t = 0.7)]
    pub psi: f32,
    /// Truncate only the first N ws (default: all).
    #[arg(long)]
    pub cutoff: Option<usize>,
    /// Output folder.
    #[arg(long, default_value = "generated")]
    pub out: PathBuf,
    /// Deterministic ray sampling (no jitter, deterministic inverse CDF) instead of PanoHead's stochastic one.
    #[arg(long)]
    pub deterministic: bool,
    /// Noise inputs of the backbone and background.
    #[arg(long, value_enum, default_value_t = NoiseArg::Const)]
    pub noise: NoiseArg,
    /// Neural rendering resolution (default: the file's setting).
    #[arg(long)]
    pub nrr: Option<usize>,
    /// Camera radius (default: the file's avg_camera_radius).
    #[arg(long)]
    pub radius: Option<f32>,
    /// Compute backend.
    #[arg(long, value_enum, default_value_t = Backend::Cpu)]
    pub device: Backend,
}

fn validate(args: &Args) -> Result<()> {
    if args.yaws.is_empty() || args.yaws.iter().any(|y| !y.is_finite()) {
        return Err(input_error("--yaws", "expected a comma-separated list of finite angles"));
    }
    if !args.pitch.is_finite() || args.pitch.abs() >= 90.0 {
        return Err(input_error("--pitch", format!("{} is not in (−90, 90)", args.pitch)));
    }
    if !args.psi.is_finite() {
        return Err(input_error("--psi", "must be finite"));
    }
    if matches!(args.nrr, Some(0)) || matches!(args.radius, Some(r) if !(r > 0.0 && r.is_finite())) {
        return Err(input_error("--nrr/--radius", "must be positive"));
    }
    Ok(())
}

/// Runs `generate`: renders every yaw, writes one PNG per view and the contact sheet, and prints where.
pub fn run(args: Args) -> Result<()> {
    validate(&args)?;
    let device = device::open(args.device)?;
    let gen = Generator::load(&args.prior, &device)?;
    std::fs::create_dir_all(&args.out).map_err(|e| input_error(&args.out, format!("cannot create: {e}")))?;
    let s = &gen.settings;
    let pivot = Vec3::from(s.avg_camera_pivot);
    let radius = args.radius.unwrap_or(s.avg_camera_radius);
    let z = latent(args.seed, gen.arch.z_dim, &device);
    let c_cond = label_tensor(&[orbit_label(0.0, 0.0, pivot, radius)], &device);
    let ws = gen.mapping(z.clone(), c_cond, args.psi, args.cutoff);
    let opts = SynthesisOptions {
        noise: match args.noise {
            NoiseArg::Random => NoiseMode::Random,
            NoiseArg::Const => NoiseMode::Const,
            NoiseArg::None => NoiseMode::None,
        },
        sampling: if args.deterministic { Sampling::Deterministic } else { Sampling::Stochastic },
        neural_rendering_resolution: args.nrr,
        return_planes: false,
        seed: args.seed,
    };
    let planes = gen.planes(ws.clone(), opts.noise);
    let bar = indicatif::ProgressBar::new(args.yaws.len() as u64);
    let mut views = Vec::new();
    for &yaw in &args.yaws {
        let c = label_tensor(&[orbit_label(yaw.to_radians(), args.pitch.to_radians(), pivot, radius)], &device);
        let c = gen.adapt_camera(z.clone(), c, args.psi, args.cutoff);
        let out = gen.render_planes(planes.clone(), ws.clone(), c, &opts);
        let path = args.out.join(format!("seed{:04}_yaw{:03}.png", args.seed, yaw.round() as i64));
        let view = to_rgb_image(out.image, &path)?;
        save_png(&path, &view)?;
        views.push(view);
        bar.inc(1);
    }
    bar.finish_and_clear();
    let sheet = contact_sheet(&views, views.len() as u32);
    let sheet_path = args.out.join(format!("seed{:04}_sheet.png", args.seed));
    save_png(&sheet_path, &sheet)?;
    println!("wrote {} views and {}", views.len(), sheet_path.display());
    Ok(())
}

/// z [1, z_dim] ~ N(0, 1) from `seed`.
pub fn latent(seed: u64, z_dim: usize, device: &Device) -> Tensor<2> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let z: Vec<f32> = (0..z_dim).map(|_| gaussian(&mut rng)).collect();
    Tensor::from_data(TensorData::new(z, [1, z_dim]), device)
}

fn label_tensor(labels: &[[f32; 25]], device: &Device) -> Tensor<2> {
    let flat: Vec<f32> = labels.iter().flatten().copied().collect();
    Tensor::from_data(TensorData::new(flat, [labels.len(), 25]), device)
}

/// image [1, 3, R, R] in [−1, 1] → interleaved RGB8 (PanoHead's x·127.5 + 128, clamped) and R.
fn to_rgb8(image: Tensor<4>) -> (Vec<u8>, u32) {
    let [_, _, h, w] = image.dims();
    let v = image.into_data().convert::<f32>().try_into_vec::<f32>().expect("f32 image");
    let mut rgb = vec![0u8; h * w * 3];
    for ch in 0..3 {
        for p in 0..h * w {
            rgb[p * 3 + ch] = (v[ch * h * w + p] * 127.5 + 128.0).clamp(0.0, 255.0) as u8;
        }
    }
    (rgb, w as u32)
}

/// The rendered view as an image (see [`to_rgb8`]); `path`, where it will be written, names it in errors.
fn to_rgb_image(image: Tensor<4>, path: &Path) -> Result<RgbImage> {
    let (rgb, size) = to_rgb8(image);
    RgbImage::from_raw(size, size, rgb)
        .ok_or_else(|| anyhow::anyhow!("{}: image size does not match its data", path.display()))
}

fn save_png(path: &Path, img: &RgbImage) -> Result<()> {
    crate::files::write_png(path, img).map_err(|e| input_error(path, format!("{e:#}")))
}
