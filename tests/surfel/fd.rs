//! Finite differences of every input (means, quaternions, log scales, opacities, SH, Jacobians, background) on
//! every backend, and the densification probe against differences in the principal point.

use avatarback::splat::math::ALPHA_THRESHOLD;
use avatarback::splat::surfel::cpu;
use avatarback::splat::surfel::math::{surfel_hit, LocalSurfel};
use avatarback::splat::surfel::{
    render_surfels, DistortionForm, SurfelCloud, SurfelOptions, SurfelSetup, Surfels, SURFEL_CHANNELS,
};
use avatarback::splat::Camera;
use burn::prelude::*;
use glam::{Vec2, Vec3};

use super::{floats, host_forward, ndarray, weights, wgpu, Spec};

/// Named gradients of Σ image·w, in a fixed order.
pub type Named = Vec<(String, Vec<f32>)>;

/// Analytic gradients from one backend.
pub trait Gradients {
    /// Gradients of Σ image·w (all ten channels) for `cloud` over `bg`.
    fn grads(&self, cloud: &SurfelCloud, bg: [f32; 3], w: &[f32], opts: &SurfelOptions) -> Named;
}

/// The CPU rasteriser on host memory.
pub struct HostRenderer {
    /// Camera.
    pub cam: Camera,
}

impl Gradients for HostRenderer {
    fn grads(&self, cloud: &SurfelCloud, bg: [f32; 3], w: &[f32], opts: &SurfelOptions) -> Named {
        let setup = SurfelSetup::new(self.cam, *opts, cloud.sh_coeffs(), cloud.jacobians.is_some());
        let h = cloud.host(bg);
        let f = cpu::surfel_forward_host(&h, &setup);
        let g = cpu::surfel_backward_host(&h, &f, w, &setup);
        named(g.means, g.quats, g.log_scales, g.opacities, g.sh, g.jacobians, g.background.to_vec())
    }
}

fn named(m: Vec<f32>, q: Vec<f32>, s: Vec<f32>, o: Vec<f32>, sh: Vec<f32>, j: Vec<f32>, bg: Vec<f32>) -> Named {
    let names = ["means", "quats", "log_scales", "opacities", "sh", "jacobians", "background"];
    names.iter().map(ToString::to_string).zip([m, q, s, o, sh, j, bg]).collect()
}

/// Through the public API and burn's autodiff on any device.
pub struct TensorRenderer {
    /// Device (its autodiff twin is used).
    pub device: Device,
    /// Camera.
    pub cam: Camera,
}

impl Gradients for TensorRenderer {
    fn grads(&self, cloud: &SurfelCloud, bg: [f32; 3], weights: &[f32], opts: &SurfelOptions) -> Named {
        let ad = self.device.clone().autodiff();
        let s0 = cloud.to_surfels(&ad);
        let s = Surfels {
            means: s0.means.require_grad(),
            quats: s0.quats.require_grad(),
            log_scales: s0.log_scales.require_grad(),
            logit_opacities: s0.logit_opacities.require_grad(),
            sh: s0.sh.require_grad(),
            jacobians: s0.jacobians.map(Tensor::require_grad),
        };
        let bgt = Tensor::<1>::from_floats(bg, &ad).require_grad();
        let out = render_surfels(&s, &self.cam, bgt.clone(), opts, None);
        let [h, w] = [self.cam.height as usize, self.cam.width as usize];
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
        let wt = Tensor::<3>::from_data(TensorData::new(weights.to_vec(), [h, w, SURFEL_CHANNELS]), &ad);
        let grads = (image * wt).sum().backward();
        let jac = s.jacobians.as_ref().map(|j| floats(j.grad(&grads).unwrap())).unwrap_or_default();
        named(
            floats(s.means.grad(&grads).unwrap()),
            floats(s.quats.grad(&grads).unwrap()),
            floats(s.log_scales.grad(&grads).unwrap()),
            floats(s.logit_opacities.grad(&grads).unwrap()),
            floats(s.sh.grad(&grads).unwrap()),
            jac,
            floats(bgt.grad(&grads).unwrap()),
        )
    }
}

