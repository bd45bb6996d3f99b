//! `avatarback animate`: drive a run's avatar with a motion (a dataset's `flame_param/` sequence, a stacked
//! `flame_param.npz`, or another run) and write PNG frames, an animated GIF and, with `ffmpeg`, an MP4.

use std::path::PathBuf;

use crate::animate::{animate, AnimateOptions, CameraChoice, Reenactment};
use crate::device::{open, Backend};
use crate::error::input_error;
use crate::pipeline::run_avatar::Variant;

/// Arguments of `avatarback animate`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The run folder (e.g. runs/demo).
    #[arg(long)]
    pub run: PathBuf,
    /// The motion: a dataset folder (its flame_param/ sequence), a stacked flame_param.npz, or another run folder.
    #[arg(long)]
    pub motion: PathBuf,
    /// A fixed camera: one transforms.json frame as JSON (as `avatarback render` takes).
    #[arg(long, group = "view")]
    pub camera: Option<PathBuf>,
    /// Orbit around the head by this many degrees per frame (default: one full turn over the animation).
    #[arg(long, group = "view", allow_negative_numbers = true)]
    pub orbit: Option<f32>,
    /// A fixed camera of the run's dataset, by camera index (e.g. 8, the front camera of the NeRSemble rig).
    #[arg(long, group = "view")]
    pub dataset_camera: Option<usize>,
    /// Frames per second of the GIF and MP4.
    #[arg(long, default_value_t = 25)]
    pub fps: u32,
    /// Output folder (default: `<run>/animation`); replaced if it holds an earlier animation.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Render the baseline and the AvatarBack avatar side by side (needs a finished AvatarBack run).
    #[arg(long)]
    pub side_by_side: bool,
    /// Which avatar to animate.
    #[arg(long, value_enum, default_value_t = Variant::Final)]
    pub variant: Variant,
    /// Number of frames; the motion is resampled (interpolated) to it. Default: the motion's length.
    #[arg(long)]
    pub frames: Option<usize>,
    /// Image size of one avatar's frame, WxH (default: the camera's own; orbit: the run's turntable size).
    #[arg(long, value_parser = parse_resolution)]
    pub resolution: Option<(u32, u32)>,
    /// Self-reenactment (all parameters as they are), cross (rigid pose re-anchored), or auto (by identity).
    #[arg(long, value_enum, default_value_t = Reenactment::Auto)]
    pub reenactment: Reenactment,
    /// Compute backend.
    #[arg(long, value_enum, default_value_t = Backend::Cpu)]
    pub device: Backend,
    /// Hide the progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// Parses "WxH".
pub fn parse_resolution(s: &str) -> Result<(u32, u32), String> {
    let (w, h) = s.split_once(['x', 'X']).ok_or_else(|| format!("expected WxH, got `{s}`"))?;
    let parse = |v: &str| v.trim().parse::<u32>().map_err(|_| format!("`{v}` is not a pixel count"));
    Ok((parse(w)?, parse(h)?))
}

/// Runs `animate` and prints the summary.
pub fn run(args: Args) -> anyhow::Result<()> {
    if let Some(step) = args.orbit.filter(|s| !s.is_finite()) {
        return Err(input_error("--orbit", format!("{step} is not a number of degrees")));
    }
    let camera = match (args.camera, args.orbit, args.dataset_camera) {
        (Some(path), _, _) => Some(CameraChoice::File(path)),
        (_, Some(step), _) => Some(CameraChoice::Orbit(step)),
        (_, _, Some(index)) => Some(CameraChoice::Dataset(index)),
        _ => None,
    };
    let opts = AnimateOptions {
        run: args.run,
        motion: args.motion,
        camera,
        fps: args.fps,
        out: args.out,
        side_by_side: args.side_by_side,
        variant: args.variant,
        frames: args.frames,
        resolution: args.resolution,
        reenactment: args.reenactment,
        device: open(args.device)?,
        progress: !args.quiet,
    };
    let s = animate(&opts)?;
    for note in &s.notes {
        eprintln!("note: {note}");
    }
    let mp4 = if s.mp4 { ", animation.mp4" } else { "" };
    println!(
        "animated {} frames ({}-reenactment, {}) at {}x{} in {:.1} s ({:.2} frames/s) -> {}/{{frames/, animation.gif{mp4}, animation.json}}",
        s.frames,
        s.reenactment.name(),
        s.variants.iter().map(ToString::to_string).collect::<Vec<_>>().join(" | "),
        s.width,
        s.height,
        s.seconds,
        s.frames_per_second,
        s.out_dir.display()
    );
    Ok(())
}
