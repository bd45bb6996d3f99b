//! Renders checked against values computed here independently, in f64, from the geometry: the ray through each
//! pixel centre intersected with each disk's plane.

use avatarback::splat::surfel::{
    render_surfels, DistortionForm, SurfelOptions, SurfelRadiusRule, Surfels, SURFEL_CHANNELS,
};
use avatarback::splat::Camera;
use burn::prelude::*;
use glam::{DMat3, DQuat, DVec3, Quat, Vec3};

use super::fd::Gradients;
use super::{cloud_of, floats, origin_camera, px, render_on, Spec};

const THRESHOLD: f64 = 1.0 / 255.0;

/// Where the ray through pixel centre (x + ½, y + ½) hits the plane μ + u·L0 + v·L1: (u, v, camera depth), or
/// `None` when it hits behind the camera.
fn ray_hit(cam: &Camera, pix: usize, mean: DVec3, l0: DVec3, l1: DVec3) -> Option<(f64, f64, f64)> {
    let (w, _) = (cam.width as usize, cam.height);
    let (x, y) = ((pix % w) as f64 + 0.5, (pix / w) as f64 + 0.5);
    let ray_cam = DVec3::new((x - cam.cx as f64) / cam.fx as f64, (y - cam.cy as f64) / cam.fy as f64, 1.0);
    let rot = cam.rotation().as_dmat3();
    let dir = rot.transpose() * ray_cam;
    let centre = cam.center().as_dvec3();
    let sol = DMat3::from_cols(l0, l1, -dir).inverse() * (centre - mean);
    (sol.z > 0.0).then_some((sol.x, sol.y, sol.z * ray_cam.z))
}

/// A disk's alpha at disk coordinates (u, v): min(0.99, o·exp(−(u² + v²)/2)), 0 below 1/255.
fn disk_alpha(o: f64, u: f64, v: f64) -> f64 {
    let a = (o * (-(u * u + v * v) / 2.0).exp()).min(0.99);
    if a >= THRESHOLD {
        a
    } else {
        0.0
    }
}

fn sigmoid(x: f32) -> f64 {
    1.0 / (1.0 + (-x as f64).exp())
}

/// Rotation matrix of a stored quaternion (w, x, y, z), by glam.
fn rotation(q: [f32; 4]) -> DMat3 {
    DMat3::from_quat(DQuat::from_xyzw(q[1] as f64, q[2] as f64, q[3] as f64, q[0] as f64).normalize())
}

#[test]
fn a_disk_facing_the_camera_renders_the_analytic_footprint() {
    facing_disk_on(&Device::flex());
    if let Some(gpu) = super::wgpu() {
        facing_disk_on(&gpu);
    }
}

fn facing_disk_on(device: &Device) {
    let cam = origin_camera(64, 48, 50.0);
    let spec: Spec = ([0.05, -0.03, 2.0], [1.0, 0.0, 0.0, 0.0], [0.2f32.ln(), 0.12f32.ln()], 2.0);
    let (color, bg) = ([0.8, 0.3, 0.1], [0.1f32, 0.2, 0.3]);
    let cloud = cloud_of(&[spec], &[color]);
    let (img, radii) = render_on(device, &cloud, &cam, bg, &SurfelOptions::default());
    // 1σ extents 50·0.2/2 = 5 and 3 pixels: SurFhead's radius is 3·ceil(5).
    assert_eq!(radii, vec![15.0]);
    let o = sigmoid(spec.3);
    let mut covered = 0;
    for pix in 0..(64 * 48) {
        let (x, y) = ((pix % 64) as f64 + 0.5, (pix / 64) as f64 + 0.5);
        let (u, v) = (((x - 32.0) / 50.0 * 2.0 - 0.05) / 0.2, ((y - 24.0) / 50.0 * 2.0 + 0.03) / 0.12);
        let a = disk_alpha(o, u, v);
        if (o * (-(u * u + v * v) / 2.0).exp() - THRESHOLD).abs() < 1e-4 {
            continue;
        }
        covered += (a > 0.0) as usize;
        let expect = [
            a * color[0] as f64 + (1.0 - a) * bg[0] as f64,
            a * color[1] as f64 + (1.0 - a) * bg[1] as f64,
            a * color[2] as f64 + (1.0 - a) * bg[2] as f64,
            a,
            2.0 * a,
            0.0,
            0.0,
            -a,
            if a > 0.0 { 2.0 } else { 0.0 },
            0.0,
        ];
        for (c, e) in expect.iter().enumerate() {
            let got = px(&img, pix, c) as f64;
            assert!((got - e).abs() <= 2e-5 + 1e-4 * e.abs(), "pixel {pix} channel {c}: {got} vs {e}");
        }
    }
    assert!(covered > 300, "{covered} pixels covered");
}