/// A 32×32 scene: tilted disks of SH degree 3 overlapping, one nearly edge-on (its centre line is drawn by the
/// low-pass fallback), and a stack of nearly opaque disks in front that stops compositing early. With
/// `jacobians`, every disk is also deformed by a non-symmetric J near the identity.
pub fn fd_scene(jacobians: bool) -> (SurfelCloud, Camera) {
    let cam = Camera::look_at(Vec3::new(0.05, -0.02, -2.0), Vec3::ZERO, Vec3::new(0.0, -1.0, 0.0), 32, 32, 40.0, 42.0);
    let mut c = SurfelCloud { sh_degree: 3, ..Default::default() };
    let specs: [Spec; 6] = [
        ([0.0, 0.0, 0.0], [0.9, 0.1, -0.3, 0.2], [-1.6, -1.9], 2.0),
        ([0.25, 0.1, 0.2], [0.5, 0.6, 0.1, -0.4], [-1.5, -2.0], 0.3),
        ([-0.2, -0.25, -0.1], [0.737, 0.676, 0.02, 0.0], [-1.6, -1.6], 1.2),
        ([0.05, 0.0, -0.4], [1.0, 0.0, 0.0, 0.1], [-1.5, -1.6], -1.0),
        ([0.02, 0.03, -0.5], [1.0, 0.2, 0.0, 0.0], [-1.6, -1.5], 4.2),
        ([0.0, 0.05, -0.6], [1.0, 0.0, 0.3, 0.0], [-1.7, -1.6], 4.1),
    ];
    for (i, (m, q, s, o)) in specs.iter().enumerate() {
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
    if jacobians {
        let j = (0..c.len() * 9).map(|i| (if i % 9 % 4 == 0 { 1.0 } else { 0.0 }) + 0.15 * ((i as f32) * 1.7).sin());
        c.jacobians = Some(j.collect());
    }
    (c, cam)
}

/// Options for the finite-difference checks: the smooth cut-off band makes the image differentiable.
pub fn fd_options() -> SurfelOptions {
    SurfelOptions { smooth_cutoff: 3e-3, ..SurfelOptions::default() }
}

fn param_mut<'a>(c: &'a mut SurfelCloud, bg: &'a mut [f32; 3], name: &str) -> &'a mut [f32] {
    match name {
        "means" => &mut c.means,
        "quats" => &mut c.quats,
        "log_scales" => &mut c.log_scales,
        "opacities" => &mut c.opacities,
        "sh" => &mut c.sh,
        "jacobians" => c.jacobians.as_deref_mut().unwrap_or(&mut []),
        _ => bg,
    }
}

const PARAMS: [&str; 7] = ["means", "quats", "log_scales", "opacities", "sh", "jacobians", "background"];

/// Per pixel and surfel, what the surfel does there: 0 nothing (culled or cut off), 1 a ray hit, 2 the low-pass
/// fallback, 3 nothing because its tile list lacks it although it would pass the cut-off, 4 a hit inside the
/// smooth cut-off band; and the last and median contributors. Where these change under a perturbation, the depth
/// channels or the whole pixel jump (1, 2, 3, stops, median) or the image is only C¹ (the band's edges, which
/// biases four-point differences), so the pixel is a seam.
fn pixel_states(cloud: &SurfelCloud, cam: &Camera, opts: &SurfelOptions) -> (Vec<Vec<u8>>, HostSurfelStates) {
    let setup = SurfelSetup::new(*cam, *opts, cloud.sh_coeffs(), cloud.jacobians.is_some());
    let projected = cpu::project_surfels(&cloud.host([0.0; 3]), &setup);
    let local: Vec<Option<LocalSurfel>> =
        projected.iter().map(|p| p.as_ref().map(|p| LocalSurfel::from_projected(p, opts.smooth_cutoff))).collect();
    let f = host_forward(cloud, cam, [0.0; 3], opts);
    let (w, h) = (cam.width as usize, cam.height as usize);
    let (gw, _) = setup.tile_grid();
    let states = (0..w * h)
        .map(|pix| {
            let (x, y) = (pix % w, pix / w);
            let tile = (y / 16) * gw as usize + x / 16;
            let listed = &f.isect_ids[f.tile_offsets[tile] as usize..f.tile_offsets[tile + 1] as usize];
            let p = Vec2::new(x as f32 + 0.5, y as f32 + 0.5);
            local
                .iter()
                .enumerate()
                .map(|(k, s)| {
                    match s.as_ref().and_then(|s| surfel_hit(s, p, opts.near, opts.max_alpha, opts.smooth_cutoff)) {
                        None => 0,
                        Some(_) if !listed.contains(&(k as u32)) => 3,
                        Some(hit) if s.unwrap().opacity * hit.gauss < ALPHA_THRESHOLD + opts.smooth_cutoff => 4,
                        Some(hit) if hit.ray => 1,
                        Some(_) => 2,
                    }
                })
                .collect()
        })
        .collect();
    (states, HostSurfelStates { last: f.last, median: f.median })
}

/// The discrete per-pixel outcomes of a forward.
struct HostSurfelStates {
    last: Vec<u32>,
    median: Vec<u32>,
}

/// Whether some surfel's state at a pixel changes.
fn branch_changed(a: &[u8], b: &[u8]) -> bool {
    a != b
}

/// Four-point central differences of every parameter (the CPU forward, losses summed in f64) against a backend's
/// analytic gradients; seam pixels (see `pixel_states`) get zero weight in both.
pub fn finite_difference_check(backend: &dyn Gradients, label: &str, jacobians: bool, opts: &SurfelOptions) {
    let (cloud, cam) = fd_scene(jacobians);
    let bg = [0.3f32, 0.6, 0.9];
    let eps = 2e-3f32;
    let base = host_forward(&cloud, &cam, bg, opts);
    let (base_states, base_discrete) = pixel_states(&cloud, &cam, opts);
    let n_pix = base.last.len();
    let mut seam = vec![false; n_pix];
    let mut samples = Vec::new();
    let steps = [2.0 * eps, eps, -eps, -2.0 * eps];
    for name in PARAMS {
        let len = param_mut(&mut cloud.clone(), &mut bg.clone(), name).len();
        for i in 0..len {
            let mut images = Vec::new();
            for d in steps {
                let mut c = cloud.clone();
                let mut b = bg;
                param_mut(&mut c, &mut b, name)[i] += d;
                let f = host_forward(&c, &cam, b, opts);
                let (states, discrete) = pixel_states(&c, &cam, opts);
                for p in 0..n_pix {
                    seam[p] |= discrete.last[p] != base_discrete.last[p]
                        || discrete.median[p] != base_discrete.median[p]
                        || branch_changed(&states[p], &base_states[p]);
                }
                images.push(f.image);
            }
            samples.push((name, i, images));
        }
    }
    let mut w = weights(base.image.len());
    for (p, s) in seam.iter().enumerate() {
        if *s {
            w[p * SURFEL_CHANNELS..(p + 1) * SURFEL_CHANNELS].iter_mut().for_each(|v| *v = 0.0);
        }
    }
    let analytic = backend.grads(&cloud, bg, &w, opts);
    // abs_tol covers the f32 rounding of the image; rel_tol is the usual 1 %, of the total and (a tenth of it) of
    // the per-pixel terms it sums, which cancel in some totals (the differences' truncation error is relative to
    // the terms, not to their sum).
    let (abs_tol, rel_tol) = (2e-3f64, 1e-2f64);
    let mut worst = (f64::NEG_INFINITY, String::new());
    for (name, i, imgs) in &samples {
        let terms: Vec<f64> = (0..n_pix)
            .map(|p| {
                let r = p * SURFEL_CHANNELS..(p + 1) * SURFEL_CHANNELS;
                let l: Vec<f64> = imgs
                    .iter()
                    .map(|img| img[r.clone()].iter().zip(&w[r.clone()]).map(|(a, b)| *a as f64 * *b as f64).sum())
                    .collect();
                (8.0 * (l[1] - l[2]) - (l[0] - l[3])) / (12.0 * eps as f64)
            })
            .collect();
        let num: f64 = terms.iter().sum();
        let spread: f64 = terms.iter().map(|t| t.abs()).sum();
        let an = analytic.iter().find(|(n, _)| n == name).unwrap().1[*i] as f64;
        let excess = (num - an).abs() - (abs_tol + rel_tol * num.abs().max(an.abs()) + 0.1 * rel_tol * spread);
        if excess > worst.0 {
            worst = (excess, format!("{name}[{i}]: numeric {num:.6} analytic {an:.6} (terms Σ|·| {spread:.3})"));
        }
    }
    let seams = seam.iter().filter(|s| **s).count();
    let covered = base.image.chunks(SURFEL_CHANNELS).filter(|p| p[3] > 0.1).count();
    eprintln!(
        "{label}: {} gradients, {seams} seam pixels of {n_pix} ({covered} covered), worst {}",
        samples.len(),
        worst.1
    );
    assert!(covered > n_pix / 3, "the scene should cover the image");
    // Seams are the stopping and median boundaries, branch switches and the rims where a disk fades through the
    // cut-off band: about an eighth of this small image.
    assert!(seams < n_pix / 5, "too many seam pixels: {seams}");
    assert!(worst.0 <= 0.0, "{label}: gradient mismatch at {}", worst.1);
}

#[test]
fn finite_differences_cpu_host() {
    let (_, cam) = fd_scene(false);
    finite_difference_check(&HostRenderer { cam }, "cpu host", false, &fd_options());
}

#[test]
fn finite_differences_cpu_host_jacobians_gsplat_distortion() {
    let (_, cam) = fd_scene(true);
    let opts = SurfelOptions { distortion: DistortionForm::Gsplat, ..fd_options() };
    finite_difference_check(&HostRenderer { cam }, "cpu host, J, gsplat distortion", true, &opts);
}

#[test]
fn finite_differences_cpu_host_gsplat_distortion() {
    let (_, cam) = fd_scene(false);
    let opts = SurfelOptions { distortion: DistortionForm::Gsplat, ..fd_options() };
    finite_difference_check(&HostRenderer { cam }, "cpu host, gsplat distortion", false, &opts);
}

#[test]
fn finite_differences_cpu_autodiff_jacobians() {
    let (_, cam) = fd_scene(true);
    finite_difference_check(&TensorRenderer { device: Device::flex(), cam }, "cpu autodiff, J", true, &fd_options());
}

#[test]
fn finite_differences_ndarray_autodiff() {
    let (_, cam) = fd_scene(false);
    finite_difference_check(&TensorRenderer { device: ndarray(), cam }, "ndarray autodiff", false, &fd_options());
}

#[test]
fn finite_differences_wgpu() {
    let Some(device) = wgpu() else { return };
    let (_, cam) = fd_scene(true);
    finite_difference_check(&TensorRenderer { device: device.clone(), cam }, "wgpu, J", true, &fd_options());
    let gsplat = SurfelOptions { distortion: DistortionForm::Gsplat, ..fd_options() };
    finite_difference_check(&TensorRenderer { device, cam }, "wgpu, gsplat distortion", false, &gsplat);
}

#[test]
fn fd_scene_exercises_early_termination_and_the_low_pass_fallback() {
    let (cloud, cam) = fd_scene(true);
    let opts = fd_options();
    let f = host_forward(&cloud, &cam, [0.0; 3], &opts);
    let (states, _) = pixel_states(&cloud, &cam, &opts);
    let setup = SurfelSetup::new(cam, opts, cloud.sh_coeffs(), true);
    let (gw, _) = setup.tile_grid();
    let stopped = (0..32 * 32).any(|p| {
        let tile = (p / 32 / 16) * gw as usize + (p % 32) / 16;
        f.final_t[p] < 1e-3 && f.last[p] < f.tile_offsets[tile + 1]
    });
    assert!(stopped, "no pixel terminated early");
    let low_pass = states.iter().filter(|s| s.contains(&2)).count();
    eprintln!("{low_pass} pixels use the low-pass fallback for some surfel");
    assert!(low_pass >= 3, "the low-pass fallback is not exercised");
}

/// The probe's gradient is ‖∂L/∂δ‖ in NDC units for a screen translation δ of the footprint. Shifting the principal
/// point by δ translates H_u by δ_x·H_w, H_v by δ_y·H_w and the centre by δ and changes nothing else, so central
/// differences of the loss in cx and cy give it without any of the renderer's backward code.
#[test]
fn grad_probe_is_the_ndc_translation_gradient_by_finite_differences() {
    let (scene, cam) = fd_scene(true);
    let opts = fd_options();
    let ad = Device::flex().autodiff();
    let bg = [0.2f32, 0.4, 0.1];
    for i in 0..3 {
        let cloud = SurfelCloud {
            means: scene.means[3 * i..3 * i + 3].to_vec(),
            quats: scene.quats[4 * i..4 * i + 4].to_vec(),
            log_scales: scene.log_scales[2 * i..2 * i + 2].to_vec(),
            opacities: vec![-1.2],
            sh: scene.sh[48 * i..48 * (i + 1)].to_vec(),
            sh_degree: 3,
            jacobians: scene.jacobians.as_ref().map(|j| j[9 * i..9 * i + 9].to_vec()),
        };
        let w = weights((cam.width * cam.height * 3) as usize);
        let s = cloud.to_surfels(&ad);
        let probe = Tensor::<1>::zeros([1], &ad).require_grad();
        let out = render_surfels(&s, &cam, Tensor::from_floats(bg, &ad), &opts, Some(probe.clone()));
        let r = Tensor::<3>::from_data(TensorData::new(w.clone(), [cam.height as usize, cam.width as usize, 3]), &ad);
        let grads = (out.rgb * r).sum().backward();
        let analytic = probe.grad(&grads).unwrap().into_scalar::<f32>() as f64;
        let rgb_loss = |c: Camera| -> f64 {
            let img = host_forward(&cloud, &c, bg, &opts).image;
            img.chunks_exact(SURFEL_CHANNELS)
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
        eprintln!("surfel {i}: probe {analytic:.6}, finite differences {numeric:.6}");
        assert!(numeric > 1e-3, "the surfel must be visible");
        assert!((analytic - numeric).abs() <= 2e-2 * numeric, "surfel {i}: {analytic} vs {numeric}");
    }
}
