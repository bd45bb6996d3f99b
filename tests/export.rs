//! `avatarback export` through the real binary on a small fitted run (SH degree 1, densified): the
//! GaussianAvatars folder has GA's layout — local parameters that GA's binding equations (re-derived here from
//! docs/avatar.md §3) turn into the avatar's world Gaussians — and imports back to identical renders; the posed PLY
//! is a 248-byte-vertex world-space 3DGS file that renders like the avatar; the OBJ parses back with tobj into one
//! group per region holding the posed vertices; bad options exit with 2 and write nothing.

mod common;

use std::path::Path;

use avatarback::avatar::model::{group, Avatar};
use avatarback::avatar::Posed;
use avatarback::data::flame_param::read_flame_params;
use avatarback::data::npy::{read_npz, NpyArray, NpyData, Npz};
use avatarback::export::read_gaussian_avatars;
use avatarback::head::{vertices_to_host, HeadModel, Region};
use avatarback::pipeline::run_avatar::{OpenRun, Variant};
use avatarback::splat::ply::read_ply;
use avatarback::splat::{render, Camera, RenderOptions};
use burn::prelude::*;
use common::small_fit;
use glam::{Mat3, Vec3};

const BIN: &str = env!("CARGO_BIN_EXE_avatarback");

fn export(args: &[&str]) -> (Option<i32>, String) {
    let out = std::process::Command::new(BIN).arg("export").args(args).output().unwrap();
    (out.status.code(), String::from_utf8_lossy(&out.stderr).into_owned())
}

