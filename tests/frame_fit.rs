//! `ssg::frame_fit` and `avatarback frame`: the head model's face registered to a generator's mean head recovers
//! the frame the built-in prior's population was rendered in (`GeneratorFrame::PROCEDURAL`, fixed by construction
//! and never seen by the fit), and a generator with no surface is refused with one line.

use std::path::Path;
use std::process::Command;

use avatarback::data::population::GeneratorFrame;
use avatarback::head::HeadModel;
use avatarback::prior::Generator;
use avatarback::ssg::frame_fit::{face_vertices, fit_frame, register_scale_translation, FrameFitError};
use burn::prelude::*;

const PRIOR: &str = "models/prior/generator.safetensors";

#[test]
fn the_built_in_priors_mean_head_gives_back_the_populations_frame() {
    let device = Device::flex();
    let generator = Generator::load(Path::new(PRIOR), &device).unwrap();
    let head = HeadModel::procedural(&device);
    let fit = fit_frame(&generator, &head, 64, 60).unwrap();
    let truth = GeneratorFrame::PROCEDURAL;
    let centre_error = (glam::Vec3::from(fit.frame.centre) - glam::Vec3::from(truth.centre)).length();
    eprintln!("fitted {:?}, RMS {:.2} mm, centre off by {:.1} mm", fit.frame, fit.rms * 1e3, centre_error * 1e3);
    // Measured: scale 1.6047 (0.3 % off), centre 9.4 mm off (mostly depth: the mean head's face sits a little
    // deeper than the template's), RMS 2.2 mm: well inside what ASA corrects.
    assert!((fit.frame.scale / truth.scale - 1.0).abs() < 0.02, "scale {}", fit.frame.scale);
    assert!(centre_error < 0.015, "centre {:?}", fit.frame.centre);
    assert!(fit.rms < 0.004, "rms {}", fit.rms);
    assert_eq!(fit.face_vertices, face_vertices(&head).len());
}

#[test]
fn a_random_generator_without_a_surface_is_refused() {
    let device = Device::flex();
    let generator = Generator::load(Path::new("tests/fixtures/panohead/tiny_a.safetensors"), &device).unwrap();
    // Random weights: the density never reaches the mask threshold (measured: 0 pixels).
    let result = fit_frame(&generator, &HeadModel::procedural(&device), 16, 5);
    assert!(matches!(result, Err(FrameFitError::NoSurface(n)) if n < 100), "{result:?}");
}

#[test]
fn the_cli_prints_the_config_line_and_refuses_a_missing_prior_with_one_line() {
    let bin = env!("CARGO_BIN_EXE_avatarback");
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("frame-cli-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("frame.json");
    let ok = Command::new(bin).args(["frame", "--resolution", "32", "--out"]).arg(&out).output().unwrap();
    assert!(ok.status.success(), "{}", String::from_utf8_lossy(&ok.stderr));
    let stdout = String::from_utf8_lossy(&ok.stdout);
    let line = stdout.lines().next().unwrap();
    assert!(line.starts_with("frame = { scale = 1.") && line.contains("centre = ["), "{line}");
    // The printed line is valid TOML for `[avatarback] frame`.
    let parsed: toml::Table = toml::from_str(line).unwrap();
    let frame: GeneratorFrame = parsed["frame"].clone().try_into().unwrap();
    let json: serde_json::Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    assert!((json["frame"]["scale"].as_f64().unwrap() - frame.scale as f64).abs() < 1e-3);

    let missing = dir.join("nope.safetensors");
    let bad = Command::new(bin).args(["frame", "--prior"]).arg(&missing).output().unwrap();
    assert_eq!(bad.status.code(), Some(2));
    let err = String::from_utf8_lossy(&bad.stderr);
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    assert!(err.contains("nope.safetensors"), "{err}");
}

/// A face-like patch: a curved surface with a nose bump and an asymmetric ripple.
fn face_like(x: f32, y: f32) -> glam::Vec3 {
    let z = 0.3 - 0.6 * x * x - 0.4 * y * y + 0.15 * (-(x * x + y * y) / 0.02).exp() + 0.1 * (3.0 * x).sin() * y;
    glam::Vec3::new(x, y, z)
}

/// ICP recovers a known scale and translation of a face-like patch from a target that is denser than the source
/// and extends beyond it (the generator's hair and neck), starting from its own width-based guess.
#[test]
fn icp_recovers_a_known_scale_and_translation() {
    let grid = |n: usize, half: f32| -> Vec<(f32, f32)> {
        (0..n)
            .flat_map(|i| (0..n).map(move |j| (i as f32, j as f32)))
            .map(|(i, j)| {
                let t = |k: f32| (k / (n - 1) as f32 * 2.0 - 1.0) * half;
                (t(i), t(j))
            })
            .collect()
    };
    let source: Vec<glam::Vec3> = grid(40, 0.5).into_iter().map(|(x, y)| face_like(x, y)).collect();
    let (s_true, t_true) = (1.7f32, glam::Vec3::new(0.02, -0.05, 0.1));
    let target: Vec<glam::Vec3> = grid(120, 0.65).into_iter().map(|(x, y)| face_like(x, y) * s_true + t_true).collect();
    let (s, t, rms) = register_scale_translation(&source, &target, 100);
    eprintln!("scale {s} (true {s_true}), translation {t} (true {t_true}), rms {rms}");
    assert!((s - s_true).abs() < 0.02 * s_true, "scale {s}");
    assert!((t - t_true).length() < 0.02, "translation {t}");
    assert!(rms < 0.02, "rms {rms}");
}
