//! The joint refinement mode's promise, one autodiff graph: a single backward of the joint pseudo-view loss gives
//! non-zero, finite gradients to the avatar's Gaussians and head parameters, to ASA's s, r and t, to the latent w,
//! to every generator weight the render uses and to every refiner weight — on the CPU backend and on wgpu.
//! The generator is the tiny PanoHead fixture (random weights), the refiner the built-in GCFSR (both 64²).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use avatarback::avatar::model::VertexMap;
use avatarback::avatar::subject::load_subject;
use avatarback::avatar::terms::{LossTerm, LrSchedule, StepContext};
use avatarback::avatar::train::background_color;
use avatarback::avatar::Avatar;
use avatarback::data::capture::{make_procedural_subject, CaptureConfig};
use avatarback::data::population::GeneratorFrame;
use avatarback::head::HeadModel;
use avatarback::pipeline::artifacts::Alignment;
use avatarback::pipeline::avatarback::config::JointConfig;
use avatarback::pipeline::avatarback::frames::label_camera;
use avatarback::pipeline::avatarback::joint::{JointInputs, JointPseudoViewLoss, PseudoCamera};
use avatarback::prior::camera::orbit_label;
use avatarback::prior::Generator;
use avatarback::splat::RenderOptions;
use avatarback::ssg::gcfsr::Gcfsr;
use avatarback::ssg::invert::InversionView;
use burn::prelude::*;
use rand::SeedableRng;

const PRIOR: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/panohead/tiny_a.safetensors");
const REFINER: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/models/refiner/refiner.safetensors");

fn capture() -> &'static Path {
    static DIR: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    DIR.get_or_init(|| {
        let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("joint-capture-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let cfg = CaptureConfig {
            scale: 0.08,
            timesteps: 2,
            test_timesteps: 1,
            back_views: 1,
            supersample: 1,
            ..CaptureConfig::small(3)
        };
        make_procedural_subject(&cfg, &dir).expect("capture");
        dir
    })
}

/// Gradient of `leaf` as host values (empty when it has none).
fn grad_of(leaf: &Tensor<2>, grads: &burn::tensor::Gradients) -> Vec<f32> {
    leaf.grad(grads).map(|g| g.try_into_vec_as::<f32>().unwrap()).unwrap_or_default()
}

fn reaches(name: &str, g: &[f32]) -> Result<(), String> {
    if g.iter().any(|v| !v.is_finite()) {
        return Err(format!("{name}: non-finite gradient"));
    }
    if !g.iter().any(|v| *v != 0.0) {
        return Err(format!("{name}: no gradient"));
    }
    Ok(())
}

fn one_backward_reaches_everything(device: &Device, label: &str) {
    let ad = device.clone().autodiff();
    let head = HeadModel::procedural(device);
    let subject = load_subject(capture(), head, true).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let avatar = Avatar::new(subject.head.clone(), &subject.flame, 1, &mut rng).unwrap();
    let generator = Generator::load(Path::new(PRIOR), &ad).unwrap();
    let refiner = Gcfsr::load(Path::new(REFINER), &ad).unwrap();
    let frame = GeneratorFrame::PROCEDURAL;
    let (pivot, radius) = (glam::Vec3::from(generator.settings.avg_camera_pivot), generator.settings.avg_camera_radius);
    let orbit = orbit_label(100f32.to_radians(), 0.0, pivot, radius);
    let camera = label_camera(&avatar, &frame, 0, &orbit, 64).expect("camera");
    let [rows, wd] = [generator.mapping.num_ws, generator.mapping.w_avg.dims()[0]];
    let ws = Tensor::<3>::from_data(
        TensorData::new((0..rows * wd).map(|i| (i as f32 * 0.37).sin()).collect::<Vec<f32>>(), [1, rows, wd]),
        &ad,
    );
    let front = orbit_label(0.0, 0.0, pivot, radius);
    let anchor =
        InversionView { name: "front".into(), resolution: 64, image: vec![0.2; 3 * 64 * 64], mask: None, label: front };
    let names: HashMap<String, ()> = generator.parameter_names().into_iter().map(|(_, n)| (n, ())).collect();
    let inputs = JointInputs {
        generator,
        ws,
        refiner: Some(refiner),
        cameras: vec![PseudoCamera { label: orbit, camera, timestep: 0 }],
        anchors: vec![anchor],
        start: Alignment { scale: [1.01, 0.99, 1.0], rotation: [0.01, -0.02, 0.01], translation: [0.001, 0.0, 0.0] },
    };
    let cfg = JointConfig { w_lr: 1e-3, generator_lr: 1e-5, refiner_lr: 1e-5, anchor_weight: 1.0 };
    let mut term = JointPseudoViewLoss::new(0.01, cfg, inputs, LrSchedule::Constant { lr: 0.005 }, 64);

    let leaf = |t: Tensor<2>| t.autodiff().require_grad();
    let gaussians: Vec<Tensor<2>> = avatar.gaussian_values().into_iter().map(leaf).collect();
    let head_leaves: Vec<Tensor<2>> = avatar.head_values().into_iter().map(leaf).collect();
    let params: Vec<Tensor<2>> = term.parameters().iter().map(|p| leaf(p.group.value.clone())).collect();
    let pose = |t: usize| avatar.pose(&gaussians, &head_leaves, t).0;
    let pose_mapped = |t: usize, map: VertexMap| avatar.pose_mapped(&gaussians, &head_leaves, t, map).0;
    let g0 = pose(0);
    let background = Tensor::<1>::from_floats(background_color(true), &ad);
    let opts = RenderOptions { sh_degree: 1, ..RenderOptions::default() };
    let view = &subject.train[0];
    let out = g0.render(&view.camera, background.clone(), &opts, None);
    let target = view.image.clone().autodiff();
    let ctx = StepContext {
        step: 1,
        timestep: 0,
        posed: &g0,
        camera: &view.camera,
        render: &out,
        target: &target,
        background: &background,
        options: &opts,
        pose: &pose,
        pose_mapped: &pose_mapped,
        head: &head_leaves,
        density_views: None,
    };
    let loss = term.loss(&ctx, &params).expect("the joint term applies");
    let grads = loss.backward();

    let mut failures = Vec::new();
    for (g, group) in gaussians.iter().zip(&avatar.gaussians) {
        failures.extend(reaches(&format!("gaussians/{}", group.name), &grad_of(g, &grads)).err());
    }
    // The whole head, and its rigid pose in particular (the pseudo view sees the side of the head).
    let head_grads: Vec<(String, Vec<f32>)> =
        head_leaves.iter().zip(&avatar.head_params).map(|(l, g)| (g.name.clone(), grad_of(l, &grads))).collect();
    assert!(head_grads.iter().flat_map(|(_, g)| g).all(|v| v.is_finite()), "{label}: non-finite head gradient");
    for (name, g) in &head_grads {
        if ["rotation", "translation"].contains(&name.as_str()) {
            failures.extend(reaches(&format!("head/{name}"), g).err());
        }
    }
    let (mut generator_params, mut refiner_params) = (0, 0);
    for (leaf, p) in params.iter().zip(term.parameters()) {
        let name = &p.group.name;
        let g = grad_of(leaf, &grads);
        // w is the optimised input and the labels are given, so the mapping networks (z → w, and the camera
        // self-adaptation z → δc) are not in this graph; nor are the super-resolution's noise strengths
        // (PanoHead's super-resolution runs without noise).
        if let Some(n) = name.strip_prefix("generator/") {
            assert!(names.contains_key(n), "{name} is not a generator parameter name");
            let sr_noise = n.starts_with("superresolution.") && n.ends_with(".noise_strength");
            if n.starts_with("backbone.mapping.") || n.starts_with("t_mapping.") || sr_noise {
                assert!(g.iter().all(|v| *v == 0.0), "{label}: {name} should not be reached");
                continue;
            }
            generator_params += 1;
        }
        refiner_params += usize::from(name.starts_with("refiner/"));
        failures.extend(reaches(name, &g).err());
    }
    assert!(failures.is_empty(), "{label}: {} parameters not reached:\n{}", failures.len(), failures.join("\n"));
    assert!(generator_params > 20 && refiner_params > 20, "{label}: {generator_params} / {refiner_params}");
    eprintln!("{label}: one backward reached {generator_params} generator and {refiner_params} refiner tensors");
}

