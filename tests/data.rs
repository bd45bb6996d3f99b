//! Data tests: a tiny procedural capture read back through the dataset loader, and every bad-input case rejected
//! with a message naming the offending file (exit code 2).

mod common;
use common::copy_dir;

use std::path::{Path, PathBuf};

use avatarback::data::capture::{make_procedural_subject, CaptureConfig};
use avatarback::data::npy::{read_npz, write_npz, NpyArray};
use avatarback::data::{rig, Dataset, Split};
use avatarback::error::exit_code;
use avatarback::head::HeadModel;
use burn::prelude::*;

/// A tiny capture: 80×55 pixels, 3 timesteps (1 held out), 2 back views.
fn tiny_capture(dir: &Path) -> PathBuf {
    let out = dir.join("subject");
    let cfg = CaptureConfig {
        seed: 7,
        scale: 0.1,
        timesteps: 3,
        test_timesteps: 1,
        back_views: 2,
        supersample: 2,
        ..CaptureConfig::default()
    };
    let summary = make_procedural_subject(&cfg, &out).expect("capture");
    assert_eq!((summary.width, summary.height), (80, 55));
    out
}

#[test]
fn capture_then_read_round_trips() {
    let dir = tempfile::tempdir().unwrap();
    let root = tiny_capture(dir.path());
    let train = Dataset::load(&root, Split::Train).unwrap();
    let val = Dataset::load(&root, Split::Val).unwrap();
    let test = Dataset::load(&root, Split::Test).unwrap();
    let back = Dataset::load(&root, Split::Back).unwrap();
    assert_eq!(train.len(), 2 * 15);
    assert_eq!(val.len(), 2);
    assert_eq!(test.len(), 16);
    assert_eq!(back.len(), 3 * 2);
    assert_eq!(train.timesteps(), vec![0, 1]);
    assert_eq!(test.timesteps(), vec![2]);
    assert_eq!(val.camera_indices(), vec![rig::VALIDATION_CAMERA]);
    assert!(!train.camera_indices().contains(&rig::VALIDATION_CAMERA));
    assert_eq!(back.camera_indices(), vec![16, 17]);

    // Cameras come back as the rig made them.
    let rig_cams = rig::front_rig(0.1);
    for f in &train.frames {
        let want = rig_cams[f.camera_index];
        assert!(f.camera.world_to_camera.abs_diff_eq(want.world_to_camera, 1e-4));
        assert!((f.camera.fx - want.fx).abs() < 1e-3);
    }
    // Back views are behind the head (azimuth 90°–270°: camera z ≤ 0 up to rounding).
    assert!(back.frames.iter().all(|f| f.camera.center().z < 0.01));

    // Images: white background, a foreground in the middle, a mask in [0,1] that agrees with the image.
    let img = val.image(0).unwrap();
    assert_eq!((img.width, img.height), (80, 55));
    let px = |x: usize, y: usize| &img.rgb[(y * 80 + x) * 3..(y * 80 + x) * 3 + 3];
    assert!(px(0, 0).iter().all(|&v| v > 0.99), "corner should be white: {:?}", px(0, 0));
    assert!(img.mask[0] < 0.01 && img.mask[27 * 80 + 40] > 0.99);
    assert!(px(40, 27).iter().any(|&v| v < 0.95));
    assert!(img.mask.iter().all(|m| (0.0..=1.0).contains(m)));
    let t = img.rgb_tensor(&Device::flex());
    assert_eq!(t.dims(), [55, 80, 3]);

    // FLAME parameters: one file per timestep, the procedural model's sizes, usable by the head model.
    let head = HeadModel::procedural(&Device::flex());
    assert_eq!(train.flame_params.len(), 2);
    let p0 = &train.flame_params[&0];
    assert_eq!((p0.shape.len(), p0.expr.len()), (head.n_shape(), head.n_expr()));
    assert_eq!(p0.static_offset.len(), head.num_vertices() * 3);
    let params = head.params_from_flame(&[p0]).unwrap();
    assert_eq!(head.forward(&params).dims(), [1, head.num_vertices(), 3]);
    let canonical = train.canonical.as_ref().expect("canonical_flame_param.npz");
    assert_eq!(canonical.jaw_pose, [0.3, 0.0, 0.0]);
    assert_eq!(canonical.shape, p0.shape);
    // The npz keys and shapes are VHAP's.
    let npz = read_npz(&root.join("flame_param/00000.npz")).unwrap();
    assert_eq!(npz["expr"].shape, vec![1, head.n_expr()]);
    assert_eq!(npz["eyes_pose"].shape, vec![1, 6]);
    assert_eq!(npz["static_offset"].shape, vec![1, head.num_vertices(), 3]);
    assert_eq!(npz["shape"].shape, vec![head.n_shape()]);
}

