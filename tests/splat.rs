//! Renderer conformance: gsplat fixtures, finite-difference gradients, cpu vs wgpu, invariants, determinism.

use avatarback::splat::cpu::{self, HostSplats};
use avatarback::splat::ply::GaussianCloud;
use avatarback::splat::{self, Camera, Gaussians, RenderOptions, RenderSetup};
use burn::prelude::*;
use glam::{Mat4, Vec3};

const FIXTURES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/gsplat");

// ---- helpers ------------------------------------------------------------------------------------------------------

struct Fixture {
    cloud: GaussianCloud,
    /// [H,W,4]
    out: Vec<f32>,
}

fn load_fixture(name: &str) -> Fixture {
    let bytes = std::fs::read(format!("{FIXTURES}/{name}.safetensors")).expect("fixture present");
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let get = |k: &str| -> Vec<f32> { bytemuck::cast_slice::<u8, f32>(st.tensor(k).unwrap().data()).to_vec() };
    let n = st.tensor("opacities").unwrap().shape()[0];
    let cloud = GaussianCloud {
        means: get("means"),
        quats: get("quats"),
        log_scales: get("scales"),
        opacities: get("opacities"),
        sh: get("coeffs"),
        sh_degree: 3,
        binding: None,
    };
    assert_eq!(cloud.len(), n);
    Fixture { cloud, out: get("out_img") }
}

fn fixture_camera() -> Camera {
    let c2w = Mat4::from_cols_array_2d(&[
        [1.0, 0.0, 0.0, 0.123],
        [0.0, -1.0, 0.0, 0.456],
        [0.0, 0.0, -1.0, -8.0],
        [0.0, 0.0, 0.0, 1.0],
    ])
    .transpose();
    Camera::from_c2w_opengl(c2w, 123, 82, 61.5, 61.5, 61.5, 41.0).unwrap()
}

fn host(cloud: &GaussianCloud, bg: [f32; 3]) -> HostSplats {
    HostSplats {
        means: cloud.means.clone(),
        quats: cloud.quats.clone(),
        log_scales: cloud.log_scales.clone(),
        opacities: cloud.opacities.clone(),
        sh: cloud.sh.clone(),
        background: bg,
        k: cloud.sh_coeffs(),
    }
}

/// Renders through the public API on `device`; returns [H,W,5] (rgb, alpha, depth) and radii.
fn render_on(
    device: &Device,
    cloud: &GaussianCloud,
    cam: &Camera,
    bg: [f32; 3],
    opts: &RenderOptions,
) -> (Vec<f32>, Vec<f32>) {
    let g = cloud.to_gaussians(device);
    let out = splat::render(&g, cam, Tensor::<1>::from_floats(bg, device), opts, None);
    let rgb = out.rgb.into_data().convert::<f32>().try_into_vec::<f32>().unwrap();
    let alpha = out.alpha.into_data().convert::<f32>().try_into_vec::<f32>().unwrap();
    let depth = out.depth.into_data().convert::<f32>().try_into_vec::<f32>().unwrap();
    let mut img = Vec::with_capacity(alpha.len() * 5);
    for p in 0..alpha.len() {
        img.extend_from_slice(&rgb[p * 3..p * 3 + 3]);
        img.push(alpha[p]);
        img.push(depth[p]);
    }
    (img, out.radii.into_data().convert::<f32>().try_into_vec::<f32>().unwrap())
}

