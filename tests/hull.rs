//! Seeding primitives on the training masks' visual hull (`avatar::hull`, `Avatar::add_bound_points`,
//! `[train.hull]`): on a bust capture the hull's points are the shoulders; after posing, each seeded Gaussian, and
//! each SurFhead surfel through its Jacobian, sits exactly at its point with the requested size and colour; a
//! dataset without masks is skipped; and a short training run on the bust ends with a better validation image with
//! the seeds than without.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use avatarback::avatar::hull::{seed_avatar, HullConfig, HullPoint, Seeding};
use avatarback::avatar::kind::AvatarKind;
use avatarback::avatar::subject::{load_subject, Subject};
use avatarback::avatar::train::{background_color, Recipe};
use avatarback::avatar::{Avatar, FitConfig, Posed, Trainer};
use avatarback::data::capture::{make_procedural_subject, CaptureConfig};
use avatarback::head::HeadModel;
use avatarback::splat::math::SH_C0;
use burn::prelude::*;
use glam::Vec3;

fn bust() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("hull-bust-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let cfg = CaptureConfig {
            scale: 0.15,
            timesteps: 2,
            test_timesteps: 1,
            back_views: 1,
            torso: true,
            ..CaptureConfig::small(2)
        };
        make_procedural_subject(&cfg, &dir).expect("capture");
        dir
    })
}

/// Seeds `avatar` through the library's own path; the points it seeded.
fn seeded(avatar: &mut Avatar, subject: &Subject, cfg: &HullConfig) -> Vec<HullPoint> {
    match seed_avatar(avatar, subject, cfg, 3).expect("seeding") {
        Seeding::Seeded(points) => points,
        other => panic!("not seeded: {other:?}"),
    }
}

#[test]
fn seeded_gaussians_sit_on_the_shoulders_with_their_size_and_colour() {
    let device = Device::flex();
    let subject = load_subject(bust(), HeadModel::procedural(&device), true).unwrap();
    let mut rng = Trainer::seeded_rng(0);
    let mut avatar = Avatar::new(subject.head.clone(), &subject.flame, 3, &mut rng).unwrap();
    let cfg = HullConfig { points: 400, ..HullConfig::default() };
    let before = avatar.len();
    let points = seeded(&mut avatar, &subject, &cfg);
    assert_eq!(points.len(), 400);
    // The head model ends at the neck (y = −0.20 m); the shoulders start below the chin.
    let below_chin = points.iter().filter(|p| p.position.y < -0.13).count();
    assert!(below_chin > 300, "only {below_chin} of 400 points are below the chin");

    assert_eq!(avatar.len(), before + 400);
    let posed = avatar.pose_current(0);
    let g = posed.gaussians().unwrap();
    let means = g.means.clone().try_into_vec_as::<f32>().unwrap();
    let scales = g.log_scales.clone().try_into_vec_as::<f32>().unwrap();
    let sh = g.sh.clone().try_into_vec_as::<f32>().unwrap();
    let k = sh.len() / (avatar.len() * 3);
    for (i, p) in points.iter().enumerate() {
        let j = before + i;
        let m = Vec3::from_slice(&means[j * 3..j * 3 + 3]);
        assert!(m.distance(p.position) < 1e-5, "Gaussian {j} at {m}, its point at {}", p.position);
        for s in &scales[j * 3..j * 3 + 3] {
            assert!((s.exp() - cfg.voxel).abs() < 1e-5 * cfg.voxel.max(1.0), "scale {}", s.exp());
        }
        let colour = Vec3::from_slice(&sh[j * k * 3..j * k * 3 + 3]) * SH_C0 + 0.5;
        assert!(colour.distance(p.colour) < 1e-5, "colour {colour} for {}", p.colour);
    }

    // A dataset without fg_masks reads as all-ones masks: nothing is seeded (they would carve nothing).
    let unmasked = Subject { train_masks: subject.train_masks.iter().map(|m| vec![1.0; m.len()]).collect(), ..subject };
    let mut plain = Avatar::new(unmasked.head.clone(), &unmasked.flame, 3, &mut rng).unwrap();
    let plain_before = plain.len();
    let skipped = seed_avatar(&mut plain, &unmasked, &cfg, 3).unwrap();
    assert!(matches!(skipped, Seeding::Skipped(why) if why.contains("fg_masks")));
    assert_eq!(plain.len(), plain_before);
}