/// Runs `f` on a fresh copy of the capture and returns the error message of loading `split` afterwards.
fn broken(src: &Path, split: Split, f: impl FnOnce(&Path)) -> (String, i32) {
    let dir = tempfile::tempdir().unwrap();
    let dst = dir.path().join("copy");
    copy_dir(src, &dst);
    f(&dst);
    let err = Dataset::load(&dst, split).expect_err("loading should fail");
    (format!("{err:#}"), exit_code(&err))
}

fn edit_json(path: &Path, edit: impl FnOnce(&mut serde_json::Value)) {
    let mut v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    edit(&mut v);
    std::fs::write(path, serde_json::to_string(&v).unwrap()).unwrap();
}

#[test]
fn every_bad_input_is_rejected_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let root = tiny_capture(dir.path());
    let val_json = |d: &Path| d.join("transforms_val.json");

    // A path that escapes the dataset folder.
    let (msg, code) = broken(&root, Split::Val, |d| {
        edit_json(&val_json(d), |v| v["frames"][0]["file_path"] = "../../etc/passwd".into());
    });
    assert!(msg.contains("transforms_val.json") && msg.contains("escapes"), "{msg}");
    assert_eq!(code, 2);
    // An absolute path.
    let (msg, _) = broken(&root, Split::Val, |d| {
        edit_json(&val_json(d), |v| v["frames"][0]["fg_mask_path"] = "/tmp/mask.png".into());
    });
    assert!(msg.contains("absolute"), "{msg}");
    // A missing image.
    let (msg, code) = broken(&root, Split::Val, |d| std::fs::remove_file(d.join("images/00000_08.png")).unwrap());
    assert!(msg.contains("00000_08.png") && msg.contains("missing"), "{msg}");
    assert_eq!(code, 2);
    // A size mismatch between the JSON and the image.
    let (msg, _) = broken(&root, Split::Val, |d| edit_json(&val_json(d), |v| v["frames"][0]["w"] = 81.into()));
    assert!(msg.contains("00000_08.png") && msg.contains("80x55"), "{msg}");
    // A mask of the wrong size.
    let (msg, _) =
        broken(&root, Split::Val, |d| image::GrayImage::new(10, 10).save(d.join("fg_masks/00000_08.png")).unwrap());
    assert!(msg.contains("fg_masks/00000_08.png") && msg.contains("10x10"), "{msg}");
    // Malformed JSON.
    let (msg, code) = broken(&root, Split::Val, |d| std::fs::write(val_json(d), "{\"frames\": [").unwrap());
    assert!(msg.contains("transforms_val.json") && msg.contains("malformed"), "{msg}");
    assert_eq!(code, 2);
    // A missing split file.
    let (msg, _) = broken(&root, Split::Val, |d| std::fs::remove_file(val_json(d)).unwrap());
    assert!(msg.contains("transforms_val.json"), "{msg}");
    // A malformed npz (not a zip at all) and one missing a key.
    let (msg, code) =
        broken(&root, Split::Val, |d| std::fs::write(d.join("flame_param/00000.npz"), b"garbage").unwrap());
    assert!(msg.contains("flame_param/00000.npz") && msg.contains("npz"), "{msg}");
    assert_eq!(code, 2);
    let (msg, _) = broken(&root, Split::Val, |d| {
        let p = d.join("flame_param/00001.npz");
        let mut npz = read_npz(&p).unwrap();
        npz.remove("jaw_pose");
        write_npz(&p, &npz).unwrap();
    });
    assert!(msg.contains("00001.npz") && msg.contains("jaw_pose"), "{msg}");
    // A wrongly shaped parameter.
    let (msg, _) = broken(&root, Split::Val, |d| {
        let p = d.join("flame_param/00001.npz");
        let mut npz = read_npz(&p).unwrap();
        npz.insert("eyes_pose".into(), NpyArray::f32(&[1, 3], vec![0.0; 3]));
        write_npz(&p, &npz).unwrap();
    });
    assert!(msg.contains("00001.npz") && msg.contains("eyes_pose"), "{msg}");
    // A NaN parameter.
    let (msg, code) = broken(&root, Split::Val, |d| {
        let p = d.join("flame_param/00000.npz");
        let mut npz = read_npz(&p).unwrap();
        npz.insert("expr".into(), NpyArray::f32(&[1, 2], vec![0.0, f32::NAN]));
        write_npz(&p, &npz).unwrap();
    });
    assert!(msg.contains("00000.npz") && msg.contains("NaN"), "{msg}");
    assert_eq!(code, 2);
    // A singular camera.
    let (msg, _) = broken(&root, Split::Val, |d| {
        edit_json(&val_json(d), |v| {
            v["frames"][0]["transform_matrix"] = serde_json::to_value([[0.0f32; 4]; 4]).unwrap();
        });
    });
    assert!(msg.contains("transforms_val.json") && msg.contains("invertible"), "{msg}");
}

