//! Surfel PLYs in the 2DGS layout, exact Jacobian baking and `avatarback render` of a surfel PLY: bit-exact round
//! trips with the property list 2DGS's `save_ply` writes, renders with J equal to renders of the baked cloud, the
//! baked rotation proper and unit, the flat-Gaussian export close to the surfel render for camera-facing disks, and
//! the binary's output equal to the library render, with one-line exit-2 errors for a defective file.

#[path = "surfel_ply/scene.rs"]
mod scene;

use std::path::Path;
use std::process::Command;

use avatarback::splat::ply::{ply_scale_count, read_ply, write_ply};
use avatarback::splat::surfel::{read_surfel_ply, write_surfel_ply, SurfelCloud, SurfelOptions};
use avatarback::splat::{self, RenderOptions};
use burn::prelude::*;
use rand::Rng;
use scene::{channel_diffs, host_image, quat_matrix, random_cloud, rng, test_camera, Channel};

const BIN: &str = env!("CARGO_BIN_EXE_avatarback");

/// The vertex properties of a 2DGS `save_ply` file, spelled out from its `construct_list_of_attributes`.
fn two_dgs_properties(degree: u32, binding: bool) -> Vec<String> {
    let rest = 3 * ((degree + 1) * (degree + 1) - 1);
    let mut names: Vec<String> = ["x", "y", "z", "nx", "ny", "nz"].map(String::from).into();
    names.extend((0..3).map(|i| format!("f_dc_{i}")));
    names.extend((0..rest).map(|i| format!("f_rest_{i}")));
    names.push("opacity".into());
    names.extend(["scale_0", "scale_1"].map(String::from));
    names.extend((0..4).map(|i| format!("rot_{i}")));
    if binding {
        names.push("binding_0".into());
    }
    names
}

/// The header lines of a PLY file, up to `end_header`.
fn header_lines(path: &Path) -> Vec<String> {
    let bytes = std::fs::read(path).unwrap();
    let end = bytes.windows(11).position(|w| w == b"end_header\n").expect("end_header");
    String::from_utf8(bytes[..end].to_vec()).unwrap().lines().map(String::from).collect()
}

/// Every f32 of the clouds compared by bit pattern.
fn assert_bits_equal(a: &SurfelCloud, b: &SurfelCloud) {
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&a.means), bits(&b.means));
    assert_eq!(bits(&a.quats), bits(&b.quats));
    assert_eq!(bits(&a.log_scales), bits(&b.log_scales));
    assert_eq!(bits(&a.opacities), bits(&b.opacities));
    assert_eq!(bits(&a.sh), bits(&b.sh));
    assert_eq!((a.sh_degree, &a.jacobians), (b.sh_degree, &b.jacobians));
}

#[test]
fn surfel_ply_round_trips_bit_exactly_in_the_2dgs_layout() {
    let dir = tempfile::tempdir().unwrap();
    let mut rng = rng(1);
    for (degree, with_binding) in [(0, false), (0, true), (3, false), (3, true)] {
        let cloud = random_cloud(&mut rng, 23, degree, false);
        let binding: Option<Vec<i32>> = with_binding.then(|| (0..23).map(|i| i * 7 + 1).collect());
        let path = dir.path().join(format!("s{degree}{with_binding}.ply"));
        write_surfel_ply(&path, &cloud, binding.as_deref()).unwrap();
        let (back, back_binding) = read_surfel_ply(&path).unwrap();
        assert_bits_equal(&back, &cloud);
        assert_eq!(back_binding, binding);

        let lines = header_lines(&path);
        assert_eq!(lines[..3], ["ply", "format binary_little_endian 1.0", "element vertex 23"]);
        let props: Vec<String> = lines[3..].iter().map(|l| l.strip_prefix("property float ").unwrap().into()).collect();
        assert_eq!(props, two_dgs_properties(degree, with_binding));
        assert_eq!(ply_scale_count(&path).unwrap(), 2);
        let e = read_ply(&path).unwrap_err().to_string();
        assert!(e.contains(&format!("s{degree}{with_binding}.ply")) && e.contains("2 scale_* properties"), "{e}");
    }
    // A cloud with Jacobians is written baked; the tensor round trip keeps them.
    let with_j = random_cloud(&mut rng, 9, 1, true);
    assert_bits_equal(&SurfelCloud::from_surfels(&with_j.to_surfels(&Device::flex())), &with_j);
    let path = dir.path().join("baked.ply");
    write_surfel_ply(&path, &with_j, None).unwrap();
    assert_bits_equal(&read_surfel_ply(&path).unwrap().0, &with_j.baked());
}

