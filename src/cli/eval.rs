//! `avatarback eval`: scores a run (or a PLY made elsewhere) as the papers do and writes `metrics.json`,
//! `report.md` and `report.html` (see [`crate::eval`]).

use std::path::PathBuf;

use crate::device::{open, Backend};
use crate::eval::{evaluate, EvalOptions, Protocol};

/// Arguments of `avatarback eval`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// A run folder of `fit` (its baseline and AvatarBack avatars are both scored when it kept the baseline).
    #[arg(long, conflicts_with = "ply", required_unless_present = "ply")]
    pub run: Option<PathBuf>,
    /// An avatar made elsewhere, scored on `--data`: a GaussianAvatars export (`avatarback export --format
    /// gaussian-avatars`, or GaussianAvatars' own folder: point_cloud.ply + flame_param.npz, posed per timestep), or
    /// any 3DGS PLY (one fixed pose).
    #[arg(long)]
    pub ply: Option<PathBuf>,
    /// The head model (converted FLAME) a GaussianAvatars export is bound to (default: the procedural head).
    #[arg(long)]
    pub head_model: Option<PathBuf>,
    /// The dataset to score on (default: the run's).
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// A folder of real back-of-head images for FID/KID (default: the capture's held-out back views).
    #[arg(long)]
    pub reference_back: Option<PathBuf>,
    /// LPIPS weights (`scripts/convert_lpips.py`); without them LPIPS is not reported.
    #[arg(long)]
    pub lpips: Option<PathBuf>,
    /// FID Inception weights (`scripts/convert_inception.py`); without them FID/KID are replaced by the named
    /// AlexNet substitute (with AlexNet LPIPS weights) or not computed.
    #[arg(long)]
    pub inception: Option<PathBuf>,
    /// The published protocol of the tables' headline numbers.
    #[arg(long, value_enum, default_value = "ga")]
    pub protocol: Protocol,
    /// Output folder (default: `<run>/eval`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Azimuth step of the back-of-head renders (90°–270°), degrees.
    #[arg(long, default_value_t = 15.0)]
    pub back_step: f32,
    /// Size of the back-of-head renders in pixels (default: the run's turntable size).
    #[arg(long)]
    pub resolution: Option<u32>,
    /// Seed of KID's random subsets.
    #[arg(long, default_value_t = 2020)]
    pub kid_seed: u32,
    /// Also write VLM-judge packets (`judge/<avatar>/`: the 135°, 180° and 225° renders, the frontal reference,
    /// rubric, schema and ready requests) for `avatarback judge`.
    #[arg(long)]
    pub judge_packets: bool,
    /// The model the judge requests name.
    #[arg(long, default_value = "gpt-4o-2024-08-06")]
    pub judge_model: String,
    /// Size of the judge's renders in pixels (square).
    #[arg(long, default_value_t = 512)]
    pub judge_resolution: u32,
    /// Compute backend.
    #[arg(long, value_enum, default_value = "cpu")]
    pub device: Backend,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// Runs `avatarback eval`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let device = open(args.device)?;
    let opts = EvalOptions {
        run: args.run,
        ply: args.ply,
        head_model: args.head_model,
        data: args.data,
        reference_back: args.reference_back,
        lpips: args.lpips,
        inception: args.inception,
        protocol: args.protocol,
        out: args.out,
        back_step_deg: args.back_step,
        resolution: args.resolution,
        kid_seed: args.kid_seed,
        judge: args.judge_packets.then_some((args.judge_model, args.judge_resolution)),
        device,
        progress: !args.quiet,
    };
    let record = evaluate(&opts)?;
    let out = opts.out.clone().or_else(|| opts.run.as_ref().map(|r| r.join("eval"))).expect("an output folder");
    for v in &record.variants {
        let psnr = |s: Option<&crate::eval::splits::SplitRecord>| {
            s.map_or_else(|| "–".into(), |s| format!("{:.2}", s.mean.unmasked.psnr_mean_of_channels))
        };
        println!(
            "{:<28} val PSNR {}  test PSNR {}  back PSNR {}",
            v.label,
            psnr(v.val.as_ref()),
            psnr(v.test.as_ref()),
            psnr(v.back.as_ref())
        );
    }
    println!("wrote {}", out.join("report.html").display());
    Ok(())
}
