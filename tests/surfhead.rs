//! The SurFhead avatar: deformation-transfer posing against the triangles it is bound to, normals of a depth map
//! against an analytic plane, training with the geometry losses on a tiny capture, exact in-process resume, and
//! the avatar file round trip.

mod common;

use avatarback::avatar::checkpoint::{load_latest, write_checkpoint};
use avatarback::avatar::export::write_avatar;
use avatarback::avatar::import::read_avatar;
use avatarback::avatar::model::group;
use avatarback::avatar::subject::{load_subject, Subject};
use avatarback::avatar::surface::depth_normals;
use avatarback::avatar::train::Recipe;
use avatarback::avatar::{Avatar, AvatarKind, FitConfig, Posed, Trainer};
use avatarback::head::{FlameParams, HeadModel};
use avatarback::splat::Camera;
use burn::prelude::*;
use glam::Vec3;

const SURFHEAD: AvatarKind = AvatarKind::Surfhead { jacobian_blend: true };

fn host(t: Tensor<2>) -> Vec<f32> {
    t.try_into_vec_as::<f32>().unwrap()
}

/// A pose far from the canonical one: jaw open, head turned, an expression, a translation.
fn posed_params(head: &HeadModel) -> FlameParams {
    let mut p = FlameParams::zeros(head.n_shape(), head.n_expr());
    p.jaw_pose = [0.25, 0.0, 0.0];
    p.rotation = [0.1, 0.4, -0.05];
    p.neck_pose = [0.05, -0.1, 0.0];
    p.translation = [0.01, -0.02, 0.03];
    p.expr.iter_mut().take(5).enumerate().for_each(|(i, e)| *e = 0.8 - 0.3 * i as f32);
    p
}

fn surfels(posed: Posed) -> avatarback::splat::Surfels {
    match posed {
        Posed::Surfels(s) => s,
        Posed::Gaussians(_) => panic!("a SurFhead avatar poses surfels"),
    }
}

/// Without blending, J maps each canonical triangle affinely onto its posed triangle, so a surfel whose local
/// offset names a point of its canonical triangle (in barycentric terms) lands on the same barycentric point of the
/// posed triangle, computed here from the posed mesh alone; and the surfel disk lies in the posed face's plane.
#[test]
fn unblended_surfels_follow_their_triangles_affinely() {
    let device = Device::flex();
    let head = HeadModel::procedural(&device);
    let params = posed_params(&head);
    let mut rng = Trainer::seeded_rng(1);
    let kind = AvatarKind::Surfhead { jacobian_blend: false };
    let mut avatar = Avatar::with_kind(kind, head.clone(), std::slice::from_ref(&params), 0, &mut rng).unwrap();
    let canonical =
        host(avatarback::avatar::surfhead::canonical_vertices(&head, &avatar.head_params_at(&avatar.head_values(), 0)));
    let posed = host(head.forward_single(&avatar.head_params_at(&avatar.head_values(), 0)));
    let faces = head.faces().to_vec();
    let vertex = |v: &[f32], i: u32| Vec3::from_slice(&v[3 * i as usize..3 * i as usize + 3]);
    // Local offsets: canonical point v0 + a(v1 − v0) + b(v2 − v0) expressed in the canonical face frame.
    let (a, b) = (0.3f32, 0.45f32);
    let frames = avatarback::avatar::binding::face_frames(
        Tensor::from_data(TensorData::new(canonical.clone(), [canonical.len() / 3, 3]), &device),
        head.faces_tensor().reshape([faces.len() * 3]),
    );
    let (rot, scale, centroid) = (
        frames.rotation.try_into_vec_as::<f32>().unwrap(),
        frames.scale.try_into_vec_as::<f32>().unwrap(),
        host(frames.centroid),
    );
    let mut local = Vec::with_capacity(faces.len() * 3);
    for (f, tri) in faces.iter().enumerate() {
        let [v0, v1, v2] = tri.map(|i| vertex(&canonical, i));
        let p = v0 + a * (v1 - v0) + b * (v2 - v0);
        let d = (p - Vec3::from_slice(&centroid[3 * f..3 * f + 3])) / scale[f];
        let r = &rot[9 * f..9 * f + 9];
        // local = Rᵀ d (R row-major: r[3i + j] is row i, column j).
        local.extend((0..3).map(|j| (0..3).map(|i| r[3 * i + j] * d[i]).sum::<f32>()));
    }
    avatar.gaussians[group::MEANS].value = Tensor::from_data(TensorData::new(local, [faces.len(), 3]), &device);
    let s = surfels(avatar.pose_current(0));
    let means = host(s.means.clone());
    let quats = host(s.quats.clone());
    let jac = s.jacobians.clone().unwrap().try_into_vec_as::<f32>().unwrap();
    let mut worst = 0.0f32;
    let mut worst_normal = 0.0f32;
    for (f, tri) in faces.iter().enumerate() {
        let [v0, v1, v2] = tri.map(|i| vertex(&posed, i));
        let expect = v0 + a * (v1 - v0) + b * (v2 - v0);
        worst = worst.max((Vec3::from_slice(&means[3 * f..3 * f + 3]) - expect).length() / (v1 - v0).length());
        // The disk's tangents J·R[:,0], J·R[:,1] lie in the posed face's plane.
        let q = glam::Quat::from_xyzw(quats[4 * f + 1], quats[4 * f + 2], quats[4 * f + 3], quats[4 * f]).normalize();
        let j = glam::Mat3::from_cols_array(&jac[9 * f..9 * f + 9].try_into().unwrap()).transpose();
        let n = (v1 - v0).cross(v2 - v0).normalize();
        for axis in [Vec3::X, Vec3::Y] {
            let t = (j * (q * axis)).normalize();
            worst_normal = worst_normal.max(t.dot(n).abs());
        }
    }
    eprintln!("barycentric error {worst:.2e} of an edge, tangent·normal {worst_normal:.2e}");
    assert!(worst < 1e-3, "posed surfel centres leave their triangles: {worst}");
    assert!(worst_normal < 1e-3, "posed disks leave their face planes: {worst_normal}");
}