#[test]
fn a_tilted_disk_deformed_by_a_jacobian_renders_its_ray_plane_intersection() {
    let cam = Camera::look_at(Vec3::new(0.3, -0.2, -2.5), Vec3::ZERO, Vec3::new(0.0, -1.0, 0.0), 64, 48, 60.0, 60.0);
    let spec: Spec = ([0.05, 0.02, 0.1], [0.8, 0.3, -0.4, 0.2], [0.25f32.ln(), 0.15f32.ln()], 3.0);
    let jac = [1.2f32, 0.3, -0.1, 0.05, 0.8, 0.2, -0.2, 0.1, 1.1];
    let mut cloud = cloud_of(&[spec], &[[0.6, 0.6, 0.6]]);
    cloud.jacobians = Some(jac.to_vec());
    let (img, _) = render_on(&Device::flex(), &cloud, &cam, [0.0; 3], &SurfelOptions::default());

    let j = DMat3::from_cols_array(&jac.map(|v| v as f64)).transpose();
    let r = rotation(spec.1);
    let (s0, s1) = ((spec.2[0] as f64).exp(), (spec.2[1] as f64).exp());
    let mean = DVec3::new(spec.0[0] as f64, spec.0[1] as f64, spec.0[2] as f64);
    let (l0, l1) = (j * r.x_axis * s0, j * r.y_axis * s1);
    // Normal by the inverse transpose of J, in camera space, turned towards the camera.
    let w = cam.rotation().as_dmat3();
    let mut normal = (w * (j.inverse().transpose() * r.z_axis)).normalize();
    let mean_cam = w * mean + cam.translation().as_dvec3();
    if normal.dot(mean_cam) > 0.0 {
        normal = -normal;
    }
    let o = sigmoid(spec.3);
    let mut checked = 0;
    for pix in 0..(64 * 48) {
        let Some((u, v, z)) = ray_hit(&cam, pix, mean, l0, l1) else { continue };
        let raw = o * (-(u * u + v * v) / 2.0).exp();
        if (raw - THRESHOLD).abs() < 1e-4 {
            continue;
        }
        let a = disk_alpha(o, u, v);
        let got = px(&img, pix, 3) as f64;
        assert!((got - a).abs() <= 1e-4, "pixel {pix}: alpha {got} vs {a}");
        if a > 0.02 {
            checked += 1;
            let depth = px(&img, pix, 4) as f64 / got;
            assert!((depth - z).abs() <= 1e-4 * z, "pixel {pix}: depth {depth} vs {z}");
            for c in 0..3 {
                let n = px(&img, pix, 5 + c) as f64 / got;
                assert!((n - normal[c]).abs() <= 1e-4, "pixel {pix}: normal {c} {n} vs {}", normal[c]);
            }
        }
    }
    assert!(checked > 150, "{checked} pixels checked");
}

#[test]
fn an_edge_on_disk_renders_the_low_pass_footprint_with_finite_gradients() {
    edge_on_disk_on(&Device::flex());
    if let Some(gpu) = super::wgpu() {
        edge_on_disk_on(&gpu);
    }
}

fn edge_on_disk_on(device: &Device) {
    let cam = origin_camera(40, 30, 40.0);
    // The rotation (0.5, 0.5, 0.5, 0.5) maps the disk axes to y and z: the disk's plane x = 0 holds the camera
    // centre, so every ray meets it at the camera and only the low-pass fallback draws it.
    let spec: Spec = ([0.0, 0.0, 2.0], [0.5, 0.5, 0.5, 0.5], [0.3f32.ln(), 0.3f32.ln()], 1.0);
    let cloud = cloud_of(&[spec], &[[1.0, 1.0, 1.0]]);
    let (img, radii) = render_on(device, &cloud, &cam, [0.0; 3], &SurfelOptions::default());
    assert!(radii[0] > 0.0);
    let o = sigmoid(spec.3);
    let mut covered = 0;
    for pix in 0..(40 * 30) {
        let (dx, dy) = ((pix % 40) as f64 + 0.5 - 20.0, (pix / 40) as f64 + 0.5 - 15.0);
        let raw = o * (-(dx * dx + dy * dy)).exp();
        let a = if raw >= THRESHOLD { raw.min(0.99) } else { 0.0 };
        covered += (a > 0.0) as usize;
        let expect = [a, a, a, a, 2.0 * a, a, 0.0, 0.0];
        for (c, e) in expect.iter().enumerate() {
            let got = px(&img, pix, c) as f64;
            assert!((got - e).abs() <= 1e-5, "pixel {pix} channel {c}: {got} vs {e}");
        }
    }
    assert_eq!(covered, 16, "the low-pass footprint covers the 4×4 pixels within 2.3 px of the centre");
    let g = super::fd::HostRenderer { cam }.grads(
        &cloud,
        [0.0; 3],
        &super::weights(40 * 30 * SURFEL_CHANNELS),
        &SurfelOptions::default(),
    );
    for (name, v) in &g {
        assert!(v.iter().all(|x| x.is_finite()), "{name} gradient not finite");
    }
    assert!(g[0].1.iter().any(|v| *v != 0.0), "the mean receives no gradient");
}

