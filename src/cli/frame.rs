//! `avatarback frame`: finds the `[avatarback] frame` similarity of a head model and a generator (`ssg::frame_fit`)
//! and prints it as the config line to use, with the fit's residual; `--out` also writes it as JSON.

use std::path::PathBuf;

use anyhow::Result;

use crate::device::{self, Backend};
use crate::error::input_error;
use crate::head::HeadModel;
use crate::pipeline::avatarback::config::BUILTIN_PRIOR;
use crate::prior::Generator;
use crate::ssg::frame_fit::fit_frame;

/// Arguments of `avatarback frame`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Generator weights (PanoHead layout); default: the built-in prior.
    #[arg(long, default_value = BUILTIN_PRIOR)]
    pub prior: PathBuf,
    /// Head model (FLAME converted by scripts/convert_flame.py); default: the built-in procedural head.
    #[arg(long)]
    pub head_model: Option<PathBuf>,
    /// Neural rendering resolution of the mean head's depth maps.
    #[arg(long, default_value_t = 64)]
    pub resolution: usize,
    /// ICP iterations.
    #[arg(long, default_value_t = 60)]
    pub iterations: usize,
    /// Also write the fit as JSON here.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Compute backend.
    #[arg(long, value_enum, default_value_t = Backend::Cpu)]
    pub device: Backend,
}

/// Runs `frame`.
pub fn run(args: Args) -> Result<()> {
    if !(8..=512).contains(&args.resolution) {
        return Err(input_error("--resolution", format!("{} is not in 8..=512", args.resolution)));
    }
    let device = device::open(args.device)?;
    let generator = Generator::load(&args.prior, &device)?;
    let head = match &args.head_model {
        Some(p) => HeadModel::load_flame(p, &device)?,
        None => HeadModel::procedural(&device),
    };
    let fit = fit_frame(&generator, &head, args.resolution, args.iterations)
        .map_err(|e| input_error(&args.prior, e.to_string()))?;
    let [x, y, z] = fit.frame.centre;
    println!("frame = {{ scale = {:.4}, centre = [{x:.4}, {y:.4}, {z:.4}] }}", fit.frame.scale);
    println!(
        "face on the mean head: RMS {:.1} mm over {} face vertices ({} surface points)",
        fit.rms * 1000.0,
        fit.face_vertices,
        fit.surface_points
    );
    if let Some(out) = &args.out {
        crate::files::write_json(out, &fit).map_err(|e| input_error(out, format!("{e:#}")))?;
    }
    Ok(())
}