#[test]
fn a_union_folder_may_refer_to_sibling_sequences() {
    // GaussianAvatars UNION folders list their sequences and use ../<sequence>/… paths.
    let dir = tempfile::tempdir().unwrap();
    let seq = tiny_capture(dir.path());
    let union = dir.path().join("UNION_subject");
    std::fs::create_dir_all(&union).unwrap();
    std::fs::write(union.join("sequences_trainval.txt"), "subject\n").unwrap();
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(seq.join("transforms_val.json")).unwrap()).unwrap();
    for f in v["frames"].as_array_mut().unwrap() {
        for key in ["file_path", "fg_mask_path", "flame_param_path"] {
            f[key] = format!("../subject/{}", f[key].as_str().unwrap()).into();
        }
    }
    std::fs::write(union.join("transforms_val.json"), v.to_string()).unwrap();
    let ds = Dataset::load(&union, Split::Val).unwrap();
    assert_eq!(ds.len(), 2);
}

/// Writes the procedural head as an OBJ in centimetres, shifted, with a checker texture (spherical UVs).
fn write_textured_obj(dir: &Path) -> PathBuf {
    use std::fmt::Write as _;
    let a = avatarback::head::procedural::build();
    let mut obj = String::from("mtllib scan.mtl\nusemtl skin\n");
    for p in &a.v_template {
        writeln!(obj, "v {} {} {}", p[0] * 100.0 + 3.0, p[1] * 100.0 + 150.0, p[2] * 100.0 - 2.0).unwrap();
    }
    for p in &a.v_template {
        let d = glam::Vec3::from(*p).normalize_or_zero();
        writeln!(
            obj,
            "vt {} {}",
            0.5 + d.x.atan2(d.z) / std::f32::consts::TAU,
            0.5 + d.y.asin() / std::f32::consts::PI
        )
        .unwrap();
    }
    for f in &a.faces {
        let [i, j, k] = f.map(|i| i + 1);
        writeln!(obj, "f {i}/{i} {j}/{j} {k}/{k}").unwrap();
    }
    std::fs::write(dir.join("scan.obj"), obj).unwrap();
    std::fs::write(dir.join("scan.mtl"), "newmtl skin\nKd 1 1 1\nmap_Kd scan.png\n").unwrap();
    let tex = image::RgbImage::from_fn(64, 64, |x, y| {
        if (x / 8 + y / 8) % 2 == 0 {
            image::Rgb([200, 150, 120])
        } else {
            image::Rgb([120, 80, 60])
        }
    });
    tex.save(dir.join("scan.png")).unwrap();
    dir.join("scan.obj")
}

