//! The avatar end to end: binding geometry, densification bookkeeping, training on a tiny procedural capture,
//! and exact resume (in-process and through `fit` with a corrupted newest checkpoint).

mod common;
use common::files_under;

use std::path::Path;

use avatarback::avatar::binding::{face_frames, world_pose};
use avatarback::avatar::checkpoint::{load_latest, write_checkpoint};
use avatarback::avatar::densify::face_counts;
use avatarback::avatar::optim::ParamGroup;
use avatarback::avatar::subject::{load_subject, Subject};
use avatarback::avatar::terms::{LossTerm, LrSchedule, StepContext, TermParameter};
use avatarback::avatar::train::Recipe;
use avatarback::avatar::{Avatar, FitConfig, Trainer};
use avatarback::head::HeadModel;
use avatarback::pipeline::resources::Resources;
use avatarback::pipeline::terms::build_terms;
use avatarback::pipeline::{fit, FitOptions};
use burn::prelude::*;
use glam::{Mat3, Quat, Vec3};

fn rows(t: Tensor<2>, cols: usize) -> Vec<Vec<f32>> {
    t.try_into_vec_as::<f32>().unwrap().chunks(cols).map(<[f32]>::to_vec).collect()
}

fn table(data: &[f32], cols: usize, device: &Device) -> Tensor<2> {
    Tensor::from_data(TensorData::new(data.to_vec(), [data.len() / cols, cols]), device)
}

/// Posed Gaussians follow their faces: moving the mesh by x ↦ s·R·x + t moves every bound Gaussian's mean the
/// same way, multiplies its scale by s and composes its rotation with R.
#[test]
fn posed_gaussians_follow_their_faces_under_rotation_and_scaling() {
    let device = Device::flex();
    let verts = [[0.0, 0.0, 0.0], [0.02, 0.001, 0.0], [0.003, 0.017, 0.002], [0.01, 0.01, 0.03]];
    let faces = Tensor::<1, Int>::from_ints([0, 1, 2, 0, 3, 1, 1, 3, 2], &device);
    let binding = Tensor::<1, Int>::from_ints([0, 1, 2, 2, 0], &device);
    let local_means =
        table(&[0.1, -0.2, 0.3, 0.0, 0.0, 0.0, -0.5, 0.4, 0.2, 0.3, 0.3, -0.1, 1.0, 0.0, 0.0], 3, &device);
    let local_quats = table(
        &[1.0, 0.0, 0.0, 0.0, 0.9, 0.1, -0.2, 0.3, 0.5, 0.5, 0.5, 0.5, 0.2, 0.0, 1.0, 0.0, 0.7, -0.7, 0.1, 0.0],
        4,
        &device,
    );
    let local_scales =
        table(&[0.0, -1.0, 0.5, -2.0, -2.0, -2.0, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0, -0.3, 0.4, -0.5], 3, &device);
    let pose = |v: &[[f32; 3]]| {
        let flat: Vec<f32> = v.iter().flatten().copied().collect();
        let frames = face_frames(table(&flat, 3, &device), faces.clone());
        world_pose(&frames, binding.clone(), local_means.clone(), local_quats.clone(), local_scales.clone())
    };
    let before = pose(&verts);
    let (s, rot, t) =
        (2.5f32, Quat::from_axis_angle(Vec3::new(0.3, -1.0, 0.4).normalize(), 1.9), Vec3::new(0.1, -0.3, 0.7));
    let moved: Vec<[f32; 3]> = verts.iter().map(|v| (s * (rot * Vec3::from(*v)) + t).to_array()).collect();
    let after = pose(&moved);

    let (m0, m1) = (rows(before.means, 3), rows(after.means, 3));
    let (q0, q1) = (rows(before.quats, 4), rows(after.quats, 4));
    let (s0, s1) = (rows(before.log_scales, 3), rows(after.log_scales, 3));
    for i in 0..5 {
        let expect = s * (rot * Vec3::from_slice(&m0[i])) + t;
        assert!((expect - Vec3::from_slice(&m1[i])).length() < 1e-5, "mean {i}: {expect:?} vs {:?}", m1[i]);
        for a in 0..3 {
            assert!((s1[i][a] - s0[i][a] - s.ln()).abs() < 1e-4, "scale {i}");
        }
        let qa = Quat::from_xyzw(q0[i][1], q0[i][2], q0[i][3], q0[i][0]).normalize();
        let qb = Quat::from_xyzw(q1[i][1], q1[i][2], q1[i][3], q1[i][0]).normalize();
        let expect = Mat3::from_quat(rot * qa);
        let got = Mat3::from_quat(qb);
        assert!(expect.abs_diff_eq(got, 1e-4), "rotation {i}: {expect:?} vs {got:?}");
    }
}