/// Largest violation of |a − b| ≤ abs + rel·|b| (≤ 0 means within tolerance) and the largest absolute error.
fn compare(a: &[f32], b: &[f32], abs: f32, rel: f32) -> (f32, f32) {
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

fn wgpu() -> Option<Device> {
    avatarback::device::wgpu_for_tests()
}

// ---- fixtures -----------------------------------------------------------------------------------------------------

fn check_fixture(device: &Device, name: &str) {
    let fx = load_fixture(name);
    let cam = fixture_camera();
    let (img, _) = render_on(device, &fx.cloud, &cam, [0.0; 3], &RenderOptions::gsplat_classic());
    let ours: Vec<f32> = img.chunks(5).flat_map(|p| [p[0], p[1], p[2], p[3]]).collect();
    let (worst, max_err) = compare(&ours, &fx.out, 1e-4, 0.01);
    eprintln!("{name}: max abs error {max_err:.3e}");
    assert!(worst <= 0.0, "{name}: outside 1e-4 + 1% (max abs error {max_err})");
    // Tighter than the stated tolerance: what this renderer reaches.
    assert!(max_err < 1e-5, "{name}: max abs error {max_err}");
}

#[test]
fn gsplat_fixtures_match_on_cpu() {
    for name in ["tiny_case", "basic_case"] {
        check_fixture(&Device::flex(), name);
    }
}

#[test]
fn gsplat_fixtures_match_on_ndarray() {
    for name in ["tiny_case", "basic_case"] {
        check_fixture(&ndarray(), name);
    }
}

/// burn-ndarray (deprecated upstream, still selectable with `--device ndarray`).
#[allow(deprecated)]
fn ndarray() -> Device {
    Device::ndarray()
}

#[test]
fn gsplat_fixtures_match_on_wgpu() {
    let Some(d) = wgpu() else { return };
    for name in ["tiny_case", "basic_case"] {
        check_fixture(&d, name);
    }
}

// ---- finite differences -------------------------------------------------------------------------------------------

/// A 32×32 test scene: anisotropic rotated splats, SH degree 3, overlaps, and a stack of opaque splats that stops
/// compositing early.
/// One splat of a hand-made scene: mean, quaternion (w, x, y, z), log scales, logit opacity.
type Splat = ([f32; 3], [f32; 4], [f32; 3], f32);

fn fd_scene() -> (GaussianCloud, Camera) {
    let cam = Camera::look_at(Vec3::new(0.05, -0.02, -2.0), Vec3::ZERO, Vec3::new(0.0, -1.0, 0.0), 32, 32, 40.0, 42.0);
    let mut c = GaussianCloud { sh_degree: 3, ..Default::default() };
    let splats: [Splat; 6] = [
        ([0.0, 0.0, 0.0], [0.9, 0.1, -0.3, 0.2], [-2.2, -1.6, -2.0], 2.0),
        ([0.25, 0.1, 0.2], [0.5, 0.6, 0.1, -0.4], [-1.7, -2.4, -1.9], 0.3),
        ([-0.2, -0.25, -0.1], [0.2, -0.3, 0.8, 0.4], [-2.0, -2.0, -1.5], 1.2),
        // In front of the first splat: a translucent splat and two nearly opaque ones (o ≈ 0.985, below the
        // alpha clamp), behind which the transmittance is ~2e-4, so the first splat stops compositing where it
        // is dense. The stop is a discontinuity of the image, but the jumps it causes are ~1e-4 per pixel.
        ([0.05, 0.0, -0.4], [1.0, 0.0, 0.0, 0.1], [-1.8, -1.9, -2.0], -1.0),
        ([0.02, 0.03, -0.5], [1.0, 0.2, 0.0, 0.0], [-1.9, -1.8, -2.0], 4.2),
        ([0.0, 0.05, -0.6], [1.0, 0.0, 0.3, 0.0], [-2.0, -1.9, -2.1], 4.1),
    ];
    for (i, (m, q, s, o)) in splats.iter().enumerate() {
        c.means.extend_from_slice(m);
        c.quats.extend_from_slice(q);
        c.log_scales.extend_from_slice(s);
        c.opacities.push(*o);
        for k in 0..16 {
            for ch in 0..3 {
                let v = ((i * 48 + k * 3 + ch) as f32 * 0.7).sin();
                c.sh.push(if k == 0 { v * 1.2 } else { v * 0.15 });
            }
        }
    }
    (c, cam)
}

fn weights(len: usize) -> Vec<f32> {
    (0..len).map(|i| ((i as f32) * 12.9898).sin() * 0.5 + 0.25).collect()
}

fn loss(img: &[f32], w: &[f32]) -> f64 {
    img.iter().zip(w).map(|(a, b)| *a as f64 * *b as f64).sum()
}

fn fd_options() -> RenderOptions {
    RenderOptions { smooth_cutoff: 3e-3, ..RenderOptions::default() }
}

/// Analytic gradients of Σ image·w (over rgb, alpha and depth) from one backend.
trait Gradients {
    fn grads(&self, cloud: &GaussianCloud, bg: [f32; 3], w: &[f32], opts: &RenderOptions) -> Vec<(String, Vec<f32>)>;
}

/// The CPU rasteriser called directly on host memory.
struct HostRenderer {
    cam: Camera,
}

impl Gradients for HostRenderer {
    fn grads(&self, cloud: &GaussianCloud, bg: [f32; 3], w: &[f32], opts: &RenderOptions) -> Vec<(String, Vec<f32>)> {
        let setup = RenderSetup::new(self.cam, *opts, cloud.sh_coeffs());
        let h = host(cloud, bg);
        let f = cpu::forward_host(&h, &setup);
        let g = cpu::backward_host(&h, &f, w, &setup);
        named(g.means, g.quats, g.log_scales, g.opacities, g.sh, g.background.to_vec())
    }
}

fn named(m: Vec<f32>, q: Vec<f32>, s: Vec<f32>, o: Vec<f32>, sh: Vec<f32>, bg: Vec<f32>) -> Vec<(String, Vec<f32>)> {
    vec![
        ("means".into(), m),
        ("quats".into(), q),
        ("log_scales".into(), s),
        ("opacities".into(), o),
        ("sh".into(), sh),
        ("background".into(), bg),
    ]
}

/// Through the public API and burn's autodiff on any device.
struct TensorRenderer {
    device: Device,
    cam: Camera,
}

impl TensorRenderer {
    fn image(&self, g: &Gaussians, bg: Tensor<1>, opts: &RenderOptions) -> Tensor<3> {
        let out = splat::render(g, &self.cam, bg, opts, None);
        let [h, w] = [self.cam.height as usize, self.cam.width as usize];
        Tensor::cat(vec![out.rgb, out.alpha.reshape([h, w, 1]), out.depth.reshape([h, w, 1])], 2)
    }
}

impl Gradients for TensorRenderer {
    fn grads(
        &self,
        cloud: &GaussianCloud,
        bg: [f32; 3],
        weights: &[f32],
        opts: &RenderOptions,
    ) -> Vec<(String, Vec<f32>)> {
        let ad = self.device.clone().autodiff();
        let g0 = cloud.to_gaussians(&ad);
        let g = Gaussians {
            means: g0.means.require_grad(),
            quats: g0.quats.require_grad(),
            log_scales: g0.log_scales.require_grad(),
            logit_opacities: g0.logit_opacities.require_grad(),
            sh: g0.sh.require_grad(),
        };
        let bgt = Tensor::<1>::from_floats(bg, &ad).require_grad();
        let [h, w] = [self.cam.height as usize, self.cam.width as usize];
        let wt = Tensor::<3>::from_data(TensorData::new(weights.to_vec(), [h, w, 5]), &ad);
        let l = (self.image(&g, bgt.clone(), opts) * wt).sum();
        let grads = l.backward();
        let v = |t: Option<Tensor<2>>| t.unwrap().into_data().convert::<f32>().try_into_vec::<f32>().unwrap();
        named(
            v(g.means.grad(&grads)),
            v(g.quats.grad(&grads)),
            v(g.log_scales.grad(&grads)),
            g.logit_opacities.grad(&grads).unwrap().into_data().convert::<f32>().try_into_vec::<f32>().unwrap(),
            g.sh.grad(&grads).unwrap().into_data().convert::<f32>().try_into_vec::<f32>().unwrap(),
            bgt.grad(&grads).unwrap().into_data().convert::<f32>().try_into_vec::<f32>().unwrap(),
        )
    }
}

fn param_mut<'a>(c: &'a mut GaussianCloud, bg: &'a mut [f32; 3], name: &str) -> &'a mut [f32] {
    match name {
        "means" => &mut c.means,
        "quats" => &mut c.quats,
        "log_scales" => &mut c.log_scales,
        "opacities" => &mut c.opacities,
        "sh" => &mut c.sh,
        _ => bg,
    }
}

const PARAMS: [&str; 6] = ["means", "quats", "log_scales", "opacities", "sh", "background"];

/// Central differences of every parameter (with the CPU forward in f64 sums) against a backend's analytic
/// gradients. Early termination makes the image piecewise smooth: a pixel whose stopping point moves under any
/// ±eps perturbation lies on a seam between two smooth pieces, so it gets zero weight in both the numeric and the
/// analytic gradient; every other pixel, terminated or not, is checked.
fn finite_difference_check(backend: &dyn Gradients, label: &str, opts: &RenderOptions) {
    let (cloud, cam) = fd_scene();
    let bg = [0.3f32, 0.6, 0.9];
    let setup = RenderSetup::new(cam, *opts, cloud.sh_coeffs());
    let eps = 2e-3f32;
    let render = |c: &GaussianCloud, b: [f32; 3]| cpu::forward_host(&host(c, b), &setup);
    let base = render(&cloud, bg);
    let perturbed = |name: &str, i: usize, delta: f32| {
        let mut c = cloud.clone();
        let mut b = bg;
        param_mut(&mut c, &mut b, name)[i] += delta;
        render(&c, b)
    };
    let sizes: Vec<(&str, usize)> =
        PARAMS.iter().map(|n| (*n, param_mut(&mut cloud.clone(), &mut bg.clone(), n).len())).collect();
    // Four-point central differences (error O(eps⁴)), so eps can be large enough to keep f32 rounding noise of
    // the image small.
    let steps = [2.0 * eps, eps, -eps, -2.0 * eps];
    let mut seam = vec![false; base.last.len()];
    let mut samples = Vec::new();
    for &(name, len) in &sizes {
        for i in 0..len {
            let renders: Vec<_> = steps.iter().map(|d| perturbed(name, i, *d)).collect();
            for r in &renders {
                for p in 0..seam.len() {
                    seam[p] |= r.last[p] != base.last[p];
                }
            }
            samples.push((name, i, renders.into_iter().map(|r| r.image).collect::<Vec<_>>()));
        }
    }
    let mut w = weights(base.image.len());
    for (p, s) in seam.iter().enumerate() {
        if *s {
            w[p * 5..p * 5 + 5].iter_mut().for_each(|v| *v = 0.0);
        }
    }
    let analytic = backend.grads(&cloud, bg, &w, opts);
    // abs_tol covers the f32 rounding of the image (≈1e-7 per pixel, summed over the pixels a splat covers and
    // divided by 12·eps); rel_tol is the usual 1 %.
    let (abs_tol, rel_tol) = (2e-3f64, 1e-2f64);
    let mut worst = (f64::NEG_INFINITY, String::new());
    for (name, i, imgs) in &samples {
        let l: Vec<f64> = imgs.iter().map(|img| loss(img, &w)).collect();
        let num = (8.0 * (l[1] - l[2]) - (l[0] - l[3])) / (12.0 * eps as f64);
        let an = analytic.iter().find(|(n, _)| n == name).unwrap().1[*i] as f64;
        let excess = (num - an).abs() - (abs_tol + rel_tol * num.abs().max(an.abs()));
        if excess > worst.0 {
            worst = (excess, format!("{name}[{i}]: numeric {num:.6} analytic {an:.6}"));
        }
    }
    let seams = seam.iter().filter(|s| **s).count();
    eprintln!("{label}: {} gradients, {seams} seam pixels of {}, worst {}", samples.len(), seam.len(), worst.1);
    assert!(seams < seam.len() / 10, "too many seam pixels: {seams}");
    assert!(worst.0 <= 0.0, "{label}: gradient mismatch at {}", worst.1);
}

#[test]
fn finite_differences_cpu_host() {
    let (_, cam) = fd_scene();
    finite_difference_check(&HostRenderer { cam }, "cpu host", &fd_options());
}

#[test]
fn finite_differences_cpu_antialiased() {
    let (_, cam) = fd_scene();
    let opts = RenderOptions { antialiased: true, ..fd_options() };
    finite_difference_check(&HostRenderer { cam }, "cpu antialiased", &opts);
}

#[test]
fn finite_differences_cpu_autodiff() {
    let (_, cam) = fd_scene();
    finite_difference_check(&TensorRenderer { device: Device::flex(), cam }, "cpu autodiff", &fd_options());
}

#[test]
fn finite_differences_ndarray_autodiff() {
    let (_, cam) = fd_scene();
    finite_difference_check(&TensorRenderer { device: ndarray(), cam }, "ndarray autodiff", &fd_options());
}

#[test]
fn finite_differences_wgpu() {
    let Some(device) = wgpu() else { return };
    let (_, cam) = fd_scene();
    finite_difference_check(&TensorRenderer { device: device.clone(), cam }, "wgpu", &fd_options());
    let antialiased = RenderOptions { antialiased: true, ..fd_options() };
    finite_difference_check(&TensorRenderer { device, cam }, "wgpu antialiased", &antialiased);
}

#[test]
fn fd_scene_exercises_early_termination() {
    let (cloud, cam) = fd_scene();
    let setup = RenderSetup::new(cam, fd_options(), cloud.sh_coeffs());
    let f = cpu::forward_host(&host(&cloud, [0.0; 3]), &setup);
    // Some pixel stopped before its tile's last splat although its transmittance is tiny.
    let (gw, _) = setup.tile_grid();
    let stopped = (0..32 * 32).any(|p| {
        let tile = (p / 32 / 16) * gw as usize + (p % 32) / 16;
        f.final_t[p] < 1e-3 && f.last[p] < f.tile_offsets[tile + 1]
    });
    let min_t = f.final_t.iter().copied().fold(1.0f32, f32::min);
    assert!(stopped, "no pixel terminated early (min transmittance {min_t})");
}

// ---- cpu vs wgpu --------------------------------------------------------------------------------------------------

#[test]
fn cpu_and_wgpu_agree_on_random_scenes() {
    let Some(gpu) = wgpu() else { return };
    let cam = Camera::look_at(Vec3::new(0.0, 0.0, 0.6), Vec3::ZERO, Vec3::Y, 96, 80, 150.0, 150.0);
    let mut cloud = splat::bench::head_scene(3000, 3);
    for s in &mut cloud.log_scales {
        *s += 0.5;
    }
    let opts = RenderOptions::default();
    let (a, ra) = render_on(&Device::flex(), &cloud, &cam, [1.0, 1.0, 1.0], &opts);
    let (b, rb) = render_on(&gpu, &cloud, &cam, [1.0, 1.0, 1.0], &opts);
    let (worst, max_err) = compare(&b, &a, 1e-4, 1e-3);
    eprintln!("cpu vs wgpu forward: max abs error {max_err:.3e}");
    assert!(worst <= 0.0, "forward differs: {max_err}");
    assert_eq!(ra, rb, "radii differ");

    let w = weights(96 * 80 * 5);
    let cg = TensorRenderer { device: Device::flex(), cam }.grads(&cloud, [1.0; 3], &w, &opts);
    let gg = TensorRenderer { device: gpu, cam }.grads(&cloud, [1.0; 3], &w, &opts);
    for ((name, x), (_, y)) in cg.iter().zip(&gg) {
        let scale = x.iter().fold(0.0f32, |m, v| m.max(v.abs())).max(1e-6);
        let (_, max_err) = compare(y, x, 0.0, 0.0);
        eprintln!("cpu vs wgpu {name}: max abs error {max_err:.3e} of max {scale:.3e}");
        assert!(max_err <= 2e-3 * scale, "{name}: {max_err} vs scale {scale}");
    }
}

// ---- single GPU passes --------------------------------------------------------------------------------------------

/// Deterministic pseudo-random u32s (a 64-bit LCG), each below `bound`.
fn lcg_values(n: usize, seed: u64, bound: u32) -> Vec<u32> {
    let mut state = seed;
    (0..n)
        .map(|_| {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((state >> 33) as u32) % bound
        })
        .collect()
}

#[test]
fn gpu_bitonic_sort_matches_a_host_sort() {
    let Some(gpu) = wgpu() else { return };
    // 3000 keys (not a power of two) over few tiles and depths, so ties on the tile, on (tile, depth) and whole
    // duplicate keys all occur; then a power-of-two length and a single key.
    for (n, seed) in [(3000usize, 1u64), (1024, 2), (1, 3)] {
        let tiles = lcg_values(n, seed, 24);
        let depths = lcg_values(n, seed + 10, 40);
        let ids = lcg_values(n, seed + 20, 500);
        let keys: Vec<[u32; 3]> = (0..n).map(|i| [tiles[i], depths[i], ids[i]]).collect();
        let mut expected = keys.clone();
        expected.sort();
        assert!(n < 3000 || expected.windows(2).any(|w| w[0] == w[1]), "the input should hold duplicate keys");
        let sorted = splat::gpu::sort_keys_on(&gpu, &keys).expect("sort on wgpu");
        assert_eq!(sorted, expected, "{n} keys");
    }
}

#[test]
fn gpu_prefix_sum_matches_a_host_exclusive_scan() {
    let Some(gpu) = wgpu() else { return };
    // 3001 counts (not a multiple of the 256 threads) with zeros among them; then fewer counts than threads.
    for (n, seed) in [(3001usize, 4u64), (100, 5), (1, 6)] {
        let counts = lcg_values(n, seed, 9);
        let mut expected = Vec::with_capacity(n + 1);
        let mut run = 0u32;
        for &c in &counts {
            expected.push(run);
            run += c;
        }
        expected.push(run);
        let (offsets, total) = splat::gpu::prefix_sum_on(&gpu, &counts).expect("prefix sum on wgpu");
        assert_eq!(offsets, expected, "{n} counts");
        assert_eq!(total, run, "{n} counts: total");
    }
}

// ---- invariants ---------------------------------------------------------------------------------------------------

fn small_cam() -> Camera {
    Camera::look_at(Vec3::new(0.0, 0.0, -2.0), Vec3::ZERO, Vec3::new(0.0, -1.0, 0.0), 40, 30, 40.0, 40.0)
}

#[test]
fn no_gaussians_render_the_background() {
    let cloud = GaussianCloud { sh_degree: 0, ..Default::default() };
    let (img, _) = render_on(&Device::flex(), &cloud, &small_cam(), [0.2, 0.4, 0.6], &RenderOptions::default());
    for p in img.chunks(5) {
        assert_eq!(p, &[0.2, 0.4, 0.6, 0.0, 0.0]);
    }
}

#[test]
fn hidden_gaussians_change_nothing() {
    let (cloud, _) = fd_scene();
    let cam = small_cam();
    let opts = RenderOptions::default();
    let (base, _) = render_on(&Device::flex(), &cloud, &cam, [0.5; 3], &opts);
    let mut more = cloud.clone();
    // Behind the camera, beyond the image edge, and below the near plane.
    for m in [[0.0, 0.0, -3.0], [5.0, 0.0, 0.0], [0.0, 0.0, -1.995]] {
        more.means.extend_from_slice(&m);
        more.quats.extend_from_slice(&[1.0, 0.0, 0.0, 0.0]);
        more.log_scales.extend_from_slice(&[-3.0; 3]);
        more.opacities.push(3.0);
        more.sh.extend((0..48).map(|i| if i < 3 { 1.0 } else { 0.0 }));
    }
    let (img, radii) = render_on(&Device::flex(), &more, &cam, [0.5; 3], &opts);
    assert_eq!(img, base);
    assert_eq!(&radii[cloud.len()..], &[0.0, 0.0, 0.0]);
}

#[test]
fn non_finite_inputs_do_not_poison_other_pixels() {
    let (cloud, _) = fd_scene();
    let cam = small_cam();
    let opts = RenderOptions::default();
    let (base, _) = render_on(&Device::flex(), &cloud, &cam, [0.5; 3], &opts);
    let mut bad = cloud.clone();
    for (i, v) in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY].into_iter().enumerate() {
        bad.means.extend_from_slice(&[0.0, 0.0, 0.0]);
        bad.quats.extend_from_slice(&[1.0, 0.0, 0.0, 0.0]);
        bad.log_scales.extend_from_slice(&[-2.0; 3]);
        bad.opacities.push(1.0);
        bad.sh.extend((0..48).map(|_| 0.1));
        let n = bad.len() - 1;
        match i {
            0 => bad.means[3 * n] = v,
            1 => bad.log_scales[3 * n + 1] = v,
            _ => bad.quats[4 * n] = v,
        }
    }
    let mut nan_quat = cloud.clone();
    nan_quat.quats[0] = f32::NAN;
    let (img, radii) = render_on(&Device::flex(), &bad, &cam, [0.5; 3], &opts);
    assert_eq!(img, base, "non-finite splats changed the image");
    assert!(radii[cloud.len()..].iter().all(|r| *r == 0.0));
    // A splat with a NaN quaternion is dropped: radius 0, and the image is that of the scene without it.
    let (img, radii) = render_on(&Device::flex(), &nan_quat, &cam, [0.5; 3], &opts);
    assert!(img.iter().all(|v| v.is_finite()));
    assert_eq!(radii[0], 0.0, "the NaN-quaternion splat was not dropped");
    let without_first = GaussianCloud {
        means: cloud.means[3..].to_vec(),
        quats: cloud.quats[4..].to_vec(),
        log_scales: cloud.log_scales[3..].to_vec(),
        opacities: cloud.opacities[1..].to_vec(),
        sh: cloud.sh[48..].to_vec(),
        ..cloud.clone()
    };
    let (img_without, _) = render_on(&Device::flex(), &without_first, &cam, [0.5; 3], &opts);
    assert_eq!(img, img_without, "the dropped splat still contributes");
    let g = HostRenderer { cam }.grads(&bad, [0.5; 3], &weights(40 * 30 * 5), &opts);
    for (name, v) in g {
        assert!(v.iter().all(|x| x.is_finite()), "{name} gradient not finite");
    }
}

