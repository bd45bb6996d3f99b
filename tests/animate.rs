//! `avatarback animate` through the real binary on a small fitted run: self-reenactment follows the captured
//! subject's own motion, cross-reenactment re-anchors the source's rigid pose to the subject and moves the head as
//! the source's translation says, a run folder as the source reproduces the avatar's own timesteps, the GIF decodes
//! with the right frame count, side by side is the baseline next to the final avatar, and bad input exits with 2
//! and one line, leaving nothing behind.

mod common;

use std::path::{Path, PathBuf};

use avatarback::avatar::evaluate::avatar_centre;
use avatarback::avatar::model::head_group;
use avatarback::avatar::plot::to_rgb8;
use avatarback::avatar::Avatar;
use avatarback::data::npy::{write_npz, NpyArray, Npz};
use avatarback::pipeline::run_avatar::{OpenRun, Variant};
use avatarback::splat::camera::FrameCamera;
use avatarback::splat::Camera;
use burn::prelude::*;
use common::small_fit;
use glam::{Quat, Vec3};
use image::RgbImage;

const BIN: &str = env!("CARGO_BIN_EXE_avatarback");

/// Runs `avatarback animate --quiet <args>`; returns the exit code and stderr.
fn animate(args: &[&str]) -> (Option<i32>, String) {
    let out = std::process::Command::new(BIN).arg("animate").arg("--quiet").args(args).output().unwrap();
    (out.status.code(), String::from_utf8_lossy(&out.stderr).into_owned())
}

/// Runs animate and asserts success.
fn animate_ok(args: &[&str]) {
    let (code, err) = animate(args);
    assert_eq!(code, Some(0), "animate {args:?} failed: {err}");
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn frame(dir: &Path, i: usize) -> RgbImage {
    image::open(dir.join(format!("frames/{i:05}.png"))).unwrap().to_rgb8()
}

fn summary(dir: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(dir.join("animation.json")).unwrap()).unwrap()
}

fn frame_count(dir: &Path) -> usize {
    std::fs::read_dir(dir.join("frames")).unwrap().count()
}

/// Pixels that are not the white background.
fn silhouette(img: &RgbImage) -> Vec<bool> {
    img.pixels().map(|p| p.0.iter().any(|&c| c < 245)).collect()
}

/// Centroid (x, y) of the silhouette in pixels, and its pixel count.
fn centroid(img: &RgbImage) -> (glam::Vec2, usize) {
    let w = img.width() as usize;
    let (mut sum, mut n) = (glam::Vec2::ZERO, 0);
    for (i, _) in silhouette(img).iter().enumerate().filter(|(_, &m)| m) {
        sum += glam::Vec2::new((i % w) as f32 + 0.5, (i / w) as f32 + 0.5);
        n += 1;
    }
    (sum / n.max(1) as f32, n)
}

fn load(variant: Variant) -> (OpenRun, Avatar) {
    let run = OpenRun::open(small_fit::run()).unwrap();
    let head = run.head(&Device::flex()).unwrap();
    let avatar = run.load_avatar(variant, head).unwrap();
    (run, avatar)
}

/// The avatar at its own timestep rendered with the run's options, as the animation would write it.
fn direct_render(run: &OpenRun, avatar: &Avatar, timestep: usize, camera: &Camera) -> RgbImage {
    let bg = Tensor::<1>::from_floats(run.background(), &Device::flex());
    let rgb = avatar.pose_current(timestep).render(camera, bg, &run.render_options(), None).rgb;
    to_rgb8(&rgb.try_into_vec_as::<f32>().unwrap(), camera.width, camera.height)
}

/// The avatar with timestep 0's rigid pose (rotation, translation) and a neutral face (zero expression, jaw,
/// neck and eyes), rendered with the run's options.
fn rigid_pose_render(run: &OpenRun, avatar: &Avatar, camera: &Camera) -> RgbImage {
    let rows: Vec<Tensor<2>> = avatar
        .head_values()
        .into_iter()
        .enumerate()
        .map(|(g, t)| {
            let row = t.slice(s![0..1, ..]);
            if g == head_group::ROTATION || g == head_group::TRANSLATION {
                row
            } else {
                row.zeros_like()
            }
        })
        .collect();
    let g = avatar.pose(&avatar.gaussian_values(), &rows, 0).0;
    let bg = Tensor::<1>::from_floats(run.background(), &Device::flex());
    let rgb = g.render(camera, bg, &run.render_options(), None).rgb;
    to_rgb8(&rgb.try_into_vec_as::<f32>().unwrap(), camera.width, camera.height)
}