/// At the canonical pose every Jacobian is the identity and the blend of identities too.
#[test]
fn canonical_pose_gives_identity_jacobians() {
    let device = Device::flex();
    let head = HeadModel::procedural(&device);
    let params = FlameParams::zeros(head.n_shape(), head.n_expr());
    let avatar = Avatar::with_kind(SURFHEAD, head, &[params], 0, &mut Trainer::seeded_rng(2)).unwrap();
    let j = surfels(avatar.pose_current(0)).jacobians.unwrap().try_into_vec_as::<f32>().unwrap();
    let eye = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
    let worst = j.chunks(9).flat_map(|m| m.iter().zip(eye).map(|(a, b)| (a - b).abs())).fold(0.0f32, f32::max);
    assert!(worst < 1e-4, "{worst}");
}

/// Normals of the depth map of a tilted plane, computed from the plane equation, are the plane's normal (facing
/// the camera) everywhere inside the border.
#[test]
fn depth_normals_of_a_plane_are_its_normal() {
    let device = Device::flex();
    let camera = Camera::look_at(Vec3::new(0.0, 0.0, -2.0), Vec3::ZERO, Vec3::Y, 40, 30, 50.0, 52.0);
    // Plane n·p = d in camera space, tilted, 2 m away.
    let n = Vec3::new(0.3, -0.2, -1.0).normalize();
    let d = n.dot(Vec3::new(0.0, 0.0, 2.0));
    let mut depth = Vec::new();
    for y in 0..30 {
        for x in 0..40 {
            let ray =
                Vec3::new((x as f32 + 0.5 - camera.cx) / camera.fx, (y as f32 + 0.5 - camera.cy) / camera.fy, 1.0);
            depth.push(d / n.dot(ray));
        }
    }
    let normals = depth_normals(Tensor::from_data(TensorData::new(depth, [30, 40]), &device), &camera);
    let v = normals.try_into_vec_as::<f32>().unwrap();
    for y in 1..29 {
        for x in 1..39 {
            let i = 3 * (y * 40 + x);
            let got = Vec3::from_slice(&v[i..i + 3]);
            assert!((got - n).length() < 1e-3, "pixel {x},{y}: {got:?} vs {n:?}");
        }
    }
    assert_eq!(&v[0..3], &[0.0; 3], "the border has no neighbours on both sides");
}

fn subject(device: &Device) -> Subject {
    load_subject(common::tiny_capture::dir(), HeadModel::procedural(device), true).expect("subject")
}

/// The SurFhead demo config shrunk to the tiny capture: densification, both geometry losses and the SH ramp start
/// early.
fn tiny_config(iterations: u64) -> FitConfig {
    let mut cfg = FitConfig::from_toml(include_str!("../configs/surfhead_demo.toml")).unwrap();
    cfg.stages = vec!["reconstruct".into()];
    let t = &mut cfg.train;
    t.iterations = iterations;
    t.position_lr_max_steps = iterations;
    t.sh_increase_interval = 20;
    t.densify_from_iter = 20;
    t.densification_interval = 15;
    t.densify_until_iter = iterations;
    t.opacity_reset_interval = 100_000;
    t.log_interval = 5;
    t.surfel.dist_from_iter = 10;
    t.surfel.normal_from_iter = 25;
    cfg
}