/// Two disks facing the camera at depths 1.5 and 3: per pixel w₁ = α₁, w₂ = α₂(1 − α₁); the mapped distortion
/// is w₁w₂(m(3) − m(1.5))², gsplat's 2w₁w₂(3 − 1.5); the median depth is the near disk's unless α₁ < 0.5.
#[test]
fn two_layers_give_the_analytic_distortion_median_and_expected_depth() {
    let cam = origin_camera(48, 40, 50.0);
    let specs: [Spec; 2] = [
        ([0.0, 0.0, 1.5], [1.0, 0.0, 0.0, 0.0], [0.12f32.ln(), 0.12f32.ln()], 0.8f32.ln() - 0.2f32.ln()),
        ([0.02, 0.0, 3.0], [1.0, 0.0, 0.0, 0.0], [0.25f32.ln(), 0.25f32.ln()], 2.0),
    ];
    let cloud = cloud_of(&specs, &[[0.5, 0.5, 0.5]]);
    let mapped = |z: f64| 100.0 / 99.8 * (1.0 - 0.2 / z);
    let mut seen_median = [0usize; 2];
    for form in [DistortionForm::MappedDepth, DistortionForm::Gsplat] {
        // gsplat's radius (3.33σ) keeps every pixel above the cut-off inside the tile rectangle; SurFhead's 3σ
        // would clip the faint rims, which this closed form does not model.
        let opts = SurfelOptions { distortion: form, radius_rule: SurfelRadiusRule::Gsplat, ..Default::default() };
        let (img, _) = render_on(&Device::flex(), &cloud, &cam, [0.0; 3], &opts);
        for pix in 0..(48 * 40) {
            let (x, y) = ((pix % 48) as f64 + 0.5, (pix / 48) as f64 + 0.5);
            let ray = |z: f64, m: [f32; 3], s: f64| {
                ((x - 24.0) / 50.0 * z - m[0] as f64, (y - 20.0) / 50.0 * z - m[1] as f64, s)
            };
            let alpha = |(u, v, s): (f64, f64, f64), o: f64| {
                let raw = o * (-(u * u + v * v) / (2.0 * s * s)).exp();
                if (raw - THRESHOLD).abs() < 1e-4 {
                    None
                } else {
                    Some(disk_alpha(o, u / s, v / s))
                }
            };
            let (Some(a1), Some(a2)) =
                (alpha(ray(1.5, specs[0].0, 0.12), 0.8), alpha(ray(3.0, specs[1].0, 0.25), sigmoid(specs[1].3)))
            else {
                continue;
            };
            let (w1, w2) = (a1, a2 * (1.0 - a1));
            let d = match form {
                DistortionForm::MappedDepth => w1 * w2 * (mapped(3.0) - mapped(1.5)).powi(2),
                DistortionForm::Gsplat => 2.0 * w1 * w2 * 1.5,
            };
            let got = px(&img, pix, 9) as f64;
            assert!((got - d).abs() <= 1e-6 + 1e-3 * d, "{form:?} pixel {pix}: distortion {got} vs {d}");
            if w1 + w2 > 0.05 {
                let depth = px(&img, pix, 4) as f64 / px(&img, pix, 3) as f64;
                let expect = (1.5 * w1 + 3.0 * w2) / (w1 + w2);
                assert!((depth - expect).abs() <= 1e-4 * expect, "pixel {pix}: expected depth {depth} vs {expect}");
            }
            if (a1 - 0.5).abs() > 1e-4 && a1 + a2 > 0.0 {
                let median = if a2 > 0.0 && a1 < 0.5 { 3.0 } else { 1.5 };
                let got = px(&img, pix, 8) as f64;
                assert!((got - median).abs() <= 1e-5, "pixel {pix}: median {got} vs {median}");
                seen_median[(median > 2.0) as usize] += 1;
            }
        }
    }
    assert!(seen_median[0] > 20 && seen_median[1] > 20, "both median cases occur: {seen_median:?}");
}

/// 81 overlapping, differently rotated disks in one tilted plane: wherever they cover a pixel fully, its expected
/// and median depth are the plane's depth on the pixel's ray, its normal is the plane's normal (camera space and
/// world space), and the distortion is zero, since every hit lies on the same point of the ray.
#[test]
fn a_plane_of_surfels_renders_the_plane_depth_and_normal() {
    plane_on(&Device::flex());
    if let Some(gpu) = super::wgpu() {
        plane_on(&gpu);
    }
}

