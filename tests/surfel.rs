//! The 2D Gaussian surfel renderer: finite-difference gradients of every input (CPU host, flex and ndarray
//! autodiff, wgpu), cpu vs wgpu, analytic footprints (a disk facing the camera, a tilted disk deformed by a
//! Jacobian, an edge-on disk through the low-pass fallback, two layers' distortion and median), a plane of surfels,
//! invariants (behind the camera, NaN, empty scenes), determinism and the benchmark command.

#[path = "surfel/analytic.rs"]
mod analytic;
#[path = "surfel/fd.rs"]
mod fd;

use avatarback::splat::surfel::cpu::{self, HostSurfelForward};
use avatarback::splat::surfel::{render_surfels, SurfelCloud, SurfelOptions, SurfelSetup, SURFEL_CHANNELS};
use avatarback::splat::Camera;
use burn::prelude::*;
use fd::Gradients;
use glam::{Mat4, Vec3};

// ---- helpers ------------------------------------------------------------------------------------------------------

/// One hand-made surfel: mean, quaternion (w, x, y, z), two log scales, logit opacity.
pub type Spec = ([f32; 3], [f32; 4], [f32; 2], f32);

/// SH degree 0 coefficient for an rgb value.
pub fn sh_dc(rgb: [f32; 3]) -> Vec<f32> {
    rgb.iter().map(|c| (c - 0.5) / 0.282_094_8).collect()
}

/// A cloud of SH degree 0 surfels of one colour each.
pub fn cloud_of(specs: &[Spec], colors: &[[f32; 3]]) -> SurfelCloud {
    let mut c = SurfelCloud { sh_degree: 0, ..Default::default() };
    for (i, (m, q, s, o)) in specs.iter().enumerate() {
        c.means.extend_from_slice(m);
        c.quats.extend_from_slice(q);
        c.log_scales.extend_from_slice(s);
        c.opacities.push(*o);
        c.sh.extend(sh_dc(colors[i % colors.len()]));
    }
    c
}

/// A camera at the world origin looking down +z (world = camera axes).
pub fn origin_camera(width: u32, height: u32, f: f32) -> Camera {
    Camera {
        width,
        height,
        fx: f,
        fy: f,
        cx: width as f32 / 2.0,
        cy: height as f32 / 2.0,
        world_to_camera: Mat4::IDENTITY,
    }
}

/// The CPU forward on host data.
pub fn host_forward(cloud: &SurfelCloud, cam: &Camera, bg: [f32; 3], opts: &SurfelOptions) -> HostSurfelForward {
    let setup = SurfelSetup::new(*cam, *opts, cloud.sh_coeffs(), cloud.jacobians.is_some());
    cpu::surfel_forward_host(&cloud.host(bg), &setup)
}

/// Renders through the public API on `device`; returns \[H,W,10\] in the op's channel order and the radii.
pub fn render_on(
    device: &Device,
    cloud: &SurfelCloud,
    cam: &Camera,
    bg: [f32; 3],
    opts: &SurfelOptions,
) -> (Vec<f32>, Vec<f32>) {
    let s = cloud.to_surfels(device);
    let out = render_surfels(&s, cam, Tensor::<1>::from_floats(bg, device), opts, None);
    let [h, w] = [cam.height as usize, cam.width as usize];
    let image = Tensor::cat(
        vec![
            out.rgb,
            out.alpha.reshape([h, w, 1]),
            out.depth.reshape([h, w, 1]),
            out.normals,
            out.median_depth.reshape([h, w, 1]),
            out.distortion.reshape([h, w, 1]),
        ],
        2,
    );
    (floats(image), floats(out.radii))
}

/// A tensor's values as f32.
pub fn floats<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().convert::<f32>().try_into_vec::<f32>().unwrap()
}

/// Channel `c` of pixel `p` of an \[H,W,10\] image.
pub fn px(img: &[f32], p: usize, c: usize) -> f32 {
    img[p * SURFEL_CHANNELS + c]
}

/// Largest |a − b| − (abs + rel·|b|) (≤ 0 within tolerance) and the largest absolute error.
pub fn compare(a: &[f32], b: &[f32], abs: f32, rel: f32) -> (f32, f32) {
    assert_eq!(a.len(), b.len());
    let mut worst = f32::NEG_INFINITY;
    let mut max_err = 0.0f32;
    for (x, y) in a.iter().zip(b) {
        let err = (x - y).abs();
        max_err = max_err.max(err);
        worst = worst.max(err - (abs + rel * y.abs()));
    }
    (worst, max_err)
}

/// Deterministic loss weights in [−0.25, 0.75].
pub fn weights(len: usize) -> Vec<f32> {
    (0..len).map(|i| ((i as f32) * 12.9898).sin() * 0.5 + 0.25).collect()
}

/// The wgpu device, if an adapter exists (and a panic when AVATARBACK_REQUIRE_WGPU=1 and none does).
pub fn wgpu() -> Option<Device> {
    avatarback::device::wgpu_for_tests()
}

