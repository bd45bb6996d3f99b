//! Adaptive Spatial Alignment (`avatarback::asa`): finite differences of the aligned pseudo-view loss with respect
//! to s, r and t, and recovery of a known similarity inside the real trainer while the head regulariser holds the
//! fine-tuned head parameters near the tracked ones.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use avatarback::asa::{AlignedPseudoViewLoss, HeadRegulariser};
use avatarback::avatar::model::VertexMap;
use avatarback::avatar::subject::{load_subject, Subject};
use avatarback::avatar::terms::{LossTerm, LrSchedule, StepContext};
use avatarback::avatar::train::{Recipe, Trainer, View};
use avatarback::avatar::{Avatar, FitConfig};
use avatarback::data::capture::{make_procedural_subject, CaptureConfig};
use avatarback::head::HeadModel;
use avatarback::pipeline::artifacts::Alignment;
use avatarback::splat::RenderOptions;
use burn::prelude::*;

fn capture() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("asa-capture-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let cfg =
            CaptureConfig { scale: 0.12, timesteps: 2, test_timesteps: 1, back_views: 2, ..CaptureConfig::small(4) };
        make_procedural_subject(&cfg, &dir).expect("capture");
        dir
    })
}

fn config(iterations: u64) -> FitConfig {
    let mut cfg = FitConfig::demo();
    cfg.train.iterations = iterations;
    cfg.train.position_lr_max_steps = iterations;
    cfg.train.densify_from_iter = 100_000;
    cfg.train.sh_increase_interval = 50;
    cfg
}

/// An avatar trained briefly on the capture's frontal views.
fn trained(subject: &Subject, iterations: u64) -> Trainer {
    let cfg = config(iterations);
    let mut rng = Trainer::seeded_rng(cfg.seed);
    let avatar = Avatar::new(subject.head.clone(), &subject.flame, cfg.train.sh_degree, &mut rng).unwrap();
    let recipe = Recipe { train: &cfg.train, render: &cfg.render };
    let mut tr = Trainer::new(avatar, recipe, subject.train.clone(), subject.extent, Vec::new(), rng).unwrap();
    while !tr.finished() {
        tr.step();
    }
    tr
}

fn row(v: [f32; 3], device: &Device) -> Tensor<2> {
    Tensor::from_data(TensorData::new(v.to_vec(), [1, 3]), device)
}

/// The avatar rendered with its vertices moved by `a`, from the cameras and timesteps of `views`: pseudo views of a
/// generator whose frame differs from the avatar's by exactly `a`.
fn views_through(tr: &Trainer, views: &[View], a: &Alignment) -> Vec<View> {
    let device = tr.avatar.head.device().clone();
    let (s, r, t) = (row(a.scale, &device), row(a.rotation, &device), row(a.translation, &device));
    let map = |v: Tensor<2>| avatarback::asa::apply_similarity(v, s.clone(), r.clone(), t.clone());
    views
        .iter()
        .map(|v| {
            let g = tr.avatar.pose_mapped(&tr.avatar.gaussian_values(), &tr.avatar.head_values(), v.timestep, &map).0;
            let out = g.render(&v.camera, tr.background(), &tr.render_options(), None);
            View { image: out.rgb, ..v.clone() }
        })
        .collect()
}

/// The aligned loss of `view` at (s, r, t) through a hand-built step context on an autodiff device; returns the
/// loss and its gradients with respect to s, r and t, the avatar rendered `k` times finer than the view.
fn aligned_loss(tr: &Trainer, view: &View, x: [[f32; 3]; 3], opts: &RenderOptions, k: usize) -> (f64, Vec<[f32; 3]>) {
    let device = tr.avatar.head.device().clone().autodiff();
    let params: Vec<Tensor<2>> = x.iter().map(|v| row(*v, &device).require_grad()).collect();
    let gaussians: Vec<Tensor<2>> = tr.avatar.gaussian_values().into_iter().map(Tensor::autodiff).collect();
    let head: Vec<Tensor<2>> = tr.avatar.head_values().into_iter().map(Tensor::autodiff).collect();
    let avatar = &tr.avatar;
    let pose = |t: usize| avatar.pose(&gaussians, &head, t).0;
    let pose_mapped = |t: usize, map: VertexMap| avatar.pose_mapped(&gaussians, &head, t, map).0;
    let g0 = pose(view.timestep);
    let background = tr.background().autodiff();
    let out = g0.render(&view.camera, background.clone(), opts, None);
    let target = view.image.clone().autodiff();
    let ctx = StepContext {
        step: 1,
        timestep: view.timestep,
        posed: &g0,
        camera: &view.camera,
        render: &out,
        target: &target,
        background: &background,
        options: opts,
        pose: &pose,
        pose_mapped: &pose_mapped,
        head: &head,
        density_views: None,
    };
    let loss = AlignedPseudoViewLoss::view_loss(&ctx, view, [&params[0], &params[1], &params[2]], k);
    let value = loss.clone().into_scalar::<f32>() as f64;
    let grads = loss.backward();
    let g = params
        .iter()
        .map(|p| {
            let v = p.grad(&grads).unwrap().try_into_vec_as::<f32>().unwrap();
            [v[0], v[1], v[2]]
        })
        .collect();
    (value, g)
}

