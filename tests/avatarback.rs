//! The AvatarBack stages of `fit` end to end on a tiny capture with the tiny PanoHead fixture as the prior (a random
//! generator: this checks plumbing, cameras, shapes and resume, not quality): reconstruct → ssg → synthesize →
//! refine writes every artifact, the pseudo-view cameras sit on the generator's orbit around the head, and a
//! process SIGKILLed inside or between the new stages resumes to byte-identical outputs.

mod common;

use std::path::{Path, PathBuf};

use avatarback::avatar::FitConfig;
use avatarback::pipeline::artifacts::{Alignment, PseudoViews};
use common::tiny_run::{capture, config};

const BIN: &str = env!("CARGO_BIN_EXE_avatarback");

fn fit(dir: &Path, data: &Path, out: &str, kill_at: Option<&str>) -> std::process::Output {
    fit_with(&config(), dir, data, out, kill_at)
}

fn fit_with(cfg: &FitConfig, dir: &Path, data: &Path, out: &str, kill_at: Option<&str>) -> std::process::Output {
    let cfg_path = dir.join(format!("{out}.toml"));
    std::fs::write(&cfg_path, cfg.to_toml()).unwrap();
    let mut c = std::process::Command::new(BIN);
    c.args(["fit", "--quiet", "--config"]).arg(&cfg_path).arg("--data").arg(data).arg("--out").arg(dir.join(out));
    c.env_remove(avatarback::failpoint::KILL_AT_VAR);
    if let Some(point) = kill_at {
        c.env(avatarback::failpoint::KILL_AT_VAR, point);
    }
    c.output().unwrap()
}

const OUTPUTS: [&str; 12] = [
    "ssg/w.safetensors",
    "ssg/generator.safetensors",
    "ssg/generator.json",
    "synthesize/views.json",
    "synthesize/pseudo_views.png",
    "refine/alignment.json",
    "avatar.safetensors",
    "point_cloud.ply",
    "metrics.json",
    "baseline/metrics.json",
    "baseline/avatar.safetensors",
    "comparison.png",
];

#[test]
fn the_avatarback_stages_run_end_to_end_and_resume_after_sigkill() {
    let dir = tempfile::tempdir().unwrap();
    let data = capture(dir.path());
    let straight = fit(dir.path(), &data, "straight", None);
    assert!(straight.status.success(), "{}", String::from_utf8_lossy(&straight.stderr));
    let run = dir.path().join("straight/ab");
    for f in OUTPUTS {
        assert!(run.join(f).is_file(), "missing {f}");
    }
    // Three pseudo views (90°, 180°, 270°) on the generator's orbit: their optical axes meet in one point (the
    // generator's pivot, wherever the head's pose put it), each camera 2.7 generator units = 2.7 / 1.6 m from it.
    let pseudo = PseudoViews::load(&run.join("synthesize")).unwrap();
    assert_eq!(pseudo.views.iter().map(|v| v.azimuth_deg).collect::<Vec<_>>(), vec![90.0, 180.0, 270.0]);
    let (mut m, mut rhs) = (glam::Mat3::ZERO, glam::Vec3::ZERO);
    let axes: Vec<(glam::Vec3, glam::Vec3)> = pseudo
        .views
        .iter()
        .map(|v| {
            let c2w = v.camera.world_to_camera.inverse();
            (c2w.w_axis.truncate(), c2w.z_axis.truncate().normalize())
        })
        .collect();
    for (c, d) in &axes {
        let p = glam::Mat3::IDENTITY - glam::Mat3::from_cols(*d * d.x, *d * d.y, *d * d.z);
        m += p;
        rhs += p * *c;
    }
    let pivot = m.inverse() * rhs;
    for (c, d) in &axes {
        let miss = (*c + *d * d.dot(pivot - *c) - pivot).length();
        assert!(miss < 1e-3, "an optical axis misses the common point by {miss} m");
        assert!(((pivot - *c).length() - 2.7 / 1.6).abs() < 1e-3, "camera {c} is {} m away", (pivot - *c).length());
    }
    // The 180° camera looks at the back of the head: from behind (−z, the face looks along +z).
    let back = axes[1].0;
    assert!(back.z < pivot.z - 1.5, "the 180° view is not behind the head: {back} vs pivot {pivot}");
    let a = Alignment::load(&run.join("refine")).unwrap();
    assert!(a.scale.iter().chain(&a.rotation).chain(&a.translation).all(|v| v.is_finite()));
    fitted_views_land_on_the_head(&run, &data);

    use std::os::unix::process::ExitStatusExt;
    // ckpt-00000012 is written only by refine (12 iterations; reconstruct writes 5, 10, …, 30).
    for point in ["stage-done:ssg", "stage-done:synthesize", "write:ckpt-00000012.safetensors"] {
        let out = format!("killed-{}", point.replace([':', '.'], "_"));
        let killed = fit(dir.path(), &data, &out, Some(point));
        assert_eq!(killed.status.signal(), Some(9), "{point}: not killed ({:?})", killed.status);
        let run_dir = dir.path().join(&out).join("ab");
        resume(&run_dir, point);
        if point.starts_with("write:") {
            let done: serde_json::Value =
                serde_json::from_slice(&std::fs::read(run_dir.join("refine/done.json")).unwrap()).unwrap();
            assert_eq!(done["resumed_from_step"], 10, "{point}: resumed from the wrong checkpoint");
            assert_eq!(done["iterations_last_session"], 2, "{point}");
        }
        for f in OUTPUTS {
            let a = std::fs::read(run.join(f)).unwrap();
            let b = std::fs::read(run_dir.join(f)).unwrap_or_else(|e| panic!("{point}: {f}: {e}"));
            assert!(a == b, "{point}: {f} differs after SIGKILL and resume");
        }
    }
}