/// A short config for the tiny capture: densification, an opacity reset and the SH ramp all happen early.
fn tiny_config(iterations: u64) -> FitConfig {
    let mut cfg = FitConfig::demo();
    cfg.stages = vec!["reconstruct".into()];
    let t = &mut cfg.train;
    t.iterations = iterations;
    t.position_lr_max_steps = iterations;
    t.sh_increase_interval = 20;
    t.densify_from_iter = 20;
    t.densification_interval = 15;
    t.densify_until_iter = iterations;
    t.opacity_reset_interval = 40;
    t.log_interval = 5;
    cfg.checkpoint.interval = 10;
    cfg.checkpoint.keep = 2;
    cfg.eval.interval = 30;
    cfg.eval.turntable_frames = 2;
    cfg.eval.turntable_resolution = 24;
    cfg.eval.turntable_focal = 80.0;
    cfg
}

fn subject(device: &Device) -> Subject {
    load_subject(common::tiny_capture::dir(), HeadModel::procedural(device), true).expect("subject")
}

fn trainer(cfg: &FitConfig, subject: &Subject) -> Trainer {
    let terms = build_terms(&cfg.extra_losses, &Resources::default()).unwrap();
    trainer_with_terms(cfg, subject, terms)
}

fn trainer_with_terms(cfg: &FitConfig, subject: &Subject, terms: Vec<Box<dyn LossTerm>>) -> Trainer {
    let mut rng = Trainer::seeded_rng(cfg.seed);
    let avatar = Avatar::new(subject.head.clone(), &subject.flame, cfg.train.sh_degree, &mut rng).unwrap();
    let recipe = Recipe { train: &cfg.train, render: &cfg.render };
    Trainer::new(avatar, recipe, subject.train.clone(), subject.extent, terms, rng).unwrap()
}

/// Densification keeps every group, the binding and the statistics the same length, never empties a face, and
/// new Gaussians keep their parent's face.
#[test]
fn densification_keeps_bindings_consistent() {
    let device = Device::flex();
    let subject = subject(&device);
    let mut cfg = tiny_config(60);
    cfg.train.densify_grad_threshold = 1e-7; // densify almost everything hot, to exercise clone and split
    let mut tr = trainer(&cfg, &subject);
    let faces = subject.head.num_faces();
    let mut densified = 0;
    while !tr.finished() {
        let r = tr.step();
        if let Some((cloned, split, _)) = r.densified {
            densified += cloned + split;
        }
        let n = tr.avatar.len();
        assert_eq!(tr.avatar.binding().len(), n);
        for g in &tr.avatar.gaussians {
            assert_eq!(g.rows(), n, "group {}", g.name);
            assert_eq!(g.m.dims()[0], n);
        }
        assert!(tr.avatar.binding().iter().all(|&b| (b as usize) < faces));
        assert!(face_counts(tr.avatar.binding(), faces).iter().all(|&c| c > 0), "a face lost all its Gaussians");
    }
    assert!(densified > 0, "the test config should densify");
    assert!(tr.avatar.len() > faces);
}

/// The tiny capture trains: front validation PSNR rises from about 15 dB to above 23 dB (measured: 25.0) within
/// 300 iterations at 96×66 pixels.
#[test]
fn tiny_capture_trains_to_a_useful_psnr() {
    let device = Device::flex();
    let subject = subject(&device);
    let mut cfg = tiny_config(300);
    // Plain optimisation of the initial Gaussians (densification and its white-background opacity reset are
    // covered by the other tests): no density control, no opacity reset.
    cfg.train.densify_from_iter = 100_000;
    cfg.train.opacity_reset_interval = 100_000;
    cfg.train.sh_increase_interval = 50;
    let mut tr = trainer(&cfg, &subject);
    let opts = tr.render_options();
    let bg = tr.background();
    let start = avatarback::avatar::evaluate::evaluate_views(&tr.avatar, &subject.val, &bg, &opts).unwrap();
    while !tr.finished() {
        tr.step();
    }
    let opts = tr.render_options();
    let end = avatarback::avatar::evaluate::evaluate_views(&tr.avatar, &subject.val, &bg, &opts).unwrap();
    eprintln!("val PSNR {:.2} -> {:.2} dB, SSIM {:.4} -> {:.4}", start.psnr, end.psnr, start.ssim, end.ssim);
    assert!(end.psnr > 23.0, "val PSNR {:.2}", end.psnr);
    assert!(end.psnr > start.psnr + 6.0);
}