/// burn-ndarray (deprecated upstream, still selectable with `--device ndarray`).
#[allow(deprecated)]
pub fn ndarray() -> Device {
    Device::ndarray()
}

// ---- invariants ---------------------------------------------------------------------------------------------------

fn two_surfels() -> SurfelCloud {
    let specs: [Spec; 2] = [
        ([0.0, 0.0, 2.0], [1.0, 0.1, 0.0, 0.0], [-1.8, -2.0], 1.5),
        ([0.1, -0.05, 2.5], [0.9, 0.0, 0.3, 0.1], [-1.6, -1.7], 0.5),
    ];
    cloud_of(&specs, &[[0.9, 0.2, 0.1], [0.1, 0.5, 0.9]])
}

#[test]
fn no_surfels_render_the_background() {
    let cloud = SurfelCloud { sh_degree: 0, ..Default::default() };
    let (img, radii) =
        render_on(&Device::flex(), &cloud, &origin_camera(40, 30, 40.0), [0.2, 0.4, 0.6], &Default::default());
    assert!(radii.is_empty());
    for p in img.chunks(SURFEL_CHANNELS) {
        assert_eq!(p, &[0.2, 0.4, 0.6, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    }
}

/// Surfels behind the camera, nearer than the near plane, beyond the image edge, whose 1σ disk reaches the camera
/// plane, or with NaN/∞ in any input (the Jacobian included) are dropped: radius 0, image unchanged, gradients
/// finite.
#[test]
fn hidden_and_non_finite_surfels_change_nothing() {
    hidden_and_non_finite_surfels_change_nothing_on(&Device::flex());
}

#[test]
fn hidden_and_non_finite_surfels_change_nothing_on_wgpu() {
    let Some(gpu) = wgpu() else { return };
    hidden_and_non_finite_surfels_change_nothing_on(&gpu);
}

fn hidden_and_non_finite_surfels_change_nothing_on(device: &Device) {
    let cam = origin_camera(40, 30, 40.0);
    let opts = SurfelOptions::default();
    let base_cloud = two_surfels();
    let (base, _) = render_on(device, &base_cloud, &cam, [0.5; 3], &opts);
    let mut more = base_cloud.clone();
    let hidden: [Spec; 4] = [
        ([0.0, 0.0, -1.0], [1.0, 0.0, 0.0, 0.0], [-2.0, -2.0], 3.0),
        ([0.0, 0.0, 0.15], [1.0, 0.0, 0.0, 0.0], [-4.0, -4.0], 3.0),
        ([6.0, 0.0, 1.0], [1.0, 0.0, 0.0, 0.0], [-3.0, -3.0], 3.0),
        // A wide disk seen edge-on, centre in front but its 1σ disk crossing the camera plane.
        ([0.0, 0.0, 0.5], [0.5, 0.5, 0.5, 0.5], [1.0, 1.0], 3.0),
    ];
    for (m, q, s, o) in hidden {
        more.means.extend_from_slice(&m);
        more.quats.extend_from_slice(&q);
        more.log_scales.extend_from_slice(&s);
        more.opacities.push(o);
        more.sh.extend(sh_dc([1.0, 0.0, 0.0]));
    }
    let (img, radii) = render_on(device, &more, &cam, [0.5; 3], &opts);
    assert_eq!(img, base, "hidden surfels changed the image");
    assert_eq!(&radii[2..], &[0.0; 4]);

    let n = base_cloud.len();
    let jac = |c: &mut SurfelCloud| {
        let mut j: Vec<f32> = Vec::new();
        for _ in 0..c.len() {
            j.extend_from_slice(&[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]);
        }
        c.jacobians = Some(j);
    };
    let mut with_jac = base_cloud.clone();
    jac(&mut with_jac);
    let (base_j, _) = render_on(device, &with_jac, &cam, [0.5; 3], &opts);
    assert_eq!(base_j, base, "identity Jacobians must render exactly like none");
    for (field, v) in
        [("mean", f32::NAN), ("quat", f32::INFINITY), ("scale", f32::NAN), ("opacity", f32::NAN), ("jac", f32::NAN)]
    {
        let mut bad = base_cloud.clone();
        bad.means.extend_from_slice(&[0.0, 0.0, 2.0]);
        bad.quats.extend_from_slice(&[1.0, 0.0, 0.0, 0.0]);
        bad.log_scales.extend_from_slice(&[-2.0, -2.0]);
        bad.opacities.push(1.0);
        bad.sh.extend(sh_dc([0.0, 1.0, 0.0]));
        jac(&mut bad);
        match field {
            "mean" => bad.means[3 * n] = v,
            "quat" => bad.quats[4 * n + 1] = v,
            "scale" => bad.log_scales[2 * n + 1] = v,
            "opacity" => bad.opacities[n] = v,
            _ => bad.jacobians.as_mut().unwrap()[9 * n + 4] = v,
        }
        let (img, radii) = render_on(device, &bad, &cam, [0.5; 3], &opts);
        assert_eq!(img, base, "a non-finite {field} changed the image");
        assert_eq!(radii[n], 0.0, "a non-finite {field} was not dropped");
        let g = fd::TensorRenderer { device: device.clone(), cam }.grads(
            &bad,
            [0.5; 3],
            &weights(40 * 30 * SURFEL_CHANNELS),
            &opts,
        );
        for (name, v) in g {
            assert!(v.iter().all(|x| x.is_finite()), "{name} gradient not finite with a non-finite {field}");
        }
    }
}

#[test]
fn cpu_render_is_bitwise_deterministic_across_thread_counts() {
    let cam = Camera::look_at(Vec3::new(0.0, 0.0, 0.6), Vec3::ZERO, Vec3::Y, 120, 90, 180.0, 180.0);
    let mut cloud = SurfelCloud::from_gaussian_cloud(&avatarback::splat::bench::head_scene(4000, 11));
    cloud.jacobians = Some(
        (0..cloud.len() * 9).map(|i| (if i % 9 % 4 == 0 { 1.0 } else { 0.0 }) + 0.05 * (i as f32).sin()).collect(),
    );
    let opts = SurfelOptions::default();
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| {
            let image = host_forward(&cloud, &cam, [1.0; 3], &opts).image;
            let grads = fd::HostRenderer { cam }.grads(&cloud, [1.0; 3], &weights(120 * 90 * SURFEL_CHANNELS), &opts);
            (image, grads)
        })
    };
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<u32>>();
    let (image_one, one) = run(1);
    assert!(
        image_one.chunks(SURFEL_CHANNELS).filter(|p| p[3] > 0.5).count() > 1000,
        "the scene should cover the image"
    );
    for threads in [2, 3] {
        let (image, other) = run(threads);
        assert!(bits(&image_one) == bits(&image), "the forward differs between 1 and {threads} threads");
        for ((n, a), (_, b)) in one.iter().zip(&other) {
            assert!(bits(a) == bits(b), "{n} gradient differs between 1 and {threads} threads");
        }
    }
}