fn export_ok(args: &[&str]) {
    let (code, err) = export(args);
    assert_eq!(code, Some(0), "export {args:?} failed: {err}");
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn tempdir() -> tempfile::TempDir {
    tempfile::tempdir_in(small_fit::root()).unwrap()
}

fn avatar() -> Avatar {
    let run = OpenRun::open(small_fit::run()).unwrap();
    run.load_avatar(Variant::Final, run.head(&Device::flex()).unwrap()).unwrap()
}

fn host(t: Tensor<2>) -> Vec<f32> {
    t.try_into_vec_as::<f32>().unwrap()
}

/// The 3/4 view of the head at 64×64, rendered with every SH band the coefficients hold.
fn view(posed: &Posed, opts: &RenderOptions) -> Vec<f32> {
    let g = posed.gaussians().expect("a GaussianAvatars avatar");
    let centre: Vec3 = {
        let m = host(g.means.clone().mean_dim(0));
        Vec3::new(m[0], m[1], m[2])
    };
    let eye = centre + 0.9 * Vec3::new(0.5, 0.2, 0.84).normalize();
    let cam = Camera::look_at(eye, centre, Vec3::Y, 64, 64, 160.0, 160.0);
    let bg = Tensor::<1>::from_floats([1.0, 1.0, 1.0], &g.device());
    render(g, &cam, bg, opts, None).rgb.try_into_vec_as::<f32>().unwrap()
}

fn max_abs(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}

/// The PLY header's property lines (type and name), and the header's byte length.
fn ply_header(path: &Path) -> (Vec<(String, String)>, usize) {
    let bytes = std::fs::read(path).unwrap();
    let end = bytes.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
    let text = String::from_utf8_lossy(&bytes[..end]).into_owned();
    let props = text
        .lines()
        .filter_map(|l| l.strip_prefix("property "))
        .map(|l| {
            let (ty, name) = l.split_once(' ').unwrap();
            (ty.to_string(), name.to_string())
        })
        .collect();
    (props, end)
}

/// GA's face frame (docs/avatar.md §3) in plain glam: R = [a0|a1|a2], k and the centroid.
fn face_frame(v0: Vec3, v1: Vec3, v2: Vec3) -> (Mat3, f32, Vec3) {
    let n = |x: Vec3| x / x.length_squared().max(1e-20).sqrt();
    let a0 = n(v1 - v0);
    let a1 = n(a0.cross(v2 - v0));
    let a2 = -n(a1.cross(a0));
    let k = ((v1 - v0).length() + a2.dot(v2 - v0).abs()) / 2.0;
    (Mat3::from_cols(a0, a1, a2), k, (v0 + v1 + v2) / 3.0)
}

fn shape_of(npz: &Npz, key: &str) -> Vec<usize> {
    let a: &NpyArray = &npz[key];
    assert!(matches!(a.data, NpyData::F32(_)), "`{key}` is not float32");
    a.shape.clone()
}

/// The folder has GaussianAvatars' layout and meaning, and re-imports to an avatar that renders identically.
#[test]
fn gaussian_avatars_folder_has_the_ga_layout_and_round_trips() {
    let dir = tempdir();
    let out = dir.path().join("ga");
    export_ok(&["--run", s(small_fit::run()), "--format", "gaussian-avatars", "--out", s(&out)]);
    let original = avatar();
    let (n, t, v) = (original.len(), original.num_timesteps(), original.head.num_vertices());
    assert!(n > original.head.num_faces(), "the fixture should be densified");

    // point_cloud.ply: GA's property order, all float, 45 f_rest (degree 3 padded from the avatar's 1), binding_0.
    let ply = out.join("point_cloud.ply");
    let (props, _) = ply_header(&ply);
    let mut want: Vec<String> =
        ["x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2"].map(String::from).into();
    want.extend((0..45).map(|i| format!("f_rest_{i}")));
    want.extend(
        ["opacity", "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3", "binding_0"].map(String::from),
    );
    assert_eq!(props.iter().map(|p| p.1.clone()).collect::<Vec<_>>(), want);
    assert!(props.iter().all(|p| p.0 == "float"));
    let cloud = read_ply(&ply).unwrap();
    assert_eq!(cloud.sh_degree, 3);
    assert_eq!(
        cloud.binding.as_deref().unwrap(),
        &original.binding().iter().map(|&b| b as i32).collect::<Vec<_>>()[..]
    );
    assert_eq!(cloud.means, host(original.gaussians[group::MEANS].value.clone()), "x y z must be the local means");

    // flame_param.npz: GA's keys and shapes.
    let npz = read_npz(&out.join("flame_param.npz")).unwrap();
    let keys: Vec<&str> = npz.keys().map(String::as_str).collect();
    let mut expect_keys = vec![
        "dynamic_offset",
        "expr",
        "eyes_pose",
        "jaw_pose",
        "neck_pose",
        "rotation",
        "shape",
        "static_offset",
        "translation",
    ];
    expect_keys.sort_unstable();
    assert_eq!(keys, expect_keys);
    let e = original.head.n_expr();
    assert_eq!(shape_of(&npz, "shape"), vec![original.head.n_shape()]);
    assert_eq!(shape_of(&npz, "expr"), vec![t, e]);
    for key in ["rotation", "neck_pose", "jaw_pose", "translation"] {
        assert_eq!(shape_of(&npz, key), vec![t, 3], "{key}");
    }
    assert_eq!(shape_of(&npz, "eyes_pose"), vec![t, 6]);
    assert_eq!(shape_of(&npz, "static_offset"), vec![1, v, 3]);
    assert_eq!(shape_of(&npz, "dynamic_offset"), vec![t, v, 3]);

    // GA's meaning: posing the exported mesh parameters and applying μ = k·R·μ_local + T per binding gives the
    // avatar's own world means.
    let imported = read_gaussian_avatars(&out, HeadModel::procedural(&Device::flex())).unwrap();
    for ts in 0..t {
        let verts = vertices_to_host(imported.head.forward(&imported.head_params_at(&imported.head_values(), ts)));
        let world = host(original.pose_current(ts).means().clone());
        for i in (0..n).step_by(37) {
            let f = imported.head.faces()[cloud.binding.as_ref().unwrap()[i] as usize];
            let (r, k, c) = face_frame(
                Vec3::from(verts[f[0] as usize]),
                Vec3::from(verts[f[1] as usize]),
                Vec3::from(verts[f[2] as usize]),
            );
            let mu = k * (r * Vec3::from_slice(&cloud.means[3 * i..3 * i + 3])) + c;
            let got = Vec3::from_slice(&world[3 * i..3 * i + 3]);
            assert!((mu - got).length() < 1e-5, "timestep {ts}, Gaussian {i}: {mu} vs {got}");
        }
        // Round trip: the imported avatar renders like the original (SH bands 2–3 are zero).
        let opts = RenderOptions::default();
        let d = max_abs(&view(&original.pose_current(ts), &opts), &view(&imported.pose_current(ts), &opts));
        assert!(d <= 1e-5, "timestep {ts}: renders differ by {d}");
    }
}

/// The posed PLY: world space, no binding, 248 bytes a vertex at `--sh-degree 3` (68 at 0), rendering like the
/// avatar at that timestep; `--expression` poses the timestep's head with another frame's expression, jaw, eyes
/// and neck.
#[test]
fn posed_ply_is_a_world_space_3dgs_file_that_renders_like_the_avatar() {
    let dir = tempdir();
    let run = s(small_fit::run());
    let original = avatar();
    let n = original.len();
    let full = dir.path().join("full.ply");
    export_ok(&["--run", run, "--format", "ply", "--timestep", "1", "--sh-degree", "3", "--out", s(&full)]);
    let (props, header) = ply_header(&full);
    assert_eq!(props.len(), 62);
    assert!(!props.iter().any(|p| p.1 == "binding_0"));
    assert_eq!(std::fs::metadata(&full).unwrap().len() as usize, header + n * 248);
    let device = Device::flex();
    let cloud = read_ply(&full).unwrap();
    assert_eq!(cloud.sh_degree, 3);
    let opts = RenderOptions::default();
    let d =
        max_abs(&view(&Posed::Gaussians(cloud.to_gaussians(&device)), &opts), &view(&original.pose_current(1), &opts));
    assert!(d <= 1e-5, "degree 3: {d}");

    let dc = dir.path().join("dc.ply");
    export_ok(&["--run", run, "--format", "ply", "--timestep", "1", "--sh-degree", "0", "--out", s(&dc)]);
    let (_, header) = ply_header(&dc);
    assert_eq!(std::fs::metadata(&dc).unwrap().len() as usize, header + n * 68);
    let dc_opts = RenderOptions { sh_degree: 0, ..RenderOptions::default() };
    let d = max_abs(
        &view(&Posed::Gaussians(read_ply(&dc).unwrap().to_gaussians(&device)), &dc_opts),
        &view(&original.pose_current(1), &dc_opts),
    );
    assert!(d <= 1e-5, "degree 0: {d}");

    let npz = small_fit::subject().join("flame_param/00002.npz");
    let expressive = dir.path().join("expr.ply");
    export_ok(&["--run", run, "--format", "ply", "--expression", s(&npz), "--out", s(&expressive)]);
    let p = read_flame_params(&npz).unwrap();
    let mut rows: Vec<Tensor<2>> = original.head_values().into_iter().map(|t| t.slice(s![0..1, ..])).collect();
    let row = |v: &[f32]| Tensor::<2>::from_data(TensorData::new(v.to_vec(), [1, v.len()]), &device);
    rows[0] = row(&p.expr);
    rows[2] = row(&p.neck_pose);
    rows[3] = row(&p.jaw_pose);
    rows[4] = row(&p.eyes_pose);
    let expected = original.pose(&original.gaussian_values(), &rows, 0).0;
    let got = Posed::Gaussians(read_ply(&expressive).unwrap().to_gaussians(&device));
    let d = max_abs(&view(&got, &opts), &view(&expected, &opts));
    assert!(d <= 1e-5, "expression: {d}");
    assert!(
        max_abs(&view(&got, &opts), &view(&original.pose_current(0), &opts)) > 0.05,
        "the expression changed nothing"
    );
}

/// The OBJ reads back with tobj: one model per region that has faces, named by the region, holding that region's
/// faces in order with the head model's vertices posed at the timestep.
#[test]
fn mesh_obj_parses_back_with_one_group_per_region() {
    let dir = tempdir();
    let path = dir.path().join("head.obj");
    export_ok(&["--run", s(small_fit::run()), "--format", "mesh", "--timestep", "2", "--out", s(&path)]);
    let original = avatar();
    let verts = vertices_to_host(original.head.forward(&original.head_params_at(&original.head_values(), 2)));
    let (models, _) = tobj::load_obj(&path, &tobj::LoadOptions::default()).unwrap();
    let faces = original.head.faces();
    let regions = original.head.face_regions();
    let present: Vec<Region> = Region::ALL.into_iter().filter(|r| regions.contains(r)).collect();
    assert_eq!(
        models.iter().map(|m| m.name.clone()).collect::<Vec<_>>(),
        present.iter().map(|r| r.name().to_string()).collect::<Vec<_>>()
    );
    let mut total = 0;
    for (model, region) in models.iter().zip(&present) {
        let expected: Vec<&[u32; 3]> =
            faces.iter().zip(regions).filter(|(_, r)| *r == region).map(|(f, _)| f).collect();
        let mesh = &model.mesh;
        assert_eq!(mesh.indices.len(), expected.len() * 3, "{}", model.name);
        for (j, f) in expected.iter().enumerate() {
            for c in 0..3 {
                let k = mesh.indices[3 * j + c] as usize;
                let got = [mesh.positions[3 * k], mesh.positions[3 * k + 1], mesh.positions[3 * k + 2]];
                assert_eq!(got, verts[f[c] as usize], "{} face {j} corner {c}", model.name);
            }
        }
        total += expected.len();
    }
    assert_eq!(total, faces.len());
}

/// Bad options exit with 2 and one line, and write nothing.
#[test]
fn export_rejects_bad_options_with_exit_2_and_writes_nothing() {
    let dir = tempdir();
    let run = s(small_fit::run());
    let busy = dir.path().join("busy");
    std::fs::create_dir_all(&busy).unwrap();
    std::fs::write(busy.join("notes.txt"), "mine").unwrap();
    let wrong = dir.path().join("wrong.npz");
    let mut npz = Npz::new();
    npz.insert("expr".into(), NpyArray::f32(&[1, 5], vec![0.0; 5]));
    avatarback::data::npy::write_npz(&wrong, &npz).unwrap();
    let out = dir.path().join("out.ply");
    let missing = dir.path().join("missing");
    let cases: Vec<(&str, Vec<&str>, &str)> = vec![
        ("timestep", vec!["--run", run, "--format", "ply", "--timestep", "99", "--out", s(&out)], "out of range"),
        ("sh degree", vec!["--run", run, "--format", "ply", "--sh-degree", "4", "--out", s(&out)], "--sh-degree"),
        ("missing run", vec!["--run", s(&missing), "--format", "mesh", "--out", s(&out)], "no such run folder"),
        (
            "ga timestep",
            vec!["--run", run, "--format", "gaussian-avatars", "--timestep", "1", "--out", s(&missing)],
            "--timestep",
        ),
        (
            "busy folder",
            vec!["--run", run, "--format", "gaussian-avatars", "--out", s(&busy)],
            "not a GaussianAvatars folder",
        ),
        (
            "expression",
            vec!["--run", run, "--format", "ply", "--expression", s(&wrong), "--out", s(&out)],
            "5 coefficients",
        ),
    ];
    for (what, args, says) in cases {
        let (code, err) = export(&args);
        assert_eq!(code, Some(2), "{what}: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{what}: {err}");
        assert!(err.starts_with("error: ") && err.contains(says), "{what}: {err}");
        assert!(!out.exists() && !missing.exists(), "{what}: output written");
    }
    let left: Vec<_> = std::fs::read_dir(&busy).unwrap().flatten().map(|e| e.file_name()).collect();
    assert_eq!(left, vec![std::ffi::OsString::from("notes.txt")]);
}