/// The `pseudo_views` term supervises the avatar from cameras the training views never had: given pseudo views
/// (here the capture's held-out back views, standing in for generated ones) handed over as a stage resource, the back
/// of the head gets much closer to them than training on the frontal views alone.
#[test]
fn pseudo_views_from_a_resource_supervise_the_back_of_the_head() {
    use avatarback::avatar::config::LossTermSpec;
    use avatarback::pipeline::artifacts::{PseudoView, PseudoViews};
    let device = Device::flex();
    let subject = subject(&device);
    let back = avatarback::avatar::subject::load_back_views(common::tiny_capture::dir(), &device, true).unwrap();
    assert!(!back.is_empty());
    let to_u8 = |v: f32| (v.clamp(0.0, 1.0) * 255.0 + 0.5) as u8;
    let views = back
        .iter()
        .map(|v| {
            let [h, w, _] = v.image.dims();
            let data: Vec<u8> = v.image.clone().try_into_vec_as::<f32>().unwrap().into_iter().map(to_u8).collect();
            PseudoView {
                image: image::RgbImage::from_raw(w as u32, h as u32, data).unwrap(),
                mask: image::GrayImage::from_pixel(w as u32, h as u32, image::Luma([255])),
                camera: v.camera,
                timestep: v.timestep,
                azimuth_deg: 180.0,
                pitch_deg: 0.0,
            }
        })
        .collect();
    let resources = Resources { pseudo_views: Some(PseudoViews { views }), ..Resources::default() };
    let mut cfg = tiny_config(120);
    cfg.train.densify_from_iter = 100_000;
    let back_psnr = |terms| {
        let mut tr = trainer_with_terms(&cfg, &subject, terms);
        while !tr.finished() {
            tr.step();
        }
        avatarback::avatar::evaluate::evaluate_views(&tr.avatar, &back, &tr.background(), &tr.render_options())
            .unwrap()
            .psnr
    };
    let frontal = back_psnr(Vec::new());
    let spec = LossTermSpec { kind: "pseudo_views".into(), weight: 1.0, options: Default::default() };
    let supervised = back_psnr(build_terms(&[spec], &resources).unwrap());
    eprintln!("back PSNR: frontal only {frontal:.2} dB, with pseudo views {supervised:.2} dB");
    assert!(supervised > frontal + 2.0, "{frontal:.2} -> {supervised:.2} dB");
}

/// Train k steps, checkpoint to disk, reload into a fresh trainer, continue: bitwise equal to a straight run, on
/// both CPU backends.
#[test]
fn resumed_training_is_bitwise_identical() {
    #[allow(deprecated)]
    for device in [Device::flex(), Device::ndarray()] {
        resume_in_process(&device);
    }
}

fn resume_in_process(device: &Device) {
    let subject = subject(device);
    let cfg = tiny_config(70);
    let mut straight = trainer(&cfg, &subject);
    while !straight.finished() {
        straight.step();
    }
    let dir = tempfile::tempdir().unwrap();
    let mut first = trainer(&cfg, &subject);
    for _ in 0..33 {
        first.step();
    }
    write_checkpoint(dir.path(), &first.to_checkpoint(), 2).unwrap();
    drop(first);
    let loaded = load_latest(dir.path()).checkpoint.expect("checkpoint");
    assert_eq!(loaded.step, 33);
    let mut resumed = trainer(&cfg, &subject);
    resumed.restore(&loaded).unwrap();
    assert_eq!(resumed.step_count(), 33, "the restored trainer continues at the checkpoint's iteration");
    let mut ran = 0;
    while !resumed.finished() {
        resumed.step();
        ran += 1;
    }
    assert_eq!(ran, 70 - 33);
    let (a, b) = (straight.to_checkpoint(), resumed.to_checkpoint());
    assert_eq!(a.tensors.keys().collect::<Vec<_>>(), b.tensors.keys().collect::<Vec<_>>());
    for (name, t) in &a.tensors {
        assert!(t == &b.tensors[name], "tensor {name} differs after resume");
    }
    assert_eq!(a.state, b.state);
    assert!(straight.avatar.len() != subject.head.num_faces(), "the window should include densification");
}