// ---- cpu vs wgpu --------------------------------------------------------------------------------------------------

#[test]
fn cpu_and_wgpu_agree_on_a_random_scene() {
    let Some(gpu) = wgpu() else { return };
    let cam = Camera::look_at(Vec3::new(0.0, 0.0, 0.6), Vec3::ZERO, Vec3::Y, 96, 80, 150.0, 150.0);
    let mut cloud = SurfelCloud::from_gaussian_cloud(&avatarback::splat::bench::head_scene(3000, 3));
    for s in &mut cloud.log_scales {
        *s += 0.5;
    }
    cloud.jacobians = Some(
        (0..cloud.len() * 9)
            .map(|i| (if i % 9 % 4 == 0 { 1.0 } else { 0.0 }) + 0.1 * (i as f32 * 0.37).sin())
            .collect(),
    );
    for opts in [
        SurfelOptions::default(),
        SurfelOptions { distortion: avatarback::splat::surfel::DistortionForm::Gsplat, ..Default::default() },
    ] {
        let (a, ra) = render_on(&Device::flex(), &cloud, &cam, [1.0; 3], &opts);
        let (b, rb) = render_on(&gpu, &cloud, &cam, [1.0; 3], &opts);
        let (worst, max_err) = compare(&b, &a, 1e-4, 1e-3);
        eprintln!("cpu vs wgpu forward ({:?}): max abs error {max_err:.3e}", opts.distortion);
        assert!(worst <= 0.0, "forward differs: {max_err}");
        assert_eq!(ra, rb, "radii differ");
        let w = weights(96 * 80 * SURFEL_CHANNELS);
        let cg = fd::TensorRenderer { device: Device::flex(), cam }.grads(&cloud, [1.0; 3], &w, &opts);
        let gg = fd::TensorRenderer { device: gpu.clone(), cam }.grads(&cloud, [1.0; 3], &w, &opts);
        for ((name, x), (_, y)) in cg.iter().zip(&gg) {
            let scale = x.iter().fold(0.0f32, |m, v| m.max(v.abs())).max(1e-6);
            let (_, max_err) = compare(y, x, 0.0, 0.0);
            eprintln!("cpu vs wgpu {name}: max abs error {max_err:.3e} of max {scale:.3e}");
            assert!(max_err <= 2e-3 * scale, "{name}: {max_err} vs scale {scale}");
        }
    }
}

// ---- the benchmark command ----------------------------------------------------------------------------------------

#[test]
fn bench_render_times_both_kinds_on_the_same_scenes() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("bench.json");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_avatarback"))
        .args(["bench", "render", "--kind", "3d,surfel", "--sizes", "2k", "--runs", "1", "--json"])
        .arg(&json)
        .output()
        .expect("run avatarback");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.lines().any(|l| l.contains("head_2k") && l.contains("surfel")), "{stdout}");
    let rows: Vec<serde_json::Value> = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    let kinds: Vec<&str> = rows.iter().map(|r| r["kind"].as_str().unwrap()).collect();
    assert_eq!(kinds, ["3d", "surfel"]);
    assert!(rows.iter().all(|r| r["gaussians"] == 2000 && r["forward_ms"].as_f64().unwrap() > 0.0));
}