fn max_difference(a: &RgbImage, b: &RgbImage) -> u8 {
    assert_eq!(a.dimensions(), b.dimensions());
    a.as_raw().iter().zip(b.as_raw()).map(|(x, y)| x.abs_diff(*y)).max().unwrap_or(0)
}

/// A front camera 1 m from the head centre at timestep 0, 128×128 pixels, focal 300 px, written as a JSON file.
fn front_camera(dir: &Path, avatar: &Avatar) -> (PathBuf, Camera) {
    let centre = avatar_centre(avatar, 0);
    let cam = Camera::look_at(centre + Vec3::Z, centre, Vec3::Y, 128, 128, 300.0, 300.0);
    let path = dir.join("front.json");
    std::fs::write(&path, serde_json::to_vec(&FrameCamera::from_camera(&cam)).unwrap()).unwrap();
    (path, cam)
}

/// Pixel position of a world point.
fn project(cam: &Camera, x: Vec3) -> glam::Vec2 {
    let p = cam.world_to_camera.transform_point3(x);
    glam::Vec2::new(cam.fx * p.x / p.z + cam.cx, cam.fy * p.y / p.z + cam.cy)
}

fn tempdir() -> tempfile::TempDir {
    tempfile::tempdir_in(small_fit::root()).unwrap()
}

/// A stacked GaussianAvatars motion file (no `shape`: another subject) with the given per-frame rigid poses and
/// `n_expr` expression coefficients per frame.
fn write_motion(path: &Path, poses: &[(Vec3, Vec3)], n_expr: usize) {
    let t = poses.len();
    let mut npz = Npz::new();
    let flat = |f: &dyn Fn(&(Vec3, Vec3)) -> Vec3| poses.iter().flat_map(|p| f(p).to_array()).collect::<Vec<f32>>();
    npz.insert("rotation".into(), NpyArray::f32(&[t, 3], flat(&|p| p.0)));
    npz.insert("translation".into(), NpyArray::f32(&[t, 3], flat(&|p| p.1)));
    npz.insert("neck_pose".into(), NpyArray::f32(&[t, 3], vec![0.0; t * 3]));
    npz.insert("jaw_pose".into(), NpyArray::f32(&[t, 3], vec![0.0; t * 3]));
    npz.insert("eyes_pose".into(), NpyArray::f32(&[t, 6], vec![0.0; t * 6]));
    npz.insert("expr".into(), NpyArray::f32(&[t, n_expr], vec![0.0; t * n_expr]));
    write_npz(path, &npz).unwrap();
}

/// Self-reenactment from the subject's own dataset, seen from its camera 8: the source is recognised as the same
/// subject, and each frame's silhouette matches the captured foreground mask of that camera and timestep
/// (training and held-out timesteps alike; measured IoU 0.83–0.84) better than any other timestep's mask does.
#[test]
fn self_reenactment_from_the_dataset_follows_the_captured_subject() {
    let dir = tempdir();
    let out = dir.path().join("self");
    let subject = small_fit::subject();
    animate_ok(&["--run", s(small_fit::run()), "--motion", s(subject), "--dataset-camera", "8", "--out", s(&out)]);
    let info = summary(&out);
    assert_eq!(info["reenactment"], "self");
    assert_eq!(info["motion_kind"], "dataset");
    assert_eq!(frame_count(&out), 3);
    let masks: Vec<Vec<bool>> = (0..3)
        .map(|t| {
            let m = image::open(subject.join(format!("fg_masks/{t:05}_08.png"))).unwrap().to_luma8();
            m.pixels().map(|p| p.0[0] > 127).collect()
        })
        .collect();
    let iou = |a: &[bool], b: &[bool]| {
        let inter = a.iter().zip(b).filter(|(x, y)| **x && **y).count();
        let union = a.iter().zip(b).filter(|(x, y)| **x || **y).count();
        inter as f64 / union.max(1) as f64
    };
    for t in 0..3 {
        let sil = silhouette(&frame(&out, t));
        let own = iou(&sil, &masks[t]);
        let others: Vec<f64> = (0..3).filter(|&u| u != t).map(|u| iou(&sil, &masks[u])).collect();
        eprintln!("timestep {t}: IoU with its own mask {own:.3}, with the others {others:.3?}");
        assert!(own > 0.8, "timestep {t}: IoU {own:.3}");
        assert!(others.iter().all(|&o| o < own), "timestep {t}: another timestep's mask fits better");
    }
}

