//! One `avatarback animate` run: open the run and its avatar(s), read and retarget the motion, resolve the camera,
//! then render frame by frame into the output folder.
//!
//! Everything that can be wrong with the inputs (the run, the motion, the camera) is checked before the first file
//! is written; the output folder is filled through a temporary folder renamed at the end, so it is complete or
//! absent. Rendering runs on the calling thread and encoding (PNG, GIF, MP4) on a second one, connected by a
//! two-frame channel: at most a few frames exist at any time, whatever the sequence length. `animation.json`
//! records what was made and how fast.

use std::path::{Path, PathBuf};
use std::sync::mpsc::sync_channel;
use std::time::Instant;

use burn::prelude::*;
use glam::Vec3;
use image::RgbImage;

use super::camera::{CameraChoice, CameraPath};
use super::frame::{avatar_frames, pose_avatar, MotionFrame};
use super::motion::{read_motion, MotionKind};
use super::retarget::{resample, retarget, Reenactment};
use super::sinks::{names, FrameWriter, WrittenFiles};
use crate::avatar::plot::to_rgb8;
use crate::avatar::Avatar;
use crate::error::input_error;
use crate::pipeline::run_avatar::{OpenRun, Variant};
use crate::splat::{Camera, RenderOptions};

/// Most frames one animation may have.
pub const MAX_FRAMES: usize = 100_000;

/// What to animate and how.
#[derive(Debug, Clone)]
pub struct AnimateOptions {
    /// The run folder.
    pub run: PathBuf,
    /// The motion source (dataset folder, stacked `flame_param.npz`, or run folder).
    pub motion: PathBuf,
    /// The camera; `None` = one full orbit over the animation.
    pub camera: Option<CameraChoice>,
    /// Frames per second of the GIF and MP4.
    pub fps: u32,
    /// Output folder; `None` = `<run>/animation`.
    pub out: Option<PathBuf>,
    /// Render the baseline and the final avatar side by side.
    pub side_by_side: bool,
    /// Which avatar to animate (ignored with `side_by_side`).
    pub variant: Variant,
    /// Number of frames (the motion is resampled); `None` = the motion's length.
    pub frames: Option<usize>,
    /// Image size of one avatar's frame; `None` = the camera's own (orbit: the run's turntable size).
    pub resolution: Option<(u32, u32)>,
    /// Self- or cross-reenactment.
    pub reenactment: Reenactment,
    /// The compute device.
    pub device: Device,
    /// Show a progress bar.
    pub progress: bool,
}

/// What an animation produced, also written as `animation.json`.
#[derive(Debug, Clone, serde::Serialize)]
pub struct AnimateSummary {
    /// The output folder.
    pub out_dir: PathBuf,
    /// The run animated.
    pub run: PathBuf,
    /// The motion source.
    pub motion: PathBuf,
    /// What kind of source it was.
    pub motion_kind: MotionKind,
    /// Self- or cross-reenactment, as resolved.
    pub reenactment: Reenactment,
    /// The avatars rendered, left to right.
    pub variants: Vec<Variant>,
    /// Frames written.
    pub frames: usize,
    /// Frames in the source motion.
    pub source_frames: usize,
    /// Frames per second of the GIF and MP4.
    pub fps: u32,
    /// Frame width in pixels (all avatars).
    pub width: u32,
    /// Frame height in pixels.
    pub height: u32,
    /// The camera path.
    pub camera: String,
    /// Whether an MP4 was written.
    pub mp4: bool,
    /// What was skipped and why.
    pub notes: Vec<String>,
    /// Wall-clock seconds from the first render to the last file.
    pub seconds: f64,
    /// Seconds spent posing and rendering.
    pub render_seconds: f64,
    /// Frames per second overall.
    pub frames_per_second: f64,
    /// Peak resident memory of the process (MB), where the OS tells.
    pub peak_rss_mb: Option<f64>,
}

/// Everything resolved before the first frame.
struct Plan {
    run: OpenRun,
    avatars: Vec<Avatar>,
    variants: Vec<Variant>,
    driven: Vec<Vec<MotionFrame>>,
    camera: CameraPath,
    mode: Reenactment,
    kind: MotionKind,
    source_frames: usize,
    out: PathBuf,
}

/// Animates a run; see the module doc.
pub fn animate(opts: &AnimateOptions) -> anyhow::Result<AnimateSummary> {
    let plan = plan(opts)?;
    crate::files::write_dir_atomically(&plan.out, |tmp| render_all(&plan, opts, tmp))
}