/// Resumes `run_dir` (no failpoint) and asserts it finished.
fn resume(run_dir: &Path, what: &str) {
    let resumed = std::process::Command::new(BIN)
        .args(["fit", "--quiet", "--resume"])
        .arg(run_dir)
        .env_remove(avatarback::failpoint::KILL_AT_VAR)
        .output()
        .unwrap();
    assert!(resumed.status.success(), "{what}: {}", String::from_utf8_lossy(&resumed.stderr));
}

const LOOP_OUTPUTS: [&str; 9] = [
    "ssg/w.safetensors",
    "ssg-2/w.safetensors",
    "ssg-2/generator.safetensors",
    "synthesize-2/views.json",
    "refine/alignment.json",
    "refine-2/alignment.json",
    "avatar.safetensors",
    "metrics.json",
    "comparison.png",
];

#[test]
fn two_rounds_of_the_closed_loop_in_the_joint_mode_run_and_resume_after_sigkill() {
    let dir = tempfile::tempdir().unwrap();
    let data = capture(dir.path());
    let mut cfg = config();
    cfg.avatarback.rounds = 2;
    cfg.avatarback.refine.mode = avatarback::pipeline::avatarback::config::RefineMode::Joint;
    let straight = fit_with(&cfg, dir.path(), &data, "loop", None);
    assert!(straight.status.success(), "{}", String::from_utf8_lossy(&straight.stderr));
    let run = dir.path().join("loop/ab");
    for f in LOOP_OUTPUTS {
        assert!(run.join(f).is_file(), "missing {f}");
    }
    let done = |stage: &str| -> serde_json::Value {
        serde_json::from_slice(&std::fs::read(run.join(stage).join("done.json")).unwrap()).unwrap()
    };
    assert_eq!(done("ssg-2")["round"], 2);
    assert_eq!(done("refine-2")["round"], 2);
    assert_eq!(done("refine-2")["mode"], "joint");
    // Round 2 inverts on renders of the avatar round 1 refined, so its latent differs from round 1's.
    let (w1, w2) = (
        std::fs::read(run.join("ssg/w.safetensors")).unwrap(),
        std::fs::read(run.join("ssg-2/w.safetensors")).unwrap(),
    );
    assert!(w1 != w2, "round 2 inverted exactly what round 1 did");
    // Round 2's alignment continues from round 1's (ASA starts where the previous round ended).
    let (a1, a2) = (Alignment::load(&run.join("refine")).unwrap(), Alignment::load(&run.join("refine-2")).unwrap());
    assert!(a1 != Alignment::identity() && a2 != a1, "{a1:?} / {a2:?}");
    // The joint term checkpoints the generator's and refiner's weights it trains.
    let ckpt = std::fs::read(run.join("refine/checkpoints/ckpt-00000012.safetensors")).unwrap();
    let st = safetensors::SafeTensors::deserialize(&ckpt).unwrap();
    let names: Vec<String> = st.names().into_iter().map(String::from).collect();
    for part in
        ["terms/joint_pseudo_views/w/value", "terms/joint_pseudo_views/generator/", "terms/joint_pseudo_views/refiner/"]
    {
        assert!(names.iter().any(|n| n.starts_with(part)), "the joint checkpoint has no {part}");
    }

    use std::os::unix::process::ExitStatusExt;
    // The first ckpt-00000012 is round 1's joint refine (reconstruct writes 5, 10, …, 30).
    for point in ["write:ckpt-00000012.safetensors", "stage-done:synthesize-2"] {
        let out = format!("loop-killed-{}", point.replace([':', '.'], "_"));
        let killed = fit_with(&cfg, dir.path(), &data, &out, Some(point));
        assert_eq!(killed.status.signal(), Some(9), "{point}: not killed ({:?})", killed.status);
        let run_dir = dir.path().join(&out).join("ab");
        resume(&run_dir, point);
        for f in LOOP_OUTPUTS {
            let a = std::fs::read(run.join(f)).unwrap();
            let b = std::fs::read(run_dir.join(f)).unwrap_or_else(|e| panic!("{point}: {f}: {e}"));
            assert!(a == b, "{point}: {f} differs after SIGKILL and resume");
        }
    }
}