#[test]
fn cpu_render_is_bitwise_deterministic_across_thread_counts() {
    let cam = Camera::look_at(Vec3::new(0.0, 0.0, 0.6), Vec3::ZERO, Vec3::Y, 120, 90, 180.0, 180.0);
    let cloud = splat::bench::head_scene(4000, 11);
    let opts = RenderOptions::default();
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| {
            let setup = RenderSetup::new(cam, opts, cloud.sh_coeffs());
            let image = cpu::forward_host(&host(&cloud, [1.0; 3]), &setup).image;
            let grads = HostRenderer { cam }.grads(&cloud, [1.0; 3], &weights(120 * 90 * 5), &opts);
            (image, grads)
        })
    };
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<u32>>();
    let (image_one, one) = run(1);
    for threads in [2, 3] {
        let (image, other) = run(threads);
        assert!(bits(&image_one) == bits(&image), "the forward image differs between 1 and {threads} threads");
        for ((n, a), (_, b)) in one.iter().zip(&other) {
            assert!(bits(a) == bits(b), "{n} gradient differs between 1 and {threads} threads");
        }
    }
}

/// The probe's gradient is INRIA's densification statistic, ‖∂L/∂μ₂D‖ with μ₂D in NDC units (pixel gradients times
/// W/2 and H/2), the scale GaussianAvatars' 0.0002 threshold is set for. Shifting the principal point by δ shifts
/// every projected mean by δ pixels and nothing else (the 2-D covariance, depth and SH direction do not depend on
/// cx, cy), so in a one-splat scene central differences of the loss in cx and cy are the pixel-space mean gradient,
/// computed without any of the renderer's backward code.
#[test]
fn grad_probe_is_the_ndc_mean_gradient_norm_by_finite_differences() {
    let (scene, cam) = fd_scene();
    let opts = fd_options();
    let ad = Device::flex().autodiff();
    let bg = [0.2f32, 0.4, 0.1];
    for i in 0..3 {
        let cloud = GaussianCloud {
            means: scene.means[3 * i..3 * i + 3].to_vec(),
            quats: scene.quats[4 * i..4 * i + 4].to_vec(),
            log_scales: scene.log_scales[3 * i..3 * i + 3].to_vec(),
            // Translucent (o ≈ 0.23), so α has fallen below 1/255 before the 3σ box that bounds a splat's pixels:
            // the image then moves smoothly with the mean, with no pixels switching at the box edge.
            opacities: vec![-1.2],
            sh: scene.sh[48 * i..48 * (i + 1)].to_vec(),
            sh_degree: 3,
            binding: None,
        };
        let w = weights((cam.width * cam.height * 3) as usize);
        let g = cloud.to_gaussians(&ad);
        let probe = Tensor::<1>::zeros([1], &ad).require_grad();
        let out = splat::render(&g, &cam, Tensor::from_floats(bg, &ad), &opts, Some(probe.clone()));
        let r = Tensor::<3>::from_data(TensorData::new(w.clone(), [cam.height as usize, cam.width as usize, 3]), &ad);
        let grads = (out.rgb * r).sum().backward();
        let analytic = probe.grad(&grads).unwrap().into_scalar::<f32>() as f64;

        let rgb_loss = |c: Camera| -> f64 {
            let img = cpu::forward_host(&host(&cloud, bg), &RenderSetup::new(c, opts, cloud.sh_coeffs())).image;
            img.chunks_exact(5)
                .zip(w.chunks_exact(3))
                .map(|(p, q)| (0..3).map(|k| p[k] as f64 * q[k] as f64).sum::<f64>())
                .sum()
        };
        let eps = 1e-2f32;
        let shifted = |dx: f32, dy: f32| Camera { cx: cam.cx + dx, cy: cam.cy + dy, ..cam };
        let d = |a: Camera, b: Camera| (rgb_loss(a) - rgb_loss(b)) / (2.0 * eps as f64);
        let dx = d(shifted(eps, 0.0), shifted(-eps, 0.0));
        let dy = d(shifted(0.0, eps), shifted(0.0, -eps));
        let numeric = ((dx * cam.width as f64 / 2.0).powi(2) + (dy * cam.height as f64 / 2.0).powi(2)).sqrt();
        eprintln!("splat {i}: probe {analytic:.6}, finite differences {numeric:.6}");
        assert!(numeric > 1e-3, "the splat must be visible");
        // Measured: 0.4–1.0 % apart (the central differences carry the rasteriser's pixel-level rounding).
        assert!((analytic - numeric).abs() <= 2e-2 * numeric, "splat {i}: {analytic} vs {numeric}");
    }
}