#[test]
fn a_textured_scan_becomes_a_dataset_with_a_registered_head() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = write_textured_obj(dir.path());
    let out = dir.path().join("scan_subject");
    let cfg = CaptureConfig { scale: 0.1, timesteps: 2, test_timesteps: 1, back_views: 2, ..CaptureConfig::default() };
    let summary = avatarback::data::capture::make_scan_subject(&cfg, &mesh, &Default::default(), &out).unwrap();
    assert_eq!(summary.val_frames, 1);
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("capture.json")).unwrap()).unwrap();
    let scale = meta["registration"]["scale"].as_f64().unwrap();
    let t = &meta["registration"]["translation"];
    assert!((scale - 0.01).abs() < 0.001, "scale {scale}");
    assert!((t[1].as_f64().unwrap() + 1.5).abs() < 0.02, "translation {t}");
    let val = Dataset::load(&out, Split::Val).unwrap();
    let img = val.image(0).unwrap();
    assert!(img.mask.iter().filter(|&&m| m > 0.5).count() > 200);
    // Bad scans are rejected naming the file.
    let bad = dir.path().join("bad.obj");
    std::fs::write(&bad, "this is not an obj\n").unwrap();
    let err = avatarback::data::capture::make_scan_subject(&cfg, &bad, &Default::default(), &out).unwrap_err();
    assert!(format!("{err:#}").contains("bad.obj"), "{err:#}");
    assert_eq!(exit_code(&err), 2);
}

/// Mean (red − blue) of the foreground pixels in the top and the bottom third of the mask's rows.
fn red_minus_blue_top_and_bottom(img: &avatarback::data::dataset::FrameImage) -> (f32, f32) {
    let (w, h) = (img.width as usize, img.height as usize);
    let rows: Vec<usize> = (0..h).filter(|&y| (0..w).any(|x| img.mask[y * w + x] > 0.5)).collect();
    let (top, bottom) = (rows[0], rows[rows.len() - 1]);
    let third = (bottom - top) / 3;
    let band = |y0: usize, y1: usize| {
        let (mut sum, mut n) = (0.0f32, 0usize);
        for y in y0..y1 {
            for x in 0..w {
                if img.mask[y * w + x] > 0.5 {
                    sum += img.rgb[(y * w + x) * 3] - img.rgb[(y * w + x) * 3 + 2];
                    n += 1;
                }
            }
        }
        sum / n.max(1) as f32
    };
    (band(top, top + third), band(bottom - third, bottom + 1))
}