fn trainer(cfg: &FitConfig, subject: &Subject) -> Trainer {
    let mut rng = Trainer::seeded_rng(cfg.seed);
    let avatar =
        Avatar::with_kind(cfg.avatar.kind(), subject.head.clone(), &subject.flame, cfg.train.sh_degree, &mut rng)
            .unwrap();
    let recipe = Recipe { train: &cfg.train, render: &cfg.render };
    Trainer::new(avatar, recipe, subject.train.clone(), subject.extent, Vec::new(), rng).unwrap()
}

/// The SurFhead avatar trains on the tiny capture: validation PSNR rises well above its start (measured 13.9 →
/// 20.6 dB in 200 iterations at the demo's constant mean learning rate, with densification and the white-background
/// opacity reset at iteration 20, both geometry losses on), densification adds surfels with two scales each, and the
/// blend weights move (their gradient reaches them through J_b).
#[test]
fn surfhead_trains_on_a_tiny_capture() {
    let device = Device::flex();
    let subject = subject(&device);
    let mut cfg = tiny_config(200);
    cfg.train.sh_increase_interval = 50;
    let mut tr = trainer(&cfg, &subject);
    let bg = tr.background();
    let eval = |tr: &Trainer| {
        avatarback::avatar::evaluate::evaluate_views(&tr.avatar, &subject.val, &bg, &tr.render_options()).unwrap()
    };
    let start = eval(&tr);
    let blend_start = host(tr.avatar.gaussians[group::BLEND_WEIGHTS].value.clone());
    while !tr.finished() {
        tr.step();
    }
    let end = eval(&tr);
    eprintln!("SurFhead val PSNR {:.2} -> {:.2} dB, {} surfels", start.psnr, end.psnr, tr.avatar.len());
    assert!(end.psnr > start.psnr + 2.5, "{:.2} -> {:.2}", start.psnr, end.psnr);
    assert!(tr.avatar.len() > subject.head.num_faces(), "densification adds surfels");
    assert_eq!(tr.avatar.gaussians[group::LOG_SCALES].cols(), 2);
    let blend_end = host(tr.avatar.gaussians[group::BLEND_WEIGHTS].value.clone());
    let kept = blend_start.len().min(blend_end.len());
    assert!(blend_start[..kept] != blend_end[..kept], "blend weights never changed");
}

/// Train, checkpoint, restore into a fresh trainer, continue: bitwise equal to a straight run, through
/// densification and both geometry losses.
#[test]
fn surfhead_resume_is_bitwise_identical() {
    let device = Device::flex();
    let subject = subject(&device);
    let cfg = tiny_config(60);
    let mut straight = trainer(&cfg, &subject);
    while !straight.finished() {
        straight.step();
    }
    let dir = tempfile::tempdir().unwrap();
    let mut first = trainer(&cfg, &subject);
    for _ in 0..28 {
        first.step();
    }
    write_checkpoint(dir.path(), &first.to_checkpoint(), 2).unwrap();
    let loaded = load_latest(dir.path()).checkpoint.expect("checkpoint");
    let mut resumed = trainer(&cfg, &subject);
    resumed.restore(&loaded).unwrap();
    assert_eq!(resumed.step_count(), 28);
    let mut ran = 0;
    while !resumed.finished() {
        resumed.step();
        ran += 1;
    }
    assert_eq!(ran, 60 - 28);
    let (a, b) = (straight.to_checkpoint(), resumed.to_checkpoint());
    assert!(a.tensors.contains_key("gaussians/blend_weights/value"));
    for (name, t) in &a.tensors {
        assert!(t == &b.tensors[name], "tensor {name} differs after resume");
    }
    assert_eq!(a.state, b.state);
}

/// `avatar.safetensors` of a SurFhead avatar reads back as the same kind and renders identically.
#[test]
fn surfhead_avatar_file_round_trips() {
    let device = Device::flex();
    let subject = subject(&device);
    let mut tr = trainer(&tiny_config(30), &subject);
    while !tr.finished() {
        tr.step();
    }
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("avatar.safetensors");
    write_avatar(&path, &tr.avatar).unwrap();
    let back = read_avatar(&path, HeadModel::procedural(&device)).unwrap();
    assert_eq!(back.kind(), SURFHEAD);
    let view = &subject.val[0];
    let opts = tr.render_options();
    let a = tr.avatar.pose_current(view.timestep).render(&view.camera, tr.background(), &opts, None).rgb;
    let b = back.pose_current(view.timestep).render(&view.camera, tr.background(), &opts, None).rgb;
    assert_eq!(a.try_into_vec_as::<f32>().unwrap(), b.try_into_vec_as::<f32>().unwrap());
}