/// Cross-reenactment from a stacked motion of another subject (neutral face) whose first pose is far from this
/// subject's: frame 0 has exactly the rigid head pose of the subject's own timestep 0 (re-anchored), and a 5 cm step of the source along its own x axis
/// (turned 1 rad about y at the start) moves the silhouette as the re-anchoring rule predicts — not as the raw
/// world step would. Forcing self-reenactment on the same motion applies the far pose as it is: the head leaves the
/// frame.
#[test]
fn cross_reenactment_reanchors_the_rigid_pose_and_follows_the_source_translation() {
    let dir = tempdir();
    let (run, avatar) = load(Variant::Final);
    let (camera_file, camera) = front_camera(dir.path(), &avatar);
    let r0 = Vec3::new(0.0, 1.0, 0.0);
    let t0 = Vec3::new(0.5, -0.2, 0.3);
    let step = Vec3::new(0.05, 0.0, 0.0);
    let source_step = Quat::from_scaled_axis(r0) * step; // the step along the source head's own x axis
    let motion = dir.path().join("motion.npz");
    write_motion(&motion, &[(r0, t0), (r0, t0 + source_step)], avatar.head.n_expr());
    let out = dir.path().join("cross");
    let cam = s(&camera_file);
    animate_ok(&["--run", s(small_fit::run()), "--motion", s(&motion), "--camera", cam, "--out", s(&out)]);
    assert_eq!(summary(&out)["reenactment"], "cross");
    let (f0, f1) = (frame(&out, 0), frame(&out, 1));
    let d0 = max_difference(&f0, &rigid_pose_render(&run, &avatar, &camera));
    assert!(d0 <= 1, "frame 0 is not timestep 0's head pose: differs by {d0} levels");

    // Expected: the subject's head moves by R_0 · (R_s,0ᵀ · step_world) = R_0 · step.
    let anchor = avatarback::animate::avatar_frames(&avatar)[0].clone();
    let moved = Quat::from_scaled_axis(Vec3::from(anchor.rotation)) * step;
    let centre = avatar_centre(&avatar, 0);
    let expected = project(&camera, centre + moved) - project(&camera, centre);
    let raw = project(&camera, centre + source_step) - project(&camera, centre);
    let ((c0, n0), (c1, n1)) = (centroid(&f0), centroid(&f1));
    let shift = c1 - c0;
    eprintln!("silhouette shift {shift} px, predicted {expected} px (raw world step: {raw} px); {n0} / {n1} pixels");
    assert!((shift - expected).length() < 0.15 * expected.length() + 0.5, "{shift} vs {expected}");
    assert!((shift - raw).length() > 0.3 * expected.length(), "the raw step would also match");

    let forced = dir.path().join("forced");
    animate_ok(&[
        "--run",
        s(small_fit::run()),
        "--motion",
        s(&motion),
        "--camera",
        cam,
        "--out",
        s(&forced),
        "--reenactment",
        "self",
        "--frames",
        "1",
    ]);
    let (_, n_forced) = centroid(&frame(&forced, 0));
    assert!(n_forced * 20 < n0, "self-reenactment kept the head in view: {n_forced} vs {n0} pixels");
}