/// `eval-prior --run`'s view of fit's avatars (`ssg::fitted_views`): the baseline rendered from the generator camera
/// of the capture's front validation view (that view reframed onto the generator's orbit) covers the head where the
/// reframed photograph shows it.
fn fitted_views_land_on_the_head(run: &Path, data: &Path) {
    use avatarback::avatar::subject::load_subject;
    use avatarback::data::population::GeneratorFrame;
    use avatarback::head::HeadModel;
    use avatarback::ssg::invert::views::{view_from_camera, Orbit};
    use rand::SeedableRng;
    let device = burn::prelude::Device::flex();
    let subject = load_subject(data, HeadModel::procedural(&device), true).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let posed_by = avatarback::avatar::Avatar::new(subject.head.clone(), &subject.flame, 0, &mut rng).unwrap();
    let t0 = subject.train.iter().map(|v| v.timestep).min().unwrap();
    let val = subject.val.iter().find(|v| v.timestep == t0).expect("a validation view at the first timestep");
    let frame = GeneratorFrame::PROCEDURAL;
    let to_gen = avatarback::pipeline::avatarback::frames::world_to_generator(&posed_by, &frame, t0);
    let orbit = Orbit { pivot: glam::Vec3::ZERO, radius: 2.7 };
    let rgb: Vec<f32> = val.image.clone().try_into_vec_as::<f32>().unwrap();
    let photo = view_from_camera("val", &rgb, None, &val.camera, to_gen, orbit, 32, [1.0; 3]);
    let seen = avatarback::ssg::fitted_views::fitted_views(
        run,
        "baseline/point_cloud.ply",
        &[photo.label],
        &frame,
        32,
        &device,
    )
    .unwrap()
    .remove(0);
    let n = 32 * 32;
    let head = |planar: &[f32], unit: bool| -> Vec<bool> {
        (0..n)
            .map(|i| (0..3).any(|c| if unit { planar[c * n + i] } else { (planar[c * n + i] + 1.0) * 0.5 } < 0.85))
            .collect()
    };
    let (a, b) = (head(&seen, true), head(&photo.image, false));
    let inter = a.iter().zip(&b).filter(|(x, y)| **x && **y).count() as f32;
    let union = a.iter().zip(&b).filter(|(x, y)| **x || **y).count() as f32;
    assert!(union > 50.0, "no head in either view");
    assert!(inter / union > 0.7, "head silhouettes overlap by {:.2} (IoU)", inter / union);
    eprintln!("fitted view vs reframed photograph: silhouette IoU {:.3} over {union} pixels", inter / union);
}