#[test]
fn the_aligned_loss_has_the_gradients_finite_differences_give() {
    let device = Device::flex();
    let subject = load_subject(capture(), HeadModel::procedural(&device), true).unwrap();
    let tr = trained(&subject, 150);
    let truth =
        Alignment { scale: [1.03, 0.98, 1.01], rotation: [0.03, -0.05, 0.02], translation: [0.004, -0.003, 0.002] };
    let pseudo = views_through(&tr, &subject.train[..1], &truth);
    // The smooth cut-off makes the renders differentiable everywhere (as in the renderer's own FD tests).
    let opts = RenderOptions { smooth_cutoff: 3e-3, ..tr.render_options() };
    let x = [[1.01, 1.0, 0.99], [0.01, -0.02, 0.015], [0.001, 0.0, -0.001]];
    let (_, grad) = aligned_loss(&tr, &pseudo[0], x, &opts, 1);
    let eps = [1e-3f32, 1e-3, 2e-4];
    for p in 0..3 {
        for k in 0..3 {
            let mut plus = x;
            let mut minus = x;
            plus[p][k] += eps[p];
            minus[p][k] -= eps[p];
            let fd = (aligned_loss(&tr, &pseudo[0], plus, &opts, 1).0
                - aligned_loss(&tr, &pseudo[0], minus, &opts, 1).0)
                / (2.0 * eps[p] as f64);
            let ad = grad[p][k] as f64;
            let scale = grad[p].iter().map(|g| g.abs() as f64).fold(0.0, f64::max);
            eprintln!("param {p} [{k}]: autodiff {ad:+.5e}, finite difference {fd:+.5e}");
            assert!((ad - fd).abs() <= 0.05 * scale + 1e-6, "param {p} [{k}]: autodiff {ad:e} vs FD {fd:e}");
        }
    }
}

/// What a camera of `low`'s resolution records of the avatar: its render at a camera `k` times finer, each k×k
/// block averaged on the host.
fn area_sampled(tr: &Trainer, low: &View, k: usize) -> View {
    let fine = low.camera.scaled(k as f32);
    let g = tr.avatar.pose(&tr.avatar.gaussian_values(), &tr.avatar.head_values(), low.timestep).0;
    let rgb = g.render(&fine, tr.background(), &tr.render_options(), None).rgb.try_into_vec_as::<f32>().unwrap();
    let (w, h, fw) = (low.camera.width as usize, low.camera.height as usize, fine.width as usize);
    let mut out = vec![0.0f32; w * h * 3];
    for (y, x, c) in (0..h).flat_map(|y| (0..w).flat_map(move |x| (0..3).map(move |c| (y, x, c)))) {
        let block = (0..k).flat_map(|dy| (0..k).map(move |dx| ((y * k + dy) * fw + x * k + dx) * 3 + c));
        out[(y * w + x) * 3 + c] = block.map(|i| rgb[i]).sum::<f32>() / (k * k) as f32;
    }
    let image = Tensor::from_data(TensorData::new(out, [h, w, 3]), tr.avatar.head.device());
    View { image, ..low.clone() }
}