/// A term that owns a parameter: a per-channel colour gain g, loss = L1(g ⊙ render, target). The trainer must make
/// g a leaf, send it the gradient of the same backward, step it with its own cosine schedule, and carry it through a
/// checkpoint so a resumed run matches a straight one bit for bit.
struct ColourGain {
    params: Vec<TermParameter>,
}

impl ColourGain {
    fn new(device: &Device) -> Self {
        let value = Tensor::<2>::from_floats([[0.7, 1.0, 1.3]], device);
        let schedule = LrSchedule::Cosine { lr: 0.005, min_lr: 0.0, steps: 40 };
        Self { params: vec![TermParameter { group: ParamGroup::new("gain", value), schedule }] }
    }
}

impl LossTerm for ColourGain {
    fn name(&self) -> &str {
        "colour_gain"
    }
    fn weight(&self) -> f64 {
        0.5
    }
    fn parameters(&self) -> &[TermParameter] {
        &self.params
    }
    fn parameters_mut(&mut self) -> &mut [TermParameter] {
        &mut self.params
    }
    fn loss(&mut self, ctx: &StepContext, params: &[Tensor<2>]) -> Option<Tensor<1>> {
        assert_eq!(params.len(), 1);
        let gain: Tensor<3> = params[0].clone().reshape([1, 1, 3]);
        Some(avatarback::metrics::l1_loss(ctx.render.rgb.clone() * gain, ctx.target.clone()))
    }
}

#[test]
fn a_loss_term_trains_its_own_parameters_and_resumes_exactly() {
    let device = Device::flex();
    let subject = subject(&device);
    let cfg = tiny_config(30);
    let gain = |t: &Trainer| t.terms()[0].parameters()[0].group.value.clone().try_into_vec_as::<f32>().unwrap();

    let mut straight = trainer_with_terms(&cfg, &subject, vec![Box::new(ColourGain::new(&device))]);
    let start = gain(&straight);
    while !straight.finished() {
        straight.step();
    }
    let end = gain(&straight);
    // Adam moves each entry by at most about its learning rate per step; the first step by exactly lr.
    assert!(start.iter().zip(&end).all(|(a, b)| a != b), "the gain never moved: {start:?} → {end:?}");
    let budget: f64 = (1..30).map(|k| LrSchedule::Cosine { lr: 0.005, min_lr: 0.0, steps: 40 }.at(k)).sum();
    assert!(start.iter().zip(&end).all(|(a, b)| ((a - b).abs() as f64) <= budget * 1.01), "{start:?} → {end:?}");
    let p = &straight.terms()[0].parameters()[0].group;
    assert_eq!(p.step, 29, "one Adam step per iteration but the last");

    let mut first = trainer_with_terms(&cfg, &subject, vec![Box::new(ColourGain::new(&device))]);
    for _ in 0..12 {
        first.step();
    }
    let ckpt = first.to_checkpoint();
    assert!(ckpt.tensors.contains_key("terms/colour_gain/gain/value"), "{:?}", ckpt.tensors.keys());
    let mut resumed = trainer_with_terms(&cfg, &subject, vec![Box::new(ColourGain::new(&device))]);
    resumed.restore(&ckpt).unwrap();
    while !resumed.finished() {
        resumed.step();
    }
    let (a, b) = (straight.to_checkpoint(), resumed.to_checkpoint());
    for (name, t) in &a.tensors {
        assert!(t == &b.tensors[name], "tensor {name} differs after resume");
    }
    assert_eq!(a.state, b.state);
    // A checkpoint without the term's state does not fit a trainer that has the term.
    let plain = trainer(&cfg, &subject).to_checkpoint();
    let mut with_term = trainer_with_terms(&cfg, &subject, vec![Box::new(ColourGain::new(&device))]);
    assert!(with_term.restore(&plain).unwrap_err().to_string().contains("terms/colour_gain/gain"));
}