/// `fit --init-from` a GaussianAvatars export of a run's baseline: `reconstruct` does not run, the baseline outputs
/// score as the original baseline did, the AvatarBack stages complete on it, and a run SIGKILLed after `ssg`
/// re-imports the same avatar on resume and ends byte-identical to the uninterrupted one.
#[test]
fn fit_init_from_a_gaussian_avatars_export_runs_the_avatarback_stages_on_it() {
    let dir = tempfile::tempdir().unwrap();
    let data = capture(dir.path());
    let orig = fit(dir.path(), &data, "orig", None);
    assert!(orig.status.success(), "{}", String::from_utf8_lossy(&orig.stderr));
    let run = dir.path().join("orig/ab");
    let ga = dir.path().join("ga");
    let export = std::process::Command::new(BIN)
        .args(["export", "--format", "gaussian-avatars", "--variant", "baseline", "--run"])
        .arg(&run)
        .arg("--out")
        .arg(&ga)
        .output()
        .unwrap();
    assert!(export.status.success(), "{}", String::from_utf8_lossy(&export.stderr));
    let cfg_path = dir.path().join("from_ga.toml");
    std::fs::write(&cfg_path, config().to_toml()).unwrap();
    let from_ga = |out: &str, kill_at: Option<&str>| {
        let mut c = std::process::Command::new(BIN);
        c.args(["fit", "--quiet", "--config"]).arg(&cfg_path).arg("--data").arg(&data);
        c.arg("--init-from").arg(&ga).arg("--out").arg(dir.path().join(out));
        c.env_remove(avatarback::failpoint::KILL_AT_VAR);
        if let Some(point) = kill_at {
            c.env(avatarback::failpoint::KILL_AT_VAR, point);
        }
        c.output().unwrap()
    };
    let straight = from_ga("from_ga", None);
    assert!(straight.status.success(), "{}", String::from_utf8_lossy(&straight.stderr));
    let new = dir.path().join("from_ga/ab");
    assert!(!new.join("reconstruct").exists(), "reconstruct ran although the avatar was given");
    for f in ["ssg/w.safetensors", "synthesize/views.json", "refine/alignment.json", "metrics.json", "comparison.png"] {
        assert!(new.join(f).is_file(), "missing {f}");
    }
    let json = |p: PathBuf| -> serde_json::Value { serde_json::from_slice(&std::fs::read(p).unwrap()).unwrap() };
    let (a, b) = (json(run.join("baseline/metrics.json")), json(new.join("baseline/metrics.json")));
    for split in ["val", "test", "back"] {
        let (x, y) = (a[split]["psnr"].as_f64().unwrap(), b[split]["psnr"].as_f64().unwrap());
        assert!((x - y).abs() < 0.01, "{split}: imported baseline {y} dB vs original {x} dB");
    }

    use std::os::unix::process::ExitStatusExt;
    let killed = from_ga("killed", Some("stage-done:ssg"));
    assert_eq!(killed.status.signal(), Some(9), "not killed: {:?}", killed.status);
    resume(&dir.path().join("killed/ab"), "init-from");
    for f in ["avatar.safetensors", "metrics.json", "refine/alignment.json"] {
        let (x, y) =
            (std::fs::read(new.join(f)).unwrap(), std::fs::read(dir.path().join("killed/ab").join(f)).unwrap());
        assert!(x == y, "{f} differs after SIGKILL and resume of an --init-from run");
    }
}

/// Every AvatarBack stage runs with the SurFhead avatar through the same interfaces: reconstruct (surfels, geometry
/// losses, blend weights) → ssg on its renders → synthesize → refine with ASA; the outputs include the rendered
/// normals, the PLY is in the 2DGS layout, and a process SIGKILLed while refine writes a checkpoint resumes from the
/// one before to byte-identical outputs.
#[test]
fn the_avatarback_stages_run_on_a_surfhead_avatar_and_resume_after_sigkill() {
    let dir = tempfile::tempdir().unwrap();
    let data = capture(dir.path());
    let mut cfg = config();
    cfg.avatar.kind = avatarback::avatar::kind::KindName::Surfhead;
    cfg.train.surfel.dist_from_iter = 5;
    cfg.train.surfel.normal_from_iter = 10;
    let straight = fit_with(&cfg, dir.path(), &data, "surf", None);
    assert!(straight.status.success(), "{}", String::from_utf8_lossy(&straight.stderr));
    let run = dir.path().join("surf/ab");
    for f in OUTPUTS.iter().chain(&["normals.png", "baseline/normals.png"]) {
        assert!(run.join(f).is_file(), "missing {f}");
    }
    let metrics: serde_json::Value = serde_json::from_slice(&std::fs::read(run.join("metrics.json")).unwrap()).unwrap();
    assert_eq!(metrics["primitives"], "surfels");
    assert_eq!(avatarback::splat::ply::ply_scale_count(&run.join("point_cloud.ply")).unwrap(), 2);
    let ckpt = avatarback::avatar::checkpoint::load_latest(&run.join("refine/checkpoints")).checkpoint.unwrap();
    assert!(ckpt.tensors.contains_key("gaussians/blend_weights/value"), "the refined avatar keeps its blend weights");

    use std::os::unix::process::ExitStatusExt;
    let point = "write:ckpt-00000012.safetensors";
    let killed = fit_with(&cfg, dir.path(), &data, "surf-killed", Some(point));
    assert_eq!(killed.status.signal(), Some(9), "not killed ({:?})", killed.status);
    let run_dir = dir.path().join("surf-killed/ab");
    resume(&run_dir, point);
    let done: serde_json::Value =
        serde_json::from_slice(&std::fs::read(run_dir.join("refine/done.json")).unwrap()).unwrap();
    assert_eq!((done["resumed_from_step"].clone(), done["iterations_last_session"].clone()), (10.into(), 2.into()));
    for f in OUTPUTS.iter().chain(&["normals.png"]) {
        let (a, b) = (std::fs::read(run.join(f)).unwrap(), std::fs::read(run_dir.join(f)).unwrap());
        assert!(a == b, "{f} differs after SIGKILL and resume");
    }
}