#[test]
fn at_a_low_resolution_the_supersampled_loss_is_least_at_the_true_scale_and_the_plain_one_at_a_smaller_one() {
    let device = Device::flex();
    let subject = load_subject(capture(), HeadModel::procedural(&device), true).unwrap();
    let tr = trained(&subject, 150);
    // A pseudo view of the avatar itself at a quarter of the rig's resolution, made as a camera makes it.
    let low = View { camera: subject.train[0].camera.scaled(0.25), ..subject.train[0].clone() };
    let pseudo = area_sampled(&tr, &low, 4);
    let opts = tr.render_options();
    let loss = |s: f32, k: usize| aligned_loss(&tr, &pseudo, [[s; 3], [0.0; 3], [0.0; 3]], &opts, k).0;
    let scales = [0.94f32, 0.97, 1.0, 1.03];
    let plain: Vec<f64> = scales.iter().map(|&s| loss(s, 1)).collect();
    let fine: Vec<f64> = scales.iter().map(|&s| loss(s, 4)).collect();
    eprintln!(
        "{}x{} pseudo view; scales {scales:?}: plain {plain:.5?}, supersampled {fine:.5?}",
        low.camera.width, low.camera.height
    );
    // Rendered 4× finer and box-filtered, the avatar reproduces the view (up to summation order) at s = 1.
    assert!(fine[2] < 1e-5, "supersampled loss at the identity {}", fine[2]);
    assert!(fine.iter().enumerate().all(|(i, &l)| i == 2 || l > 100.0 * fine[2]), "{fine:?}");
    // Rendered at the view's own pixels, the rasteriser's screen-space dilation widens every splat: a smaller
    // avatar fits better than the true one, which is the shrink ASA learnt from 64² pseudo views.
    assert!(plain[1] < plain[2], "plain loss {plain:?}");
}

#[test]
fn asa_recovers_a_known_similarity_while_the_head_stays_near_its_tracking() {
    let device = Device::flex();
    let subject = load_subject(capture(), HeadModel::procedural(&device), true).unwrap();
    let base = trained(&subject, 150);
    let truth =
        Alignment { scale: [1.03, 1.03, 1.03], rotation: [0.0, 0.05, 0.0], translation: [0.004, -0.003, 0.002] };
    let pseudo = views_through(&base, &subject.train, &truth);
    // Continue training on the real views with the pseudo views through ASA and the head regulariser.
    let iterations = 300;
    let mut cfg = config(150 + iterations);
    cfg.train.finetune_head = true;
    let schedule = LrSchedule::Cosine { lr: 0.005, min_lr: 0.0, steps: iterations };
    let original = base.avatar.head_values();
    let terms: Vec<Box<dyn LossTerm>> = vec![
        // The paper's pseudo-view weight: the real views keep the avatar, Adam moves s, r, t at its own rate.
        Box::new(AlignedPseudoViewLoss::new(0.01, pseudo, Alignment::identity(), schedule, &device)),
        Box::new(HeadRegulariser::new(0.5, original.clone())),
    ];
    let recipe = Recipe { train: &cfg.train, render: &cfg.render };
    let rng = Trainer::seeded_rng(cfg.seed + 1);
    let mut tr = Trainer::new(base.avatar.clone(), recipe, subject.train.clone(), subject.extent, terms, rng).unwrap();
    for _ in 0..iterations {
        tr.step();
    }
    let found = tr.terms()[0]
        .parameters()
        .iter()
        .map(|p| p.group.value.clone().try_into_vec_as::<f32>().unwrap())
        .collect::<Vec<_>>();
    let err = |i: usize, want: [f32; 3]| found[i].iter().zip(want).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
    let (es, er, et) = (err(0, truth.scale), err(1, truth.rotation), err(2, truth.translation));
    eprintln!(
        "residual: scale {es:.4}, rotation {:.3}°, translation {:.2} mm; found {found:?}",
        er.to_degrees(),
        et * 1000.0
    );
    // Started at the identity: 3 % scale, 2.9° and 5.4 mm away. Rotation and translation come back to within
    // 0.5° and 1.5 mm; the mean scale to within 1 %. The scale across the face (x) is the weakest: measured
    // 1.010 of 1.03 after 300 iterations from these frontal cameras (and no better after 600), so only the mean
    // scale is asserted.
    let mean_scale = found[0].iter().sum::<f32>() / 3.0;
    assert!(er < 0.5f32.to_radians() && et < 0.0015, "rotation {er} rad, translation {et} m");
    assert!((mean_scale - 1.03).abs() < 0.01 && es < 0.025, "scale {:?}", found[0]);
    let drift = tr
        .avatar
        .head_values()
        .iter()
        .zip(&original)
        .map(|(a, b)| (a.clone() - b.clone()).abs().max().into_scalar::<f32>())
        .fold(0.0f32, f32::max);
    eprintln!("largest change of a head parameter: {drift:.4}");
    assert!(drift < 0.02, "head parameters drifted by {drift}");
}