#[test]
fn baking_is_exact_under_random_jacobians() {
    let mut rng = rng(2);
    let cloud = random_cloud(&mut rng, 60, 3, true);
    let baked = cloud.baked();
    assert!(baked.jacobians.is_none());
    let cam = test_camera(96, 72);
    let opts = SurfelOptions::default();
    let with_j = host_image(&cloud, &cam, &opts);
    let folded = host_image(&baked, &cam, &opts);
    let coverage = with_j.iter().skip(3).step_by(10).filter(|a| **a > 0.2).count() as f32 / (96.0 * 72.0);
    assert!(coverage > 0.3, "scene too sparse: {coverage}");
    for ch in Channel::ALL {
        let (max, _) = channel_diffs(&with_j, &folded, ch);
        println!("baked vs J, {ch:?}: max |Δ| = {max:.2e}");
        // The renderer orients every normal towards the camera, so there is no sign to fix: equal as they are.
        assert!(max < 1e-4, "{ch:?} differs by {max}");
    }
    let without_j = host_image(&SurfelCloud { jacobians: None, ..cloud.clone() }, &cam, &opts);
    let (effect, _) = channel_diffs(&with_j, &without_j, Channel::Alpha);
    assert!(effect > 0.3, "the Jacobians barely change the image ({effect}): the test proves nothing");
}

#[test]
fn baked_rotations_are_proper_and_identity_jacobians_change_nothing() {
    let mut rng = rng(3);
    let mut cloud = random_cloud(&mut rng, 40, 2, false);
    cloud.jacobians = Some([1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0].repeat(40));
    let baked = cloud.baked();
    for i in 0..40 {
        let q: [f32; 4] = baked.quats[4 * i..4 * i + 4].try_into().unwrap();
        let norm = q.iter().map(|v| v * v).sum::<f32>().sqrt();
        assert!((norm - 1.0).abs() < 1e-6, "surfel {i}: |q| = {norm}");
        let (r, r0) = (quat_matrix(q), quat_matrix(cloud.quats[4 * i..4 * i + 4].try_into().unwrap()));
        assert!((r.determinant() - 1.0).abs() < 1e-5, "surfel {i}: not a proper rotation");
        assert!(r.z_axis.dot(r0.z_axis).abs() > 1.0 - 1e-6, "surfel {i}: the disk's plane moved");
        let mut old = [cloud.log_scales[2 * i], cloud.log_scales[2 * i + 1]];
        old.sort_by(|a, b| b.total_cmp(a));
        let new = &baked.log_scales[2 * i..2 * i + 2];
        assert!((new[0] - old[0]).abs() < 1e-5 && (new[1] - old[1]).abs() < 1e-5, "{new:?} vs {old:?}");
    }
    let cam = test_camera(64, 48);
    let opts = SurfelOptions::default();
    let plain = host_image(&SurfelCloud { jacobians: None, ..cloud.clone() }, &cam, &opts);
    let folded = host_image(&baked, &cam, &opts);
    for ch in Channel::ALL {
        let (max, _) = channel_diffs(&plain, &folded, ch);
        assert!(max < 1e-4, "{ch:?} differs by {max}");
    }
}