/// Another subject's dataset drives the avatar as a cross-reenactment with one frame per timestep; resampled to 7
/// frames it starts and ends on the source's first and last pose; the GIF decodes to as many frames as there are
/// PNGs, of the same size and nearly the same colours, at 40 ms a frame; the MP4 (when ffmpeg exists) as many.
#[test]
fn another_subjects_dataset_drives_the_avatar_and_the_gif_holds_every_frame() {
    let dir = tempdir();
    let other = small_fit::capture("other", 11, 0.05, 4);
    let out = dir.path().join("other");
    let run = s(small_fit::run());
    animate_ok(&["--run", run, "--motion", s(&other), "--orbit", "20", "--resolution", "48x40", "--out", s(&out)]);
    assert_eq!(summary(&out)["reenactment"], "cross");
    assert_eq!(frame_count(&out), 4);
    let out7 = dir.path().join("other7");
    animate_ok(&[
        "--run",
        run,
        "--motion",
        s(&other),
        "--orbit",
        "20",
        "--resolution",
        "48x40",
        "--frames",
        "7",
        "--out",
        s(&out7),
    ]);
    assert_eq!(frame_count(&out7), 7);
    check_mp4(&out7, 7);
    assert_eq!(frame(&out7, 0), frame(&out, 0));
    // Frame 6 sees the last pose from azimuth 120°; frame 3 of the 4-frame run sees it from 60°, so compare poses
    // through a fixed camera instead: the same last pose rendered both ways.
    let last4 = dir.path().join("last4");
    let last7 = dir.path().join("last7");
    for (o, n) in [(&last4, "4"), (&last7, "7")] {
        animate_ok(&[
            "--run",
            run,
            "--motion",
            s(&other),
            "--orbit",
            "0",
            "--resolution",
            "48x40",
            "--frames",
            n,
            "--out",
            s(o),
        ]);
    }
    assert_eq!(frame(&last7, 6), frame(&last4, 3));

    let file = std::io::BufReader::new(std::fs::File::open(out7.join("animation.gif")).unwrap());
    let decoder = image::codecs::gif::GifDecoder::new(file).unwrap();
    let frames = image::AnimationDecoder::into_frames(decoder).collect_frames().unwrap();
    assert_eq!(frames.len(), 7);
    for (i, f) in frames.iter().enumerate() {
        let png = frame(&out7, i);
        assert_eq!(f.buffer().dimensions(), png.dimensions());
        let diff: f64 = f
            .buffer()
            .pixels()
            .zip(png.pixels())
            .map(|(a, b)| (0..3).map(|c| a.0[c].abs_diff(b.0[c]) as f64).sum::<f64>())
            .sum::<f64>()
            / (png.len() as f64);
        assert!(diff < 6.0, "GIF frame {i} differs from its PNG by {diff:.2} levels on average");
        let (num, den) = f.delay().numer_denom_ms();
        assert_eq!(num / den, 40, "25 fps is 40 ms per frame");
    }
}

/// With ffmpeg on the PATH the MP4 exists and holds every frame (when ffprobe can count them); without it the
/// summary says so and no MP4 is left.
fn check_mp4(dir: &Path, frames: usize) {
    let info = summary(dir);
    let mp4 = dir.join("animation.mp4");
    if info["mp4"] == true {
        assert!(mp4.is_file());
        let probe = std::process::Command::new("ffprobe")
            .args(["-v", "error", "-count_frames", "-select_streams", "v:0", "-show_entries"])
            .args(["stream=nb_read_frames", "-of", "csv=p=0"])
            .arg(&mp4)
            .output();
        if let Some(p) = probe.ok().filter(|p| p.status.success()) {
            assert_eq!(String::from_utf8_lossy(&p.stdout).trim(), frames.to_string(), "MP4 frame count");
        }
    } else {
        assert!(!mp4.exists(), "a failed MP4 was left behind");
        assert!(info["notes"].to_string().contains("MP4"), "{}", info["notes"]);
    }
    assert!(!dir.join(".ffmpeg.log").exists());
}

/// A run folder as the motion (here the run itself) is recognised as the same subject and reproduces the avatar's
/// own per-timestep parameters: every frame equals the avatar rendered at that timestep.
#[test]
fn a_run_as_the_motion_replays_its_avatars_timesteps() {
    let dir = tempdir();
    let (run, avatar) = load(Variant::Final);
    let (camera_file, camera) = front_camera(dir.path(), &avatar);
    let out = dir.path().join("replay");
    let r = s(small_fit::run());
    animate_ok(&["--run", r, "--motion", r, "--camera", s(&camera_file), "--out", s(&out)]);
    let info = summary(&out);
    assert_eq!((info["reenactment"].as_str(), info["motion_kind"].as_str()), (Some("self"), Some("run")));
    assert_eq!(frame_count(&out), avatar.num_timesteps());
    for t in 0..avatar.num_timesteps() {
        assert!(max_difference(&frame(&out, t), &direct_render(&run, &avatar, t, &camera)) <= 1, "timestep {t}");
    }
}