/// SurFhead surfels are posed through the canonical face frames and each one's (blended) Jacobian, so seeding
/// solves for the local offset through that Jacobian: after posing, every seeded surfel sits at its point, with
/// the requested size (before J) and colour, with and without Jacobian blend skinning, at the timestep seeded.
#[test]
fn seeded_surfels_sit_at_their_points_through_their_jacobians() {
    let device = Device::flex();
    let subject = load_subject(bust(), HeadModel::procedural(&device), true).unwrap();
    let cfg = HullConfig { points: 200, ..HullConfig::default() };
    for jacobian_blend in [false, true] {
        let mut rng = Trainer::seeded_rng(0);
        let kind = AvatarKind::Surfhead { jacobian_blend };
        let mut avatar = Avatar::with_kind(kind, subject.head.clone(), &subject.flame, 3, &mut rng).unwrap();
        let before = avatar.len();
        let points = seeded(&mut avatar, &subject, &cfg);
        assert_eq!(avatar.len(), before + points.len());
        assert!(avatar.gaussians.iter().all(|g| g.rows() == avatar.len()), "every group has a row per surfel");
        let Posed::Surfels(posed) = avatar.pose_current(0) else { panic!("SurFhead poses surfels") };
        let means = posed.means.clone().try_into_vec_as::<f32>().unwrap();
        let scales = posed.log_scales.clone().try_into_vec_as::<f32>().unwrap();
        let sh = posed.sh.clone().try_into_vec_as::<f32>().unwrap();
        let k = sh.len() / (avatar.len() * 3);
        // The placement goes through J: the seeds' Jacobians are far from the identity (the head is posed).
        let jacobians = posed.jacobians.clone().expect("surfels carry J").try_into_vec_as::<f32>().unwrap();
        let identity = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
        let off_identity = (before..avatar.len())
            .map(|j| jacobians[j * 9..j * 9 + 9].iter().zip(identity).map(|(a, b)| (a - b).abs()).fold(0.0, f32::max))
            .fold(0.0, f32::max);
        assert!(off_identity > 0.01, "the seeds' Jacobians are within {off_identity} of the identity");
        let mut worst = 0.0f32;
        for (i, p) in points.iter().enumerate() {
            let j = before + i;
            worst = worst.max(Vec3::from_slice(&means[j * 3..j * 3 + 3]).distance(p.position));
            for s in &scales[j * 2..j * 2 + 2] {
                assert!((s.exp() - cfg.voxel).abs() < 1e-5, "scale {}", s.exp());
            }
            let colour = Vec3::from_slice(&sh[j * k * 3..j * k * 3 + 3]) * SH_C0 + 0.5;
            assert!(colour.distance(p.colour) < 1e-5, "colour {colour} for {}", p.colour);
        }
        // Offsets reach 20 cm from the bound face; f32 round-off through J⁻¹ stays far below a micrometre per metre.
        assert!(worst < 2e-5, "blend {jacobian_blend}: a seeded surfel lies {worst} m from its point");
        eprintln!(
            "blend {jacobian_blend}: |J - I| up to {off_identity:.3}, seeds within {worst:.2e} m of their points"
        );
    }
}

/// Validation PSNR on the bust after `iterations` of the demo recipe, with or without the hull's seeds.
fn trained_val_psnr(subject: &Subject, iterations: u64, seeds: usize) -> f64 {
    let mut cfg = FitConfig::demo();
    let t = &mut cfg.train;
    t.iterations = iterations;
    t.position_lr_max_steps = iterations;
    t.densify_from_iter = iterations / 4;
    t.densify_until_iter = iterations * 3 / 4;
    t.densification_interval = iterations / 8;
    t.sh_increase_interval = iterations / 4;
    let mut rng = Trainer::seeded_rng(0);
    let mut avatar = Avatar::new(subject.head.clone(), &subject.flame, cfg.train.sh_degree, &mut rng).unwrap();
    if seeds > 0 {
        seeded(&mut avatar, subject, &HullConfig { points: seeds, ..HullConfig::default() });
    }
    let recipe = Recipe { train: &cfg.train, render: &cfg.render };
    let mut tr = Trainer::new(avatar, recipe, subject.train.clone(), subject.extent, Vec::new(), rng).unwrap();
    while !tr.finished() {
        tr.step();
    }
    let device = subject.head.device().clone();
    let bg = Tensor::<1>::from_data(TensorData::new(background_color(true).to_vec(), [3]), &device);
    avatarback::avatar::evaluate::evaluate_views(&tr.avatar, &subject.val, &bg, &tr.render_options()).unwrap().psnr
}

#[test]
fn on_a_bust_the_seeds_give_a_better_validation_image() {
    let device = Device::flex();
    let subject = load_subject(bust(), HeadModel::procedural(&device), true).unwrap();
    let (without, with) = (trained_val_psnr(&subject, 300, 0), trained_val_psnr(&subject, 300, 1500));
    eprintln!("bust validation PSNR after 300 iterations: {without:.2} dB without seeds, {with:.2} dB with");
    assert!(with > without + 1.0, "{with} against {without}");
}