#[test]
fn degenerate_jacobians_bake_without_nan() {
    let mut rng = rng(4);
    let mut cloud = random_cloud(&mut rng, 4, 0, false);
    cloud.log_scales = vec![-2.0, -2.0, -2.0, -60.0, -2.0, -2.0, -2.0, -2.0];
    let rank_one = [1.0, 2.0, 0.5, 2.0, 4.0, 1.0, -1.0, -2.0, -0.5];
    let squash = [1.0, 0.0, 0.0, 0.0, 1e-12, 0.0, 0.0, 0.0, 1e-12];
    let mirror_uniform = [0.0, 2.0, 0.0, 2.0, 0.0, 0.0, 0.0, 0.0, 2.0];
    let non_finite = [f32::NAN, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
    cloud.jacobians = Some([rank_one, squash, mirror_uniform, non_finite].concat());
    let baked = cloud.baked();
    assert!(baked.quats.iter().chain(&baked.log_scales).all(|v| v.is_finite()), "{baked:?}");
    assert_eq!(baked.quats[0..4], [0.0; 4], "a rank-one J flattens the disk: culled");
    assert_eq!(baked.quats[12..16], [0.0; 4], "a non-finite J: culled");
    let q1 = &baked.quats[4..8];
    assert!((q1.iter().map(|v| v * v).sum::<f32>() - 1.0).abs() < 1e-6, "{q1:?}");
    // σ₁ ≈ e⁻⁶⁰·1e-12 underflows the 1e-30 floor of a baked scale.
    assert!((baked.log_scales[3] - 1e-30f32.ln()).abs() < 1e-3, "{:?}", baked.log_scales);
    // A uniform scaling by 2 with a reflection: equal singular values 2·e^-2, a proper rotation all the same.
    let s = &baked.log_scales[4..6];
    assert!(s.iter().all(|v| (v - (2f32.ln() - 2.0)).abs() < 1e-6), "{s:?}");
    assert!((quat_matrix(baked.quats[8..12].try_into().unwrap()).determinant() - 1.0).abs() < 1e-5);
}

/// Disks in planes z = const facing the camera at the origin (which looks down +z), rotated in-plane, each with
/// an in-plane J, 2.9 px or more across their smaller axis.
fn camera_facing_cloud() -> SurfelCloud {
    let mut rng = rng(5);
    let mut cloud = random_cloud(&mut rng, 30, 0, false);
    let mut jac = Vec::new();
    for i in 0..30 {
        let angle: f32 = rng.random_range(-3.0..3.0);
        cloud.quats[4 * i..4 * i + 4].copy_from_slice(&[(angle / 2.0).cos(), 0.0, 0.0, (angle / 2.0).sin()]);
        cloud.means[3 * i + 2] = rng.random_range(2.5..3.5);
        let mut m = [0.0f32; 9];
        m[0] = rng.random_range(0.8..1.3);
        m[1] = rng.random_range(-0.15..0.15);
        m[3] = rng.random_range(-0.15..0.15);
        m[4] = rng.random_range(0.8..1.3);
        m[8] = rng.random_range(0.5..2.0);
        jac.extend(m);
    }
    cloud.log_scales.iter_mut().for_each(|s| *s = rng.random_range(-2.2..-1.6));
    cloud.jacobians = Some(jac);
    cloud
}

/// The largest and the mean absolute rgb-and-alpha difference between a 3D render and a surfel render.
fn rgba_diffs(rgb: &[f32], alpha: &[f32], surfels: &[f32]) -> (f32, f32) {
    let (mut max, mut sum) = (0f32, 0f32);
    for (p, &a) in alpha.iter().enumerate() {
        for (c, v) in (0..3).map(|c| rgb[3 * p + c]).chain([a]).enumerate() {
            let d = (v - surfels[p * 10 + c]).abs();
            max = max.max(d);
            sum += d;
        }
    }
    (max, sum / (4 * alpha.len()) as f32)
}

#[test]
fn flat_gaussians_match_camera_facing_surfels() {
    let cloud = camera_facing_cloud();
    let cam = scene::origin_camera(160, 120, 140.0);
    let surfels = host_image(&cloud, &cam, &SurfelOptions { near: 0.01, ..SurfelOptions::default() });
    let flat = cloud.to_flat_gaussians(0.01);
    assert_eq!(flat.log_scales.len(), 90);
    let sigma_px = (0..30)
        .map(|i| {
            140.0 * flat.log_scales[3 * i..3 * i + 2].iter().copied().fold(f32::MAX, f32::min).exp()
                / flat.means[3 * i + 2]
        })
        .fold(f32::MAX, f32::min);
    assert!(sigma_px > 2.9, "smallest disk axis {sigma_px} px");
    println!("smallest disk axis σ = {sigma_px:.2} px");
    let device = Device::flex();
    for eps2d in [0.0, 0.3] {
        let bg = Tensor::<1>::from_floats(scene::BACKGROUND, &device);
        let options = RenderOptions { eps2d, ..RenderOptions::default() };
        let out = splat::render(&flat.to_gaussians(&device), &cam, bg, &options, None);
        let rgb: Vec<f32> = out.rgb.into_data().convert::<f32>().try_into_vec::<f32>().unwrap();
        let alpha: Vec<f32> = out.alpha.into_data().convert::<f32>().try_into_vec::<f32>().unwrap();
        let (max, mean) = rgba_diffs(&rgb, &alpha, &surfels);
        println!("flat Gaussians (eps2d {eps2d}) vs surfels, rgb and alpha: max |Δ| = {max:.3e}, mean {mean:.3e}");
        // A fronto-parallel disk projects by a similarity, so EWA is exact for it, and for disks over 0.71 px the
        // surfel's 2D low-pass never wins. Without dilation only the 3D renderer's 3σ tile rectangle differs from
        // the surfel's exact cut-off box: it drops alphas below o·e^-4.5 ≤ 0.011. The 3DGS default dilation
        // Σ₂ + 0.3 I changes the exponent r²/2σ² by at most a factor 0.3/σ², an alpha error ≤ e⁻¹·0.3/σ²_min
        // per layer; the bound allows about three layers.
        let tol = 0.015 + eps2d / (sigma_px * sigma_px);
        let mean_tol = if eps2d == 0.0 { 1e-4 } else { 2e-3 };
        assert!(max < tol && mean < mean_tol, "eps2d {eps2d}: max {max} (tolerance {tol}), mean {mean}");
    }
}

/// A path as a command-line argument.
fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Runs the binary; returns the exit code, stdout and stderr.
fn run_cli(args: &[&str]) -> (Option<i32>, String, String) {
    let out = Command::new(BIN).args(args).output().unwrap();
    let text = |b: &[u8]| String::from_utf8_lossy(b).into_owned();
    (out.status.code(), text(&out.stdout), text(&out.stderr))
}

/// The float images of a `--raw` file.
fn read_raw(path: &Path) -> (Vec<f32>, Vec<f32>) {
    let bytes = std::fs::read(path).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let get = |name: &str| bytemuck::pod_collect_to_vec::<u8, f32>(st.tensor(name).unwrap().data());
    (get("rgb"), get("alpha"))
}

#[test]
fn render_command_renders_surfel_plys_as_the_library_does() {
    let dir = tempfile::tempdir().unwrap();
    let cloud = random_cloud(&mut rng(6), 50, 3, true);
    let ply = dir.path().join("surfels.ply");
    write_surfel_ply(&ply, &cloud, None).unwrap();
    let cam = test_camera(80, 60);
    let cam_path = dir.path().join("cam.json");
    let frame = splat::camera::FrameCamera::from_camera(&cam);
    std::fs::write(&cam_path, serde_json::to_string(&frame).unwrap()).unwrap();
    let (png, raw) = (dir.path().join("out.png"), dir.path().join("out.safetensors"));
    let args = ["render", "--ply", s(&ply), "--camera", s(&cam_path), "--out", s(&png), "--raw", s(&raw)];
    let (code, stdout, stderr) = run_cli(&args);
    assert_eq!(code, Some(0), "{stderr}");
    assert!(stdout.contains("rendered 50 surfels"), "{stdout}");

    // The library render: the surfel defaults with the 3D renderer's near/far planes and max alpha 0.99.
    let (read_back, _) = read_surfel_ply(&ply).unwrap();
    let (lib_cam, _) = avatarback::cli::render::read_camera_file(&cam_path).unwrap();
    let opts = SurfelOptions { near: 0.01, far: 1e10, max_alpha: 0.99, ..SurfelOptions::default() };
    assert_eq!(avatarback::cli::render::surfel_render_options(0.99), opts);
    let device = Device::flex();
    let bg = Tensor::<1>::from_floats([0.0; 3], &device);
    let out = avatarback::splat::surfel::render_surfels(&read_back.to_surfels(&device), &lib_cam, bg, &opts, None);
    let rgb: Vec<f32> = out.rgb.into_data().convert::<f32>().try_into_vec::<f32>().unwrap();
    let alpha: Vec<f32> = out.alpha.into_data().convert::<f32>().try_into_vec::<f32>().unwrap();
    let (cli_rgb, cli_alpha) = read_raw(&raw);
    assert_eq!(
        cli_rgb.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
        rgb.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
    );
    assert_eq!(cli_alpha, alpha);
    assert!(alpha.iter().filter(|a| **a > 0.5).count() > 300, "nearly empty render");
    let lib_png = dir.path().join("lib.png");
    avatarback::files::write_float_png(&lib_png, &rgb, 80, 60).unwrap();
    assert_eq!(image::open(&png).unwrap().to_rgb8(), image::open(&lib_png).unwrap().to_rgb8());

    // A three-scale PLY still goes to the 3D renderer.
    let gaussians = dir.path().join("gaussians.ply");
    write_ply(&gaussians, &cloud.to_flat_gaussians(0.05)).unwrap();
    assert_eq!(ply_scale_count(&gaussians).unwrap(), 3);
    let (code, stdout, stderr) =
        run_cli(&["render", "--ply", s(&gaussians), "--camera", s(&cam_path), "--out", s(&png)]);
    assert_eq!(code, Some(0), "{stderr}");
    assert!(stdout.contains("rendered 50 Gaussians"), "{stdout}");
}

#[test]
fn truncated_surfel_ply_is_one_line_and_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    let ply = dir.path().join("whole.ply");
    write_surfel_ply(&ply, &random_cloud(&mut rng(7), 5, 0, false), None).unwrap();
    let bytes = std::fs::read(&ply).unwrap();
    let cut = dir.path().join("cut_surfels.ply");
    std::fs::write(&cut, &bytes[..bytes.len() - 7]).unwrap();
    let e = read_surfel_ply(&cut).unwrap_err().to_string();
    assert!(e.contains("cut_surfels.ply") && e.contains("truncated body"), "{e}");

    let cam_path = dir.path().join("cam.json");
    let frame = splat::camera::FrameCamera::from_camera(&test_camera(16, 12));
    std::fs::write(&cam_path, serde_json::to_string(&frame).unwrap()).unwrap();
    let png = dir.path().join("out.png");
    let (code, _, stderr) = run_cli(&["render", "--ply", s(&cut), "--camera", s(&cam_path), "--out", s(&png)]);
    assert_eq!(code, Some(2), "{stderr}");
    assert_eq!(stderr.trim_end().lines().count(), 1, "{stderr}");
    assert!(
        !stderr.contains("panicked") && stderr.contains("cut_surfels.ply") && stderr.contains("truncated"),
        "{stderr}"
    );
    assert!(!png.exists(), "an output was written");

    let gaussians = dir.path().join("three_scales.ply");
    write_ply(&gaussians, &random_cloud(&mut rng(8), 3, 0, false).to_flat_gaussians(0.1)).unwrap();
    let e = read_surfel_ply(&gaussians).unwrap_err().to_string();
    assert!(e.contains("three_scales.ply") && e.contains("3 scale_* properties, expected 2"), "{e}");
}