// ---- the render command -------------------------------------------------------------------------------------------

fn avatarback(args: &[&str]) -> (i32, String) {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_avatarback")).args(args).output().expect("run avatarback");
    let stderr = String::from_utf8_lossy(&out.stderr).to_string();
    (out.status.code().unwrap_or(-1), stderr)
}

fn fixture_camera_json(dir: &std::path::Path, extra: &str) -> std::path::PathBuf {
    let path = dir.join("camera.json");
    let text = format!(
        r#"{{"w": 123, "h": 82, "fl_x": 61.5, "fl_y": 61.5, "cx": 61.5, "cy": 41.0, {extra}
            "transform_matrix": [[1,0,0,0.123],[0,-1,0,0.456],[0,0,-1,-8],[0,0,0,1]]}}"#
    );
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn render_command_writes_png_and_raw() {
    let dir = tempfile::tempdir().unwrap();
    let ply_path = dir.path().join("scene.ply");
    avatarback::splat::ply::write_ply(&ply_path, &load_fixture("basic_case").cloud).unwrap();
    let cam = fixture_camera_json(dir.path(), r#""background": [0, 0, 0],"#);
    let png = dir.path().join("out.png");
    let raw = dir.path().join("out.safetensors");
    let (code, err) = avatarback(&[
        "render",
        "--ply",
        ply_path.to_str().unwrap(),
        "--camera",
        cam.to_str().unwrap(),
        "--out",
        png.to_str().unwrap(),
        "--raw",
        raw.to_str().unwrap(),
        "--max-alpha",
        "0.999",
    ]);
    assert_eq!(code, 0, "{err}");
    let img = image::open(&png).unwrap();
    assert_eq!((img.width(), img.height()), (123, 82));
    let bytes = std::fs::read(&raw).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    assert_eq!(st.tensor("rgb").unwrap().shape(), &[82, 123, 3]);
    assert_eq!(st.tensor("alpha").unwrap().shape(), &[82, 123]);
    // The raw render is the fixture (INRIA radius rule; the fixture used gsplat's, which differs only where α < 1/255).
    let rgb: &[f32] = bytemuck::cast_slice(st.tensor("rgb").unwrap().data());
    let fx = load_fixture("basic_case");
    let reference: Vec<f32> = fx.out.chunks(4).flat_map(|p| [p[0], p[1], p[2]]).collect();
    let (worst, max_err) = compare(rgb, &reference, 1e-4, 0.01);
    assert!(worst <= 0.0, "render command output differs from the fixture by {max_err}");
}

#[test]
fn render_command_rejects_bad_input_with_exit_code_2() {
    let dir = tempfile::tempdir().unwrap();
    let good_ply = dir.path().join("good.ply");
    avatarback::splat::ply::write_ply(&good_ply, &load_fixture("tiny_case").cloud).unwrap();
    let bytes = std::fs::read(&good_ply).unwrap();
    let write = |name: &str, data: &[u8]| {
        let p = dir.path().join(name);
        std::fs::write(&p, data).unwrap();
        p
    };
    let truncated = write("truncated.ply", &bytes[..bytes.len() - 7]);
    let misnamed = write("misnamed.ply", &String::from_utf8_lossy(&bytes).replace("rot_2", "rot_x").into_bytes());
    let mut nan_cloud = load_fixture("tiny_case").cloud;
    nan_cloud.opacities[2] = f32::NAN;
    let nan = dir.path().join("nan.ply");
    avatarback::splat::ply::write_ply(&nan, &nan_cloud).unwrap();
    let good_cam = fixture_camera_json(dir.path(), "");
    let missing_key = write("missing_key.json", br#"{"w": 10, "h": 10, "fl_x": 5, "fl_y": 5, "cx": 5, "transform_matrix": [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}"#);
    let singular = write("singular.json", br#"{"w": 10, "h": 10, "fl_x": 5, "fl_y": 5, "cx": 5, "cy": 5, "transform_matrix": [[0,0,0,0],[0,0,0,0],[0,0,0,0],[0,0,0,1]]}"#);
    let zero = write("zero.json", br#"{"w": 0, "h": 10, "fl_x": 5, "fl_y": 5, "cx": 5, "cy": 5, "transform_matrix": [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}"#);
    let s = |p: &std::path::PathBuf| p.to_str().unwrap().to_string();
    let out = s(&dir.path().join("o.png"));
    let cases = [
        (s(&truncated), s(&good_cam), "truncated.ply", "truncated body"),
        (s(&misnamed), s(&good_cam), "misnamed.ply", "missing property `rot_2`"),
        (s(&nan), s(&good_cam), "nan.ply", "non-finite"),
        (s(&dir.path().join("absent.ply")), s(&good_cam), "absent.ply", "cannot open"),
        (s(&good_ply), s(&missing_key), "missing_key.json", "missing field `cy`"),
        (s(&good_ply), s(&singular), "singular.json", "not invertible"),
        (s(&good_ply), s(&zero), "zero.json", "empty"),
    ];
    for (ply, cam, file, msg) in cases {
        let (code, err) = avatarback(&["render", "--ply", &ply, "--camera", &cam, "--out", &out]);
        assert_eq!(code, 2, "{file}: exit code {code}, stderr {err}");
        assert!(err.contains(file) && err.contains(msg), "{file}: stderr `{err}` lacks `{msg}`");
        assert!(!err.contains("panicked"), "{file}: panic: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{file}: not one line: {err}");
        assert!(!std::path::Path::new(&out).exists(), "an output was written for bad input");
    }
}