/// A scan whose colour map is a separate image: without `--texture` it warns and renders flat; with it, the map is
/// applied in the OBJ convention (v up: the image's top row on the top of the head); `--flip-v` turns it over.
#[test]
fn a_separate_colour_map_is_applied_in_either_v_convention() {
    use avatarback::data::scan::TextureOptions;
    let dir = tempfile::tempdir().unwrap();
    let mesh = write_textured_obj(dir.path());
    std::fs::write(dir.path().join("scan.mtl"), "newmtl skin\nKd 1 1 1\n").unwrap();
    let map = dir.path().join("colour_map.png");
    image::RgbImage::from_fn(32, 32, |_, y| if y < 16 { image::Rgb([220, 40, 40]) } else { image::Rgb([40, 40, 220]) })
        .save(&map)
        .unwrap();
    let cfg = CaptureConfig { scale: 0.1, timesteps: 2, test_timesteps: 1, back_views: 1, ..CaptureConfig::default() };
    let capture = |opts: TextureOptions, name: &str| {
        let out = dir.path().join(name);
        let summary = avatarback::data::capture::make_scan_subject(&cfg, &mesh, &opts, &out).unwrap();
        let img = Dataset::load(&out, Split::Val).unwrap().image(0).unwrap();
        (summary, red_minus_blue_top_and_bottom(&img))
    };
    let (flat, (ft, fb)) = capture(TextureOptions::default(), "flat");
    assert!(flat.warnings.iter().any(|w| w.contains("scan.obj") && w.contains("--texture")), "{:?}", flat.warnings);
    assert!(ft.abs() < 0.05 && fb.abs() < 0.05, "an untextured scan is grey: {ft} {fb}");
    let (mapped, (top, bottom)) = capture(TextureOptions { texture: Some(map.clone()), flip_v: false }, "mapped");
    assert!(mapped.warnings.is_empty(), "{:?}", mapped.warnings);
    assert!(top > 0.2 && bottom < -0.2, "OBJ convention: red on top, blue below, got {top} {bottom}");
    let (_, (top, bottom)) = capture(TextureOptions { texture: Some(map), flip_v: true }, "flipped");
    assert!(top < -0.2 && bottom > 0.2, "flipped: blue on top, red below, got {top} {bottom}");
    // A texture for a mesh without UVs is refused, naming the mesh.
    let no_uv = dir.path().join("no_uv.obj");
    std::fs::write(&no_uv, "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n").unwrap();
    let opts = TextureOptions { texture: Some(dir.path().join("colour_map.png")), flip_v: false };
    let err = avatarback::data::capture::make_scan_subject(&cfg, &no_uv, &opts, &dir.path().join("x")).unwrap_err();
    assert!(format!("{err:#}").contains("no_uv.obj") && format!("{err:#}").contains("UV"), "{err:#}");
}

/// A bust: the head continues into a neck and shoulders three head-widths wide. The registration must still find
/// the head (scale and placement as for the head alone) and report a head-region RMS of millimetres.
#[test]
fn registration_of_a_bust_ignores_the_shoulders() {
    use avatarback::data::register::{head_part, register};
    use glam::Vec3;
    let device = Device::flex();
    let model = HeadModel::procedural(&device);
    let a = model.arrays();
    let to_scan = |p: Vec3| p * 100.0 + Vec3::new(3.0, 150.0, -2.0);
    let head: Vec<Vec3> = a.v_template.iter().map(|p| to_scan(Vec3::from(*p))).collect();
    let (lo, hi) =
        a.v_template.iter().fold((Vec3::MAX, Vec3::MIN), |(l, h), p| (l.min(Vec3::from(*p)), h.max(Vec3::from(*p))));
    let width = hi.x - lo.x;
    // Shoulders and chest: the surface of a box under the neck, 3 head widths wide, 1.2 head heights tall.
    let mut torso = Vec::new();
    let (w, d, h) = (3.0 * width, 1.2 * (hi.z - lo.z), 1.2 * (hi.y - lo.y));
    let top = lo.y + 0.01;
    for i in 0..=40 {
        for j in 0..=20 {
            let (u, v) = (i as f32 / 40.0 - 0.5, j as f32 / 20.0);
            torso.push(Vec3::new(u * w, top - v * h, d * 0.5));
            torso.push(Vec3::new(u * w, top - v * h, -d * 0.5));
            torso.push(Vec3::new(u * w, top, (v - 0.5) * d));
        }
    }
    let bust: Vec<Vec3> = head.iter().copied().chain(torso.into_iter().map(to_scan)).collect();
    let found = head_part(&bust);
    assert!(
        found.len() < head.len() + 50 && found.len() > head.len() / 2,
        "{} of {} head points",
        found.len(),
        head.len()
    );
    let stride = (bust.len() / 1500).max(1);
    let samples: Vec<Vec3> = bust.iter().step_by(stride).copied().collect();
    let reg = register(&model, &samples, 80);
    let alone: Vec<Vec3> = head.iter().step_by((head.len() / 1500).max(1)).copied().collect();
    let reference = register(&model, &alone, 80);
    eprintln!("bust: scale {} translation {:?} head-region rms {} m", reg.scale, reg.translation, reg.rms);
    eprintln!("head alone: scale {} translation {:?} rms {} m", reference.scale, reference.translation, reference.rms);
    assert!((reg.scale - 0.01).abs() < 0.0001, "scale {}", reg.scale);
    assert!((reg.translation[1] + 1.5).abs() < 0.02, "translation {:?}", reg.translation);
    assert!(reg.rms < reference.rms * 1.5 + 0.001, "head-region rms {} m (head alone: {})", reg.rms, reference.rms);
}