fn plane_on(device: &Device) {
    let cam = Camera::look_at(Vec3::new(0.4, -0.3, -2.2), Vec3::ZERO, Vec3::new(0.0, -1.0, 0.0), 64, 48, 110.0, 110.0);
    let normal = Vec3::new(0.3, -0.2, -1.0).normalize();
    let origin = Vec3::new(0.0, 0.0, 0.2);
    let base = Quat::from_rotation_arc(Vec3::Z, normal);
    let (t1, t2) = (base * Vec3::X, base * Vec3::Y);
    let mut specs = Vec::new();
    for i in 0..9 {
        for j in 0..9 {
            let p = origin + (i as f32 - 4.0) * 0.09 * t1 + (j as f32 - 4.0) * 0.09 * t2;
            let q = base * Quat::from_rotation_z(0.37 * (i * 9 + j) as f32);
            specs.push((p.to_array(), [q.w, q.x, q.y, q.z], [0.07f32.ln(), 0.055f32.ln()], 4.0));
        }
    }
    let cloud = cloud_of(&specs, &[[0.7, 0.5, 0.3]]);
    let s: Surfels = cloud.to_surfels(device);
    let out = render_surfels(&s, &cam, Tensor::zeros([3], device), &SurfelOptions::default(), None);
    let world_normals = floats(out.normals_world(&cam));
    let (img, _) = render_on(device, &cloud, &cam, [0.0; 3], &SurfelOptions::default());

    let w = cam.rotation().as_dmat3();
    let n_world = normal.as_dvec3();
    let mut n_cam = w * n_world;
    let facing = if n_cam.dot(w * origin.as_dvec3() + cam.translation().as_dvec3()) > 0.0 { -1.0 } else { 1.0 };
    n_cam *= facing;
    let (l0, l1) = (t1.as_dvec3(), t2.as_dvec3());
    let mut interior = 0;
    for pix in 0..(64 * 48) {
        let alpha = px(&img, pix, 3) as f64;
        if alpha < 0.99 {
            continue;
        }
        interior += 1;
        let (_, _, z) = ray_hit(&cam, pix, origin.as_dvec3(), l0, l1).expect("the plane is in front");
        let depth = px(&img, pix, 4) as f64 / alpha;
        let median = px(&img, pix, 8) as f64;
        assert!((depth - z).abs() <= 2e-4 * z, "pixel {pix}: expected depth {depth} vs plane {z}");
        assert!((median - z).abs() <= 2e-4 * z, "pixel {pix}: median depth {median} vs plane {z}");
        let n = DVec3::new(px(&img, pix, 5) as f64, px(&img, pix, 6) as f64, px(&img, pix, 7) as f64);
        assert!(n.normalize().dot(n_cam) > 1.0 - 1e-6, "pixel {pix}: normal {n} vs {n_cam}");
        let nw = DVec3::new(
            world_normals[3 * pix] as f64,
            world_normals[3 * pix + 1] as f64,
            world_normals[3 * pix + 2] as f64,
        );
        assert!(nw.normalize().dot(n_world * facing) > 1.0 - 1e-6, "pixel {pix}: world normal {nw}");
        // Zero up to the f32 cancellation of m²A + M₂ − 2mM₁ (terms near 0.8).
        assert!(px(&img, pix, 9).abs() < 1e-6, "pixel {pix}: distortion {}", px(&img, pix, 9));
    }
    assert!(interior > 300, "{interior} interior pixels");
}

/// SurFhead's L = J·R·S: a disk stretched by J = diag(2, 1, 1) along its first axis renders exactly like the
/// undeformed disk with twice that scale.
#[test]
fn a_stretching_jacobian_equals_the_stretched_scale() {
    let cam = origin_camera(48, 40, 50.0);
    let spec: Spec = ([0.02, 0.01, 2.0], [1.0, 0.0, 0.0, 0.0], [0.08f32.ln(), 0.1f32.ln()], 1.5);
    let mut stretched = cloud_of(&[spec], &[[0.3, 0.6, 0.9]]);
    stretched.jacobians = Some(vec![2.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]);
    let wide = cloud_of(&[(spec.0, spec.1, [0.16f32.ln(), 0.1f32.ln()], spec.3)], &[[0.3, 0.6, 0.9]]);
    let (a, _) = render_on(&Device::flex(), &stretched, &cam, [0.2; 3], &SurfelOptions::default());
    let (b, _) = render_on(&Device::flex(), &wide, &cam, [0.2; 3], &SurfelOptions::default());
    let (worst, max_err) = super::compare(&a, &b, 1e-6, 1e-5);
    assert!(worst <= 0.0, "max abs error {max_err}");
    assert!(a.chunks(SURFEL_CHANNELS).filter(|p| p[3] > 0.1).count() > 100);
}