#[test]
fn one_backward_reaches_avatar_alignment_latent_generator_and_refiner_on_cpu() {
    one_backward_reaches_everything(&avatarback::device::open(avatarback::device::Backend::Cpu).unwrap(), "cpu");
}

#[test]
fn one_backward_reaches_avatar_alignment_latent_generator_and_refiner_on_wgpu() {
    if let Some(device) = avatarback::device::wgpu_for_tests() {
        one_backward_reaches_everything(&device, "wgpu");
    }
}

/// Pseudo-view cameras live in the head's frame: a camera behind the head at timestep 0, moved to timestep 1 with
/// `follow_head`, sees the avatar posed at timestep 1 as the original camera saw it at timestep 0 (the back of the
/// head does not change with expression), while the unmoved camera sees the head turned away.
#[test]
fn pseudo_cameras_follow_the_heads_rigid_pose_across_timesteps() {
    use avatarback::pipeline::avatarback::frames::{follow_head, head_pose};
    let device = avatarback::device::open(avatarback::device::Backend::Cpu).unwrap();
    let subject = load_subject(capture(), HeadModel::procedural(&device), true).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let avatar = Avatar::new(subject.head.clone(), &subject.flame, 1, &mut rng).unwrap();
    let moved = (head_pose(&avatar, 0).inverse() * head_pose(&avatar, 1)).to_scale_rotation_translation();
    assert!(moved.1.to_axis_angle().1 > 0.05, "the capture's head hardly moves between timesteps 0 and 1");
    let orbit = orbit_label(180f32.to_radians(), 0.0, glam::Vec3::ZERO, 2.7);
    let camera = label_camera(&avatar, &GeneratorFrame::PROCEDURAL, 0, &orbit, 48).unwrap();
    let background = Tensor::<1>::from_floats(background_color(true), &device);
    let opts = RenderOptions { sh_degree: 0, ..RenderOptions::default() };
    let alpha = |t: usize, cam: &avatarback::splat::Camera| -> Vec<f32> {
        let out = avatar.pose_current(t).render(cam, background.clone(), &opts, None);
        out.alpha.try_into_vec_as::<f32>().unwrap()
    };
    let mse = |a: &[f32], b: &[f32]| a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum::<f32>() / a.len() as f32;
    let reference = alpha(0, &camera);
    let followed = mse(&alpha(1, &follow_head(&avatar, &camera, 0, 1)), &reference);
    let fixed = mse(&alpha(1, &camera), &reference);
    assert!(followed < 0.2 * fixed, "silhouette MSE: followed {followed:.5}, fixed camera {fixed:.5}");
    eprintln!("back silhouette MSE between timesteps: camera following the head {followed:.5}, fixed {fixed:.5}");
}