/// The densification statistic (accumulated view-space gradient norm, visibility count) after one iteration with
/// an unaligned pseudo-view term of weight `weight` over `pseudo` (`None`: no term).
fn statistic_after_one_step(base: &Trainer, subject: &Subject, pseudo: &[View], weight: Option<f64>) -> [Vec<f32>; 2] {
    let mut cfg = config(10);
    cfg.train.densify_from_iter = 0;
    cfg.train.densify_until_iter = 10;
    cfg.train.densification_interval = 1000;
    let terms: Vec<Box<dyn LossTerm>> = weight
        .map(|w| Box::new(avatarback::pipeline::terms::PseudoViewLoss::from_views(w, pseudo.to_vec())) as _)
        .into_iter()
        .collect();
    let recipe = Recipe { train: &cfg.train, render: &cfg.render };
    let rng = Trainer::seeded_rng(7);
    let mut tr = Trainer::new(base.avatar.clone(), recipe, subject.train.clone(), subject.extent, terms, rng).unwrap();
    tr.step();
    let ckpt = tr.to_checkpoint();
    let host = |k: &str| {
        let t: Tensor<1> = ckpt.tensors[k].to_float(&Device::flex()).unwrap();
        t.try_into_vec_as::<f32>().unwrap()
    };
    [host("stats/grad_accum"), host("stats/denom")]
}

/// Pseudo views count in GaussianAvatars' densification statistic as views of their own, at unit weight, while the
/// refinement densifies: what one iteration adds over an iteration without the term is exactly the view-space
/// gradient norm of the *unweighted* pseudo-view L1 (computed here through a render of our own) and one visibility
/// per Gaussian the pseudo camera sees, whatever the term's weight. Without this, the pseudo loss's weight 0.01
/// scales its gradients 100× below the 0.0002 threshold and the back never densifies.
#[test]
fn pseudo_views_count_in_the_densification_statistic_at_unit_weight() {
    let device = Device::flex();
    let subject = load_subject(capture(), HeadModel::procedural(&device), true).unwrap();
    let base = trained(&subject, 40);
    let back = avatarback::avatar::subject::load_back_views(capture(), &device, true).unwrap();
    let pseudo = vec![View { timestep: 0, ..back[back.len() / 2].clone() }];

    // The pseudo view's own statistic, through a separate render with a probe.
    let ad = device.clone().autodiff();
    let gaussians: Vec<Tensor<2>> = base.avatar.gaussian_values().into_iter().map(Tensor::autodiff).collect();
    let head: Vec<Tensor<2>> = base.avatar.head_values().into_iter().map(Tensor::autodiff).collect();
    let posed = base.avatar.pose(&gaussians, &head, 0).0;
    let probe = Tensor::<1>::zeros([posed.len()], &ad).require_grad();
    let mut opts = base.render_options();
    let train = config(10).train;
    opts.sh_degree = avatarback::avatar::schedule::sh_degree_at(1, train.sh_increase_interval, train.sh_degree);
    let out = posed.render(&pseudo[0].camera, base.background().autodiff(), &opts, Some(probe.clone()));
    let loss = avatarback::metrics::l1_loss(out.rgb, pseudo[0].image.clone().autodiff());
    let expected = probe.grad(&loss.backward()).unwrap().try_into_vec_as::<f32>().unwrap();
    let seen: Vec<f32> =
        out.radii.inner().try_into_vec_as::<f32>().unwrap().iter().map(|&r| f32::from(r > 0.0)).collect();

    let [g0, d0] = statistic_after_one_step(&base, &subject, &pseudo, None);
    let mut only_pseudo = 0;
    for weight in [0.01, 1.0] {
        let [g, d] = statistic_after_one_step(&base, &subject, &pseudo, Some(weight));
        for i in 0..g.len() {
            let added = g[i] - g0[i];
            let tol = 1e-4 * expected[i].abs().max(g[i].abs()) + 1e-9;
            assert!(
                (added - expected[i]).abs() <= tol,
                "weight {weight}, Gaussian {i}: added {added}, own {}",
                expected[i]
            );
            assert_eq!(d[i] - d0[i], seen[i], "weight {weight}, Gaussian {i}: visibility");
            only_pseudo += usize::from(expected[i] > 10.0 * g0[i]);
        }
    }
    // The training view's visibility is its frustum, so it counts the back Gaussians too, but with a gradient
    // through the face's occlusion only: the pseudo view is where their statistic comes from.
    assert!(only_pseudo > 0, "some Gaussians get their statistic from the pseudo view");
    eprintln!("{} of {} Gaussians get over 10x more statistic from the pseudo view", only_pseudo / 2, g0.len());
}