/// Side by side: twice the width, the baseline on the left and the final avatar on the right, each exactly what
/// animating that avatar alone gives. The run's baseline here is the fitted avatar with its colours inverted, so
/// the halves differ.
#[test]
fn side_by_side_shows_the_baseline_left_and_the_final_avatar_right() {
    let dir = tempdir();
    let run_dir = dir.path().join("run");
    common::copy_dir(small_fit::run(), &run_dir);
    let (_, mut baseline) = load(Variant::Final);
    let dc = &mut baseline.gaussians[avatarback::avatar::model::group::SH_DC];
    dc.value = dc.value.clone().neg();
    std::fs::create_dir_all(run_dir.join("baseline")).unwrap();
    avatarback::avatar::export::write_avatar(&run_dir.join("baseline/avatar.safetensors"), &baseline).unwrap();
    let motion = small_fit::subject();
    let common_args = |out: &Path| {
        vec![
            "--run".to_string(),
            s(&run_dir).into(),
            "--motion".into(),
            s(motion).into(),
            "--orbit".into(),
            "45".into(),
            "--resolution".into(),
            "40x32".into(),
            "--out".into(),
            s(out).into(),
        ]
    };
    let run_with = |out: &Path, extra: &[&str]| {
        let mut a = common_args(out);
        a.extend(extra.iter().map(ToString::to_string));
        animate_ok(&a.iter().map(String::as_str).collect::<Vec<_>>());
    };
    let (both, left, right) = (dir.path().join("both"), dir.path().join("left"), dir.path().join("right"));
    run_with(&both, &["--side-by-side"]);
    run_with(&left, &["--variant", "baseline"]);
    run_with(&right, &["--variant", "final"]);
    assert_eq!(summary(&both)["variants"], serde_json::json!(["baseline", "final"]));
    for i in 0..3 {
        let (b, l, r) = (frame(&both, i), frame(&left, i), frame(&right, i));
        assert_eq!(b.dimensions(), (80, 32));
        assert_eq!(image::imageops::crop_imm(&b, 0, 0, 40, 32).to_image(), l, "frame {i}: left half");
        assert_eq!(image::imageops::crop_imm(&b, 40, 0, 40, 32).to_image(), r, "frame {i}: right half");
        assert_ne!(l, r);
    }
}

/// Bad input: a missing run, a motion whose expression size does not fit the head model, a camera index the
/// dataset lacks, side by side without a baseline, a zero resolution, a full disk — each exits with 2 and one line
/// naming the problem, and leaves no output folder (nor a temporary one) behind.
#[test]
fn bad_inputs_exit_2_with_one_line_and_no_partial_output() {
    let dir = tempdir();
    let run = s(small_fit::run());
    let subject = s(small_fit::subject());
    let wrong_expr = dir.path().join("wrong_expr.npz");
    write_motion(&wrong_expr, &[(Vec3::ZERO, Vec3::ZERO); 2], 5);
    let missing = dir.path().join("no_run");
    let cases: Vec<(&str, Vec<&str>, &str)> = vec![
        ("missing run", vec!["--run", s(&missing), "--motion", subject], "no such run folder"),
        ("expression size", vec!["--run", run, "--motion", s(&wrong_expr)], "5 expression coefficients"),
        ("camera index", vec!["--run", run, "--motion", subject, "--dataset-camera", "99"], "camera 99"),
        ("no baseline", vec!["--run", run, "--motion", subject, "--side-by-side"], "baseline"),
        ("resolution", vec!["--run", run, "--motion", subject, "--resolution", "0x10"], "--resolution"),
        ("missing motion", vec!["--run", run, "--motion", s(&missing)], "no such motion"),
    ];
    for (what, mut args, says) in cases {
        let out = dir.path().join(what.replace(' ', "_"));
        args.extend(["--out", s(&out)]);
        let (code, err) = animate(&args);
        assert_eq!(code, Some(2), "{what}: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{what}: {err}");
        assert!(err.starts_with("error: ") && err.contains(says), "{what}: {err}");
        assert!(!out.exists(), "{what}: output written");
    }
    // A full disk (files limited to 64 KiB, SIGXFSZ ignored so writes fail with EFBIG) is reported the same way.
    let full = dir.path().join("full");
    let limited = std::process::Command::new("bash")
        .args(["-c", "trap '' XFSZ; ulimit -f 64; exec \"$0\" \"$@\"", BIN, "animate", "--quiet", "--run", run])
        .args(["--motion", subject, "--frames", "12", "--resolution", "200x200", "--out", s(&full)])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&limited.stderr);
    assert_eq!(limited.status.code(), Some(2), "full disk: {err}");
    assert_eq!(err.trim_end().lines().count(), 1, "full disk: {err}");
    assert!(err.contains("cannot write") && !full.exists(), "full disk: {err}");
    let leftovers: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().contains("partial"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
}