#[test]
fn a_population_subject_can_be_captured_with_its_own_identity_and_hair() {
    use avatarback::data::population::{PopulationSubject, SeedSplit};
    let dir = tempfile::tempdir().unwrap();
    let seed = SeedSplit::HeldOut.seed(2);
    let a = avatarback::head::procedural::generated();
    let subject = PopulationSubject::sample(seed, a.arrays.n_shape, a.arrays.n_expr);
    let base = CaptureConfig {
        scale: 0.06,
        timesteps: 2,
        test_timesteps: 1,
        back_views: 1,
        supersample: 1,
        ..CaptureConfig::default()
    };
    let cfg = CaptureConfig { population_seed: Some(seed), ..base.clone() };
    let out = dir.path().join("population");
    let summary = make_procedural_subject(&cfg, &out).unwrap();
    assert_eq!(summary.hairstyle, Some(subject.appearance.hair_style.style));
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("capture.json")).unwrap()).unwrap();
    assert_eq!(meta["population_seed"].as_u64(), Some(seed));
    // Its head-model parameters carry the subject's identity at every timestep.
    let npz = avatarback::data::npy::read_npz(&out.join("flame_param/00000.npz")).unwrap();
    let shape = npz["shape"].to_f32();
    assert!(shape.iter().zip(&subject.params.shape).all(|(x, y)| (x - y).abs() < 1e-6), "{shape:?}");
    // And the images differ from the capture of the same animation seed without it.
    let other = dir.path().join("plain");
    make_procedural_subject(&base, &other).unwrap();
    let a = std::fs::read(out.join("images/00000_08.png")).unwrap();
    let b = std::fs::read(other.join("images/00000_08.png")).unwrap();
    assert_ne!(a, b);
}

/// `capture --torso` adds shoulders below the neck, in the images and in the masks, and changes nothing else: the
/// rows above the shoulders are the same pixels with and without it (the torso draws nothing from the subject's
/// random stream), and the shoulders' rows, background without it, are foreground with it.
#[test]
fn the_torso_adds_shoulders_and_nothing_else() {
    let dir = tempfile::tempdir().unwrap();
    let base =
        CaptureConfig { scale: 0.15, timesteps: 2, test_timesteps: 1, back_views: 1, ..CaptureConfig::default() };
    let capture = |torso: bool, name: &str| {
        let out = dir.path().join(name);
        make_procedural_subject(&CaptureConfig { torso, ..base.clone() }, &out).unwrap();
        Dataset::load(&out, Split::Val).unwrap().image(0).unwrap()
    };
    let (head, bust) = (capture(false, "head"), capture(true, "bust"));
    let (w, h) = (head.width as usize, head.height as usize);
    let covered =
        |img: &avatarback::data::dataset::FrameImage, y: usize| (0..w).filter(|&x| img.mask[y * w + x] > 0.5).count();
    // The head's neck is about a fifth of the width; shoulders span far more.
    let bottom = h - 1;
    assert!(covered(&head, bottom) < w / 4, "head-only bottom row covers {}", covered(&head, bottom));
    assert!(covered(&bust, bottom) > w / 2, "bust bottom row covers {}", covered(&bust, bottom));
    let top_rows = h * 55 / 100;
    let same = (0..top_rows * w * 3).all(|i| head.rgb[i] == bust.rgb[i]);
    assert!(same, "the torso changed pixels above the shoulders");
}