/// `fit` stopped mid-run (as if killed), its newest checkpoint truncated, then resumed: the outputs are
/// byte-identical to an uninterrupted run, the broken checkpoint is reported and skipped.
#[test]
fn fit_resume_after_kill_matches_uninterrupted_run() {
    let device = Device::flex();
    let out = tempfile::tempdir().unwrap();
    let mut cfg = tiny_config(45);
    cfg.name = "straight".into();
    let opts = |cfg: &FitConfig, stop_at| FitOptions {
        data: Some(common::tiny_capture::dir().to_path_buf()),
        config: cfg.clone(),
        out: out.path().to_path_buf(),
        resume: None,
        head_model: None,
        init_from: None,
        device: device.clone(),
        backend: avatarback::device::Backend::Cpu,
        progress: false,
        stop_at,
    };
    let straight = fit(&opts(&cfg, None)).unwrap();
    assert!(straight.completed);
    let m = straight.metrics.clone().unwrap();
    assert!(m.val.is_some() && m.test.is_some() && m.back.is_some(), "{m:?}");

    cfg.name = "killed".into();
    let killed = fit(&opts(&cfg, Some(30))).unwrap();
    assert!(!killed.completed);
    let ckpts = killed.run_dir.join("reconstruct/checkpoints");
    let newest = ckpts.join("ckpt-00000030.safetensors");
    let bytes = std::fs::read(&newest).unwrap();
    std::fs::write(&newest, &bytes[..bytes.len() - 100]).unwrap();
    let resumed = fit(&FitOptions { resume: Some(killed.run_dir.clone()), ..opts(&cfg, None) }).unwrap();
    assert!(resumed.completed);
    assert!(resumed.warnings.iter().any(|w| w.contains("ckpt-00000030")), "{:?}", resumed.warnings);
    for file in ["avatar.safetensors", "point_cloud.ply", "reconstruct/curve.json"] {
        let a = std::fs::read(straight.run_dir.join(file)).unwrap();
        let b = std::fs::read(resumed.run_dir.join(file)).unwrap();
        assert!(a == b, "{file} differs between the straight and the resumed run");
    }
    for file in ["config.toml", "metrics.json", "turntable.png", "training_curve.png", "turntable/az_180.png"] {
        assert!(resumed.run_dir.join(file).is_file(), "missing {file}");
    }
}

/// Bad input reaches the user as an error naming the file, with exit code 2, never a panic.
#[test]
fn fit_reports_bad_input_with_exit_code_2() {
    let dir = tempfile::tempdir().unwrap();
    let bin = env!("CARGO_BIN_EXE_avatarback");
    let bad_config = dir.path().join("bad.toml");
    std::fs::write(&bad_config, "name = \"x\"\nseed = \"not a number\"\n").unwrap();
    let cases: Vec<Vec<std::ffi::OsString>> = vec![
        vec!["fit".into(), "--config".into(), bad_config.clone().into()],
        vec!["fit".into(), "--config".into(), dir.path().join("missing.toml").into()],
        vec!["fit".into(), "--resume".into(), dir.path().into()],
        vec!["fit".into(), "--data".into(), dir.path().into(), "--out".into(), dir.path().join("runs").into()],
    ];
    for args in cases {
        let out = std::process::Command::new(bin).args(&args).output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(stderr.starts_with("error:") && !stderr.contains("panicked"), "{args:?}: {stderr}");
    }
}

/// Every file a finished run writes that must not depend on where it was interrupted.
const RUN_OUTPUTS: [&str; 9] = [
    "avatar.safetensors",
    "point_cloud.ply",
    "metrics.json",
    "reconstruct/curve.json",
    "reconstruct/training_curve.png",
    "training_curve.png",
    "turntable.png",
    "turntable/az_000.png",
    "turntable/az_180.png",
];