/// Opens and checks every input; writes nothing.
fn plan(opts: &AnimateOptions) -> anyhow::Result<Plan> {
    if !(1..=100).contains(&opts.fps) {
        return Err(input_error("--fps", format!("{} is not between 1 and 100", opts.fps)));
    }
    if let Some(n) = opts.frames.filter(|n| !(1..=MAX_FRAMES).contains(n)) {
        return Err(input_error("--frames", format!("{n} is not between 1 and {MAX_FRAMES}")));
    }
    let run = OpenRun::open(&opts.run)?;
    let head = run.head(&opts.device)?;
    let variants = if opts.side_by_side {
        if !run.has_separate_baseline() {
            return Err(input_error(
                run.dir.join("baseline/avatar.safetensors"),
                "--side-by-side needs a finished AvatarBack run with a baseline avatar",
            ));
        }
        vec![Variant::Baseline, Variant::Final]
    } else {
        vec![opts.variant]
    };
    let avatars = variants.iter().map(|v| run.load_avatar(*v, head.clone())).collect::<anyhow::Result<Vec<_>>>()?;
    let motion = read_motion(&opts.motion)?;
    motion.check_expression_size(head.n_expr())?;
    let reference = avatars.last().expect("one avatar at least");
    let identity = reference.shape.clone().try_into_vec_as::<f32>().expect("f32 shape");
    let mode = opts.reenactment.resolve(motion.shape.as_deref(), &identity);
    let n = opts.frames.unwrap_or(motion.frames.len());
    let source = resample(&motion.frames, n);
    let driven: Vec<Vec<MotionFrame>> = avatars.iter().map(|a| retarget(&source, &avatar_frames(a)[0], mode)).collect();
    let centre = centre_of(reference, &driven[driven.len() - 1][0]);
    let choice = opts.camera.clone().unwrap_or(CameraChoice::Orbit(360.0 / n as f32));
    if let Some((w, h)) = opts.resolution.filter(|&(w, h)| w == 0 || h == 0 || w > 8192 || h > 8192) {
        return Err(input_error("--resolution", format!("{w}x{h} is not between 1x1 and 8192x8192")));
    }
    let camera = CameraPath::resolve(&choice, &run.data_dir, &run.config.eval, centre, opts.resolution)?;
    let out = opts.out.clone().unwrap_or_else(|| run.dir.join("animation"));
    check_out_dir(&out)?;
    let source_frames = motion.frames.len();
    Ok(Plan { run, avatars, variants, driven, camera, mode, kind: motion.kind, source_frames, out })
}

/// Mean position of the avatar's primitives posed by `frame`.
fn centre_of(avatar: &Avatar, frame: &MotionFrame) -> Vec3 {
    pose_avatar(avatar, frame).centre()
}

/// Refuses an output path that is a file or a folder with other contents (it would be replaced).
fn check_out_dir(out: &Path) -> anyhow::Result<()> {
    if out.is_file() {
        return Err(input_error(out, "--out is a file; give a folder"));
    }
    let mut entries = std::fs::read_dir(out).into_iter().flatten().flatten();
    if entries.next().is_some() && !out.join(names::SUMMARY).is_file() {
        return Err(input_error(out, "exists and is not an animation folder; give a new or empty --out"));
    }
    Ok(())
}

/// Renders every frame into `dir` and writes the summary.
fn render_all(plan: &Plan, opts: &AnimateOptions, dir: &Path) -> anyhow::Result<AnimateSummary> {
    let start = Instant::now();
    let (w, h) = plan.camera.size();
    let panels = plan.avatars.len() as u32;
    let frames = plan.driven[0].len();
    let fps = opts.fps;
    let mut writer = FrameWriter::create(dir, w * panels, h, fps)?;
    let (tx, rx) = sync_channel::<(usize, RgbImage)>(2);
    let encoder = std::thread::spawn(move || -> anyhow::Result<WrittenFiles> {
        for (i, image) in rx {
            writer.write(i, &image, fps)?;
        }
        writer.finish()
    });
    let device = plan.avatars[0].head.device().clone();
    let background = Tensor::<1>::from_floats(plan.run.background(), &device);
    let render_opts = plan.run.render_options();
    let bar = crate::progress::bar(opts.progress, "animate", frames as u64, 0);
    let mut render_seconds = 0.0;
    for i in 0..frames {
        let t = Instant::now();
        let camera = plan.camera.camera(i);
        let panels: Vec<RgbImage> = plan
            .avatars
            .iter()
            .zip(&plan.driven)
            .map(|(avatar, driven)| render_panel(avatar, &driven[i], &camera, &background, &render_opts))
            .collect();
        render_seconds += t.elapsed().as_secs_f64();
        if tx.send((i, side_by_side(&panels))).is_err() {
            break; // the encoder stopped; its error comes out of join below
        }
        bar.inc(1);
    }
    drop(tx);
    let written = encoder.join().map_err(|_| anyhow::anyhow!("the frame encoder panicked"))??;
    bar.finish_and_clear();
    let seconds = start.elapsed().as_secs_f64();
    let summary = AnimateSummary {
        out_dir: plan.out.clone(),
        run: plan.run.dir.clone(),
        motion: opts.motion.clone(),
        motion_kind: plan.kind,
        reenactment: plan.mode,
        variants: plan.variants.clone(),
        frames: written.frames,
        source_frames: plan.source_frames,
        fps,
        width: w * panels,
        height: h,
        camera: plan.camera.describe(),
        mp4: written.mp4,
        notes: written.notes,
        seconds,
        render_seconds,
        frames_per_second: written.frames as f64 / seconds.max(1e-9),
        peak_rss_mb: crate::bench_util::peak_rss_bytes().map(|b| b as f64 / 1e6),
    };
    crate::files::write_json(&dir.join(names::SUMMARY), &summary)?;
    Ok(summary)
}

/// One avatar posed by `frame` and rendered from `camera`, as 8-bit RGB.
fn render_panel(
    avatar: &Avatar,
    frame: &MotionFrame,
    camera: &Camera,
    background: &Tensor<1>,
    opts: &RenderOptions,
) -> RgbImage {
    let rgb = pose_avatar(avatar, frame).render(camera, background.clone(), opts, None).rgb;
    to_rgb8(&rgb.try_into_vec_as::<f32>().expect("f32 image"), camera.width, camera.height)
}

/// The panels next to each other, left to right.
fn side_by_side(panels: &[RgbImage]) -> RgbImage {
    if panels.len() == 1 {
        return panels[0].clone();
    }
    let (w, h) = (panels[0].width(), panels[0].height());
    let mut out = RgbImage::new(w * panels.len() as u32, h);
    for (k, p) in panels.iter().enumerate() {
        image::imageops::replace(&mut out, p, (k as u32 * w) as i64, 0);
    }
    out
}