/// The real thing: the `avatarback` process SIGKILLs itself at exact points (`AVATARBACK_KILL_AT`) — half-way
/// through writing a checkpoint, inside densification, during validation, between the stage and the exports, and
/// half-way through a turntable frame — then `fit --resume` finishes it. Each resumed run must load the checkpoint
/// the kill left behind (recorded in `reconstruct/done.json`), run only the remaining iterations, and end with every
/// output byte-identical to an uninterrupted run. One case runs on ndarray.
#[test]
fn sigkilled_fit_resumes_from_the_right_checkpoint_to_the_same_result() {
    let bin = env!("CARGO_BIN_EXE_avatarback");
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = tiny_config(80);
    cfg.checkpoint.interval = 7;
    cfg.checkpoint.keep = 3;
    let cfg_path = dir.path().join("tiny.toml");
    std::fs::write(&cfg_path, cfg.to_toml()).unwrap();
    let fit_cmd = |out: &str, device: &str| {
        let mut c = std::process::Command::new(bin);
        c.arg("fit").arg("--quiet").arg("--config").arg(&cfg_path).arg("--data").arg(common::tiny_capture::dir());
        c.arg("--device").arg(device).arg("--out").arg(dir.path().join(out));
        c.env_remove(avatarback::failpoint::KILL_AT_VAR);
        c
    };
    let done = |run: &Path| -> serde_json::Value {
        serde_json::from_slice(&std::fs::read(run.join("reconstruct/done.json")).unwrap()).unwrap()
    };
    // (kill point, backend, checkpoint the resume must load; None = training was already complete)
    let cases: [(&str, &str, Option<u64>); 6] = [
        ("write:ckpt-00000021.safetensors", "cpu", Some(14)),
        ("write:ckpt-00000028.json", "cpu", Some(21)),
        ("densify@45", "cpu", Some(42)),
        ("eval@60", "cpu", Some(56)),
        ("stage-done:reconstruct", "cpu", None),
        ("write:az_180.png", "ndarray", None),
    ];
    let mut straight_dirs = std::collections::HashMap::new();
    for (point, device, from) in cases {
        let straight_dir = straight_dirs.entry(device).or_insert_with(|| {
            let out = format!("straight-{device}");
            let run = fit_cmd(&out, device).output().unwrap();
            assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
            let run_dir = dir.path().join(out).join(&cfg.name);
            assert_eq!(done(&run_dir)["resumed_from_step"], serde_json::Value::Null);
            assert_eq!(done(&run_dir)["iterations_last_session"], 80);
            run_dir
        });
        let out = format!("killed-{}", point.replace([':', '@', '.'], "_"));
        let killed = fit_cmd(&out, device).env(avatarback::failpoint::KILL_AT_VAR, point).output().unwrap();
        use std::os::unix::process::ExitStatusExt;
        assert_eq!(killed.status.signal(), Some(9), "{point}: not killed ({:?})", killed.status);
        let run_dir = dir.path().join(&out).join(&cfg.name);
        assert!(!run_dir.join("metrics.json").exists() || from.is_none(), "{point}: killed too late");
        let done_before = std::fs::read(run_dir.join("reconstruct/done.json")).ok();

        let resumed = std::process::Command::new(bin)
            .args(["fit", "--quiet", "--resume"])
            .arg(&run_dir)
            .env_remove(avatarback::failpoint::KILL_AT_VAR)
            .output()
            .unwrap();
        assert!(resumed.status.success(), "{point}: {}", String::from_utf8_lossy(&resumed.stderr));
        match from {
            Some(step) => {
                assert!(done_before.is_none(), "{point}: the stage had already finished");
                let d = done(&run_dir);
                assert_eq!(d["resumed_from_step"], step, "{point}: resumed from the wrong checkpoint");
                assert_eq!(d["iterations_last_session"], 80 - step, "{point}: ran the wrong number of iterations");
            }
            None => {
                let after = std::fs::read(run_dir.join("reconstruct/done.json")).unwrap();
                assert_eq!(done_before.as_deref(), Some(&after[..]), "{point}: the finished stage ran again");
            }
        }
        for file in RUN_OUTPUTS {
            let a = std::fs::read(straight_dir.join(file)).unwrap();
            let b = std::fs::read(run_dir.join(file)).unwrap_or_else(|e| panic!("{point}: {file}: {e}"));
            assert!(a == b, "{point}: {file} differs after SIGKILL and resume");
        }
        let leftovers: Vec<_> =
            files_under(&run_dir).into_iter().filter(|p| p.to_string_lossy().contains(".tmp-")).collect();
        assert!(leftovers.is_empty(), "{point}: temporary files left: {leftovers:?}");
    }
}
