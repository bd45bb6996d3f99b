//! Conformance and unit tests of the GCFSR port (`avatarback::ssg::gcfsr`).
//!
//! The conformance tests load the reference vectors made by running GCFSR's own code (`tests/fixtures/gcfsr/`:
//! `tiny.safetensors` for GCFSR, `tiny_blind.safetensors` for GCFSR_blind, or the files named by
//! `AVATARBACK_GCFSR_FIXTURE` and `AVATARBACK_GCFSR_BLIND_FIXTURE`), take every setting from the file (the kind
//! from its metadata, sizes and widths from the weight shapes, batch, condition and noise from its `in.*` tensors)
//! and compare the output, every stored block output and the stored gradients of loss = Σ image·R. Tolerances are
//! relative to the reference's largest magnitude; see the constants for what each backend reaches.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use avatarback::error::InputError;
use avatarback::prior::weights::{HostTensor, WeightMap};
use avatarback::ssg::gcfsr::preprocess::{degrade, in_size, in_size_tensor, model_input, output_to_bgr_u8};
use avatarback::ssg::gcfsr::{imresize, Gcfsr, GcfsrConfig, GcfsrError, GcfsrKind, GcfsrNoise, GcfsrOutput, HwcImage};
use burn::prelude::*;
use burn::tensor::TensorData;

/// Forward tolerance (output, latent, every block) on flex and ndarray: max |got − want| ≤ OUT_TOL ·
/// max(1, max |want|). The fixture README requires 1e-4. Measured over both files: flex ≤ 7.9e-7, ndarray ≤ 1.2e-6.
const OUT_TOL: f32 = 1e-5;
/// Gradient tolerance on flex and ndarray (PyTorch's own float32 run is within 2.6e-6 of these float64
/// references). Measured: flex ≤ 2.0e-6, ndarray ≤ 1.8e-6.
const GRAD_TOL: f32 = 1e-5;
/// Tolerance of the scalar loss Σ image·R relative to |loss|: 12288 products of magnitude ~1 cancel to about 5, which
/// magnifies summation-order rounding. Measured: flex 4.8e-6, ndarray 8.4e-6, wgpu (lavapipe) 1.5e-5.
const LOSS_TOL: f32 = 1e-4;
/// Tolerance on wgpu (tensors and gradients): the fixture README's bound, which leaves room for GPU reduction
/// orders. Measured on lavapipe: forward ≤ 1.2e-6, gradients ≤ 2.3e-6.
const WGPU_TOL: f32 = 1e-4;
/// Preprocessing tolerance, absolute, on values in \[0, 1\] (the fixture README's bound).
const PREP_TOL: f32 = 1e-5;

const FIXTURE_DIR: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/gcfsr");
/// Prefixes of the reference tensors stored next to the weights.
const REFERENCE_PREFIXES: [&str; 5] = ["in.", "out.", "inter.", "grad.", "prep."];

/// The vectors to check: each of the two environment variables, or the vendored file of that kind.
fn fixture_paths() -> Vec<PathBuf> {
    [("AVATARBACK_GCFSR_FIXTURE", "tiny.safetensors"), ("AVATARBACK_GCFSR_BLIND_FIXTURE", "tiny_blind.safetensors")]
        .into_iter()
        .map(|(var, file)| match std::env::var(var) {
            Ok(p) if !p.trim().is_empty() => PathBuf::from(p.trim()),
            _ => Path::new(FIXTURE_DIR).join(file),
        })
        .collect()
}

/// One reference file: the GCFSR weights and the reference tensors, split.
struct Fixture {
    path: PathBuf,
    kind: GcfsrKind,
    weights: WeightMap,
    refs: BTreeMap<String, HostTensor>,
    meta: std::collections::HashMap<String, String>,
}

impl Fixture {
    fn load(path: PathBuf) -> Self {
        let mut weights = WeightMap::load(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let refs: BTreeMap<String, HostTensor> = weights
            .tensors
            .iter()
            .filter(|(k, _)| REFERENCE_PREFIXES.iter().any(|p| k.starts_with(p)))
            .map(|(k, v)| (k.clone(), v.clone()))
            .collect();
        weights.tensors.retain(|k, _| !refs.contains_key(k));
        let meta = std::mem::take(&mut weights.metadata);
        let kind = GcfsrKind::from_metadata(&meta).expect("fixture metadata names the GCFSR class");
        eprintln!("fixture {} ({})", path.display(), kind.as_str());
        Self { path, kind, weights, refs, meta }
    }

    fn all() -> Vec<Self> {
        fixture_paths().into_iter().map(Self::load).collect()
    }

    fn model(&self, device: &Device) -> Gcfsr {
        Gcfsr::from_weights(&self.weights, self.kind, &self.path, device).expect("fixture weights build")
    }

    fn get(&self, name: &str) -> &HostTensor {
        self.refs.get(name).unwrap_or_else(|| panic!("{}: no {name}", self.path.display()))
    }

    fn tensor<const D: usize>(&self, name: &str, device: &Device) -> Tensor<D> {
        let t = self.get(name);
        Tensor::from_data(TensorData::new(t.data.clone(), t.shape.clone()), device)
    }

    /// The condition: `in.in_size` when the file has one (controllable), none otherwise (blind).
    fn in_size(&self, device: &Device) -> Option<Tensor<2>> {
        self.refs.contains_key("in.in_size").then(|| self.tensor::<2>("in.in_size", device))
    }

    /// `in.noise.0`, `in.noise.1`, … as explicit noise.
    fn noise(&self, device: &Device) -> GcfsrNoise {
        let n = (0..).take_while(|i| self.refs.contains_key(&format!("in.noise.{i}"))).count();
        GcfsrNoise::Explicit((0..n).map(|i| self.tensor::<4>(&format!("in.noise.{i}"), device)).collect())
    }

    /// The stored parameter gradients' names (without `grad.`), which must be the metadata's `grad_params`.
    fn grad_params(&self) -> Vec<String> {
        let names: Vec<String> = self
            .refs
            .keys()
            .filter_map(|k| k.strip_prefix("grad."))
            .filter(|k| *k != "in.x")
            .map(str::to_string)
            .collect();
        if let Some(listed) = self.meta.get("grad_params") {
            let mut listed: Vec<String> = serde_json::from_str(listed).expect("grad_params is a JSON list");
            listed.sort();
            assert_eq!(listed, names, "{}: grad_params metadata vs stored grad.* tensors", self.path.display());
        }
        names
    }
}

fn host<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.try_into_vec_as::<f32>().expect("read back")
}

/// Asserts max |got − want| ≤ tol · max(1, max |want|); prints and returns the ratio.
fn assert_close(name: &str, got: &[f32], want: &[f32], tol: f32) -> f32 {
    assert_eq!(got.len(), want.len(), "{name}: {} values, expected {}", got.len(), want.len());
    let scale = want.iter().fold(1.0f32, |m, v| m.max(v.abs()));
    let (mut err, mut at) = (0.0f32, 0);
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        let e = (g - w).abs();
        if !(e <= err) {
            err = e;
            at = i;
        }
    }
    let ratio = err / scale;
    eprintln!("  {name}: max abs err {err:.3e} (at {at}), scale {scale:.3e}, ratio {ratio:.3e}");
    assert!(ratio <= tol, "{name}: max abs error {err:e} at {at} exceeds {tol:e} × {scale:e}");
    ratio
}

/// The loss the fixture's gradients are of: Σ image · R.
fn loss(out: &GcfsrOutput, f: &Fixture, device: &Device) -> Tensor<1> {
    (out.image.clone() * f.tensor::<4>("in.R", device)).sum()
}

fn forward_matches(f: &Fixture, device: &Device, tol: f32) -> f32 {
    let g = f.model(device);
    let x = f.tensor::<4>("in.x", device);
    let (out, blocks) = g.forward_with_intermediates(x, f.in_size(device), &f.noise(device)).expect("forward");
    let mut worst = assert_close("out.image", &host(out.image.clone()), &f.get("out.image").data, tol);
    worst = worst.max(assert_close("inter.latent", &host(out.latent.clone()), &f.get("inter.latent").data, tol));
    let stored: Vec<&String> = f.refs.keys().filter(|k| k.starts_with("inter.") && *k != "inter.latent").collect();
    for name in &stored {
        let block = name.trim_start_matches("inter.");
        let got = blocks.iter().find(|(n, _)| n == block).unwrap_or_else(|| panic!("no block output {block}"));
        worst = worst.max(assert_close(name, &host(got.1.clone()), &f.get(name).data, tol));
    }
    assert_eq!(stored.len(), blocks.len(), "every block output is stored in the fixture");
    let l = assert_close("out.loss", &host(loss(&out, f, device)), &f.get("out.loss").data, LOSS_TOL);
    eprintln!("  worst tensor ratio {worst:.3e}, loss ratio {l:.3e}");
    worst
}

fn gradients_match(f: &Fixture, device: &Device, tol: f32) -> f32 {
    let g = f.model(device);
    let x = f.tensor::<4>("in.x", device).require_grad();
    let out = g.forward(x.clone(), f.in_size(device), &f.noise(device)).expect("forward");
    let grads = loss(&out, f, device).backward();
    let mut worst = assert_close("grad.in.x", &host(x.grad(&grads).expect("x grad")), &f.get("grad.in.x").data, tol);
    let names = f.grad_params();
    assert!(!names.is_empty());
    for name in names {
        let got = g.param_grad(&name, &grads).unwrap_or_else(|| panic!("no gradient for {name}"));
        worst = worst.max(assert_close(&format!("grad.{name}"), &got, &f.get(&format!("grad.{name}")).data, tol));
    }
    worst
}

#[test]
fn fixture_forward_and_blocks_match_gcfsr_on_flex() {
    for f in Fixture::all() {
        let worst = forward_matches(&f, &Device::flex(), OUT_TOL);
        eprintln!("{} flex forward: worst ratio {worst:.3e}", f.kind.as_str());
    }
}

#[test]
fn fixture_gradients_match_gcfsr_on_flex() {
    for f in Fixture::all() {
        let worst = gradients_match(&f, &Device::flex().autodiff(), GRAD_TOL);
        eprintln!("{} flex gradients: worst ratio {worst:.3e}", f.kind.as_str());
    }
}

#[test]
fn fixture_forward_and_gradients_match_on_ndarray() {
    #[allow(deprecated)]
    let device = Device::ndarray();
    for f in Fixture::all() {
        let fwd = forward_matches(&f, &device, OUT_TOL);
        let grad = gradients_match(&f, &device.clone().autodiff(), GRAD_TOL);
        eprintln!("{} ndarray: forward {fwd:.3e}, gradients {grad:.3e}", f.kind.as_str());
    }
}

#[test]
fn fixture_forward_and_gradients_match_on_wgpu() {
    let Some(device) = avatarback::device::wgpu_for_tests() else { return };
    for f in Fixture::all() {
        let fwd = forward_matches(&f, &device, WGPU_TOL);
        let grad = gradients_match(&f, &device.clone().autodiff(), WGPU_TOL);
        eprintln!("{} wgpu: forward {fwd:.3e}, gradients {grad:.3e}", f.kind.as_str());
    }
}

/// The `prep.*` tensors: BasicSR's imresize down and up, then the 8-bit rounding and [−1, 1] mapping of `in.x`.
#[test]
fn preprocessing_matches_basicsr() {
    let fixtures: Vec<Fixture> = Fixture::all().into_iter().filter(|f| f.refs.contains_key("prep.hr_bgr_u8")).collect();
    if fixtures.is_empty() {
        assert!(std::env::var("AVATARBACK_GCFSR_FIXTURE").is_ok(), "the vendored tiny.safetensors stores prep.*");
        eprintln!("skipping: no fixture stores prep.*");
        return;
    }
    for f in fixtures {
        let image = |name: &str| {
            let t = f.get(name);
            HwcImage::new(t.shape[0], t.shape[1], t.shape[2], t.data.clone()).expect("HWC tensor")
        };
        let hr_u8: Vec<u8> = f.get("prep.hr_bgr_u8").data.iter().map(|&v| v as u8).collect();
        let s = f.get("prep.hr_bgr_u8").shape.clone();
        let hr = HwcImage::from_u8(s[0], s[1], s[2], &hr_u8).expect("HWC");
        let (lr_ref, up_ref) = (image("prep.lr_bgr"), image("prep.up_bgr"));
        let scale = hr.height / lr_ref.height;
        assert_eq!(hr.height, scale * lr_ref.height);

        let lr = imresize(&hr, 1.0 / scale as f64);
        assert_eq!((lr.height, lr.width, lr.channels), (lr_ref.height, lr_ref.width, 3));
        assert_abs("prep.lr_bgr", &lr.data, &lr_ref.data, PREP_TOL);
        let up = imresize(&lr_ref, scale as f64);
        assert_abs("prep.up_bgr (from the stored LR)", &up.data, &up_ref.data, PREP_TOL);
        assert_abs("prep.up_bgr (degrade)", &degrade(&hr, scale as f64).data, &up_ref.data, PREP_TOL);

        let device = Device::flex();
        let x = host(model_input(std::slice::from_ref(&up_ref), &device).expect("one 3-channel image"));
        let want = &f.get("in.x").data;
        let differing = x.iter().zip(want).filter(|(a, b)| a != b).count();
        eprintln!("  in.x from prep.up_bgr: {differing} of {} values differ", x.len());
        assert_eq!(differing, 0, "8-bit rounding and normalisation reproduce in.x exactly");
        let cond = host(in_size_tensor(&[scale as f32], &device));
        assert_eq!(cond, f.get("in.in_size").data, "in_size = scale / 64");
        assert_eq!(in_size(8.0), 0.125);
    }
}

fn assert_abs(name: &str, got: &[f32], want: &[f32], tol: f32) {
    assert_eq!(got.len(), want.len(), "{name}: length");
    let err = got.iter().zip(want).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
    eprintln!("  {name}: max abs err {err:.3e}");
    assert!(err <= tol, "{name}: max abs error {err:e} exceeds {tol:e}");
}

#[test]
fn output_mapping_clamps_rounds_and_swaps_to_bgr() {
    let device = Device::flex();
    let values = [-2.0f32, -1.0, 0.0, 1.0, 3.0, 0.5];
    let image = Tensor::<1>::from_floats(values, &device).reshape([1, 3, 1, 2]);
    let out = output_to_bgr_u8(image);
    // Pixel 0: R = −2 → 0, G = 0 → 127.5 → 128 (half to even), B = 3 → 255; pixel 1: R = −1, G = 1, B = 0.5.
    assert_eq!(out, vec![vec![255, 128, 0, 191, 255, 0]]);
}

/// The names and shapes of the released GCFSR(1024) and GCFSR_blind(512), read off by the same code.
#[test]
fn released_state_dicts_are_what_the_configuration_lists() {
    let text = std::fs::read_to_string(Path::new(FIXTURE_DIR).join("released_state_dicts.txt")).expect("listing");
    let mut sections: Vec<(String, BTreeMap<String, Vec<usize>>)> = Vec::new();
    for line in text.lines() {
        if let Some(title) = line.strip_prefix("# GCFSR") {
            sections.push((format!("GCFSR{title}"), BTreeMap::new()));
        } else if let (Some((name, shape)), Some(last)) = (line.split_once(' '), sections.last_mut()) {
            if !line.starts_with('#') {
                last.1.insert(name.to_string(), serde_json::from_str(shape).expect("shape list"));
            }
        }
    }
    assert_eq!(sections.len(), 2);
    for (title, shapes) in sections {
        let kind = if title.starts_with("GCFSR_blind") { GcfsrKind::Blind } else { GcfsrKind::Controllable };
        let config = GcfsrConfig::from_shapes(kind, &|n| shapes.get(n).cloned(), Path::new(&title)).expect("config");
        let keys: BTreeMap<String, Vec<usize>> = config.keys().into_iter().collect();
        assert_eq!(keys, shapes, "{title}: names and shapes");
        let count = |buffers: bool| -> usize {
            keys.iter()
                .filter(|(k, _)| k.starts_with("noises.") == buffers)
                .map(|(_, s)| s.iter().product::<usize>())
                .sum()
        };
        let (params, buffers) = (count(false), count(true));
        eprintln!(
            "{title}: out_size {}, F {}, {params} parameters, {buffers} buffer values",
            config.out_size, config.num_style_feat
        );
        assert!(title.contains(&format!("{} tensors, {params} parameters (+ {buffers} buffer", keys.len())), "{title}");
        let expect = if kind == GcfsrKind::Blind { 512 } else { 1024 };
        assert_eq!((config.out_size, config.num_style_feat), (expect, 512));
    }
}

/// A tiny configuration for unit tests: 32², F = 8.
fn small_config(kind: GcfsrKind) -> GcfsrConfig {
    GcfsrConfig { kind, out_size: 32, num_style_feat: 8, channels: BTreeMap::from([(4, 10), (8, 8), (16, 6), (32, 4)]) }
}

fn random_input(config: &GcfsrConfig, batch: usize, device: &Device) -> Tensor<4> {
    let s = config.out_size;
    Tensor::random([batch, 3, s, s], burn::tensor::Distribution::Uniform(-1.0, 1.0), device)
}

fn cond(config: &GcfsrConfig, batch: usize, device: &Device) -> Option<Tensor<2>> {
    (config.kind == GcfsrKind::Controllable).then(|| in_size_tensor(&vec![8.0; batch], device))
}

#[test]
fn export_round_trips_to_an_identical_network() {
    let device = Device::flex();
    let dir = tempfile::tempdir().unwrap();
    for kind in [GcfsrKind::Controllable, GcfsrKind::Blind] {
        let config = small_config(kind);
        let a = Gcfsr::random(&config, 11, &device).expect("random");
        let path = dir.path().join(format!("{}.safetensors", kind.as_str()));
        a.save(&path).expect("save");
        let b = Gcfsr::load(&path, &device).expect("load");
        assert_eq!(b.config, config);
        let (sa, sb) = (a.state_dict(), b.state_dict());
        assert_eq!(sa.tensors.keys().collect::<Vec<_>>(), sb.tensors.keys().collect::<Vec<_>>());
        for (name, t) in &sa.tensors {
            assert!((&t.shape, &t.data) == (&sb.tensors[name].shape, &sb.tensors[name].data), "{name}");
        }
        let x = random_input(&config, 2, &device);
        let run =
            |g: &Gcfsr| host(g.forward(x.clone(), cond(&config, 2, &device), &GcfsrNoise::Seeded(5)).unwrap().image);
        assert!(run(&a) == run(&b), "{}: identical forward after save → load", kind.as_str());
    }
    // The fixture's weights survive an export as well (exactly: f16 → f32 → f32).
    let f = Fixture::load(fixture_paths().remove(0));
    let g = f.model(&device);
    let path = dir.path().join("fixture_export.safetensors");
    g.save(&path).unwrap();
    let exported = Gcfsr::load_as(&path, f.kind, &device).unwrap().state_dict();
    for (name, t) in &f.weights.tensors {
        assert!(t.data == exported.tensors[name].data, "{name}");
    }
}

#[test]
fn random_initialisation_follows_gcfsr() {
    let config = small_config(GcfsrKind::Controllable);
    let g = Gcfsr::random(&config, 3, &Device::flex()).unwrap();
    let state = g.state_dict();
    assert_eq!(state.tensors.len(), config.keys().len());
    for (name, t) in &state.tensors {
        let all = |v: f32| t.data.iter().all(|x| *x == v);
        if name.ends_with("modulation.bias") || (name.starts_with("condition_scale") && name.ends_with(".bias")) {
            assert!(all(1.0), "{name} starts at 1");
        } else if name.ends_with(".bias") || name == "style_conv1.weight" || t.shape == [1] {
            assert!(all(0.0), "{name} starts at 0");
        } else {
            let n = t.data.len() as f32;
            let mean = t.data.iter().sum::<f32>() / n;
            let var = t.data.iter().map(|x| (x - mean).powi(2)).sum::<f32>() / n;
            if n >= 500.0 {
                assert!(mean.abs() < 0.2 && (var - 1.0).abs() < 0.25, "{name}: N(0, 1), got mean {mean}, var {var}");
            }
        }
    }
    let params: usize =
        config.keys().iter().filter(|(k, _)| !k.starts_with("noises.")).map(|(_, s)| s.iter().product::<usize>()).sum();
    assert_eq!(g.num_params(), params);
}

#[test]
fn seeded_noise_repeats_and_batch_samples_are_independent() {
    let device = Device::flex();
    for kind in [GcfsrKind::Controllable, GcfsrKind::Blind] {
        let config = small_config(kind);
        // GCFSR starts its noise strengths at 0; give them a value so that the noise shows.
        let mut weights = avatarback::ssg::gcfsr::init::random_weights(&config, 1);
        for (name, t) in &mut weights.tensors {
            if t.shape == [1] && name.starts_with("style_conv") {
                t.data = vec![0.5];
            }
        }
        let g = Gcfsr::from_weights(&weights, kind, Path::new("<test>"), &device).unwrap();
        let x1 = random_input(&config, 1, &device);
        let x2 = random_input(&config, 1, &device);
        let run = |x: Tensor<4>, b: usize, noise: &GcfsrNoise| g.forward(x, cond(&config, b, &device), noise).unwrap();
        let a = host(run(x1.clone(), 1, &GcfsrNoise::Seeded(9)).image);
        assert!(a == host(run(x1.clone(), 1, &GcfsrNoise::Seeded(9)).image), "the same seed gives the same image");
        assert!(a != host(run(x1.clone(), 1, &GcfsrNoise::Seeded(10)).image), "another seed gives another image");
        // Batch 2 with explicit noise = two batch-1 runs.
        let noise = avatarback::ssg::gcfsr::draw_noise(&config, 2, 4, &device);
        let half = |i: usize| GcfsrNoise::Explicit(noise.iter().map(|t| t.clone().narrow(0, i, 1)).collect());
        let both = run(Tensor::cat(vec![x1.clone(), x2.clone()], 0), 2, &GcfsrNoise::Explicit(noise.clone()));
        for (i, x) in [x1, x2].into_iter().enumerate() {
            let single = run(x, 1, &half(i));
            assert_close("batch sample", &host(both.image.clone().narrow(0, i, 1)), &host(single.image), 1e-6);
            assert_close("batch latent", &host(both.latent.clone().narrow(0, i, 1)), &host(single.latent), 1e-6);
        }
    }
}

#[test]
fn forward_rejects_arguments_that_do_not_fit() {
    let device = Device::flex();
    let c = small_config(GcfsrKind::Controllable);
    let g = Gcfsr::random(&c, 1, &device).unwrap();
    let x = random_input(&c, 1, &device);
    let seeded = GcfsrNoise::Seeded(0);
    let err = |r: Result<GcfsrOutput, GcfsrError>| r.expect_err("an error");
    assert_eq!(err(g.forward(x.clone(), None, &seeded)), GcfsrError::MissingInSize);
    let wrong = Tensor::<2>::zeros([1, 2], &device);
    assert!(matches!(err(g.forward(x.clone(), Some(wrong), &seeded)), GcfsrError::InSizeShape { .. }));
    let small = Tensor::<4>::zeros([1, 3, 16, 16], &device);
    assert!(matches!(err(g.forward(small, cond(&c, 1, &device), &seeded)), GcfsrError::InputShape { size: 32, .. }));
    let few = GcfsrNoise::Explicit(vec![Tensor::zeros([1, 1, 16, 16], &device)]);
    assert_eq!(err(g.forward(x.clone(), cond(&c, 1, &device), &few)), GcfsrError::NoiseCount { got: 1, want: 3 });
    let mut noise = avatarback::ssg::gcfsr::draw_noise(&c, 1, 0, &device);
    noise[2] = Tensor::zeros([1, 1, 16, 16], &device);
    let bad = g.forward(x.clone(), cond(&c, 1, &device), &GcfsrNoise::Explicit(noise));
    assert!(matches!(err(bad), GcfsrError::NoiseShape { index: 2, size: 32, .. }));
    let blind = Gcfsr::random(&small_config(GcfsrKind::Blind), 1, &device).unwrap();
    assert_eq!(err(blind.forward(x, cond(&c, 1, &device), &seeded)), GcfsrError::UnexpectedInSize);
}

/// Writes `tensors` (f32) and `metadata` as a safetensors file.
fn write_weights(path: &Path, tensors: &BTreeMap<String, HostTensor>, metadata: &[(&str, &str)]) {
    let views: Vec<(String, safetensors::tensor::TensorView)> = tensors
        .iter()
        .map(|(k, t)| {
            let v = safetensors::tensor::TensorView::new(
                safetensors::Dtype::F32,
                t.shape.clone(),
                bytemuck::cast_slice(&t.data),
            )
            .unwrap();
            (k.clone(), v)
        })
        .collect();
    let meta = metadata.iter().map(|(k, v)| (k.to_string(), v.to_string())).collect();
    std::fs::write(path, safetensors::serialize(views, Some(meta)).unwrap()).unwrap();
}

/// The [`InputError`] in a load failure, checked to name `path` and to mention `needle`.
fn assert_input_error(result: anyhow::Result<Gcfsr>, path: &Path, needle: &str) {
    let err = result.expect_err("loading fails");
    let input = err.chain().find_map(|e| e.downcast_ref::<InputError>()).unwrap_or_else(|| panic!("{err:#}"));
    assert_eq!(input.path, path, "{err:#}");
    assert!(input.msg.contains(needle), "{err:#} should mention {needle}");
    assert!(err.to_string().contains(&path.display().to_string()));
}

#[test]
fn bad_weight_files_are_errors_naming_the_file() {
    let device = Device::flex();
    let f = Fixture::load(fixture_paths().remove(0));
    let dir = tempfile::tempdir().unwrap();
    let meta = [("kind", f.kind.as_str())];
    let variant = |name: &str, edit: &dyn Fn(&mut BTreeMap<String, HostTensor>), meta: &[(&str, &str)]| {
        let mut tensors = f.weights.tensors.clone();
        edit(&mut tensors);
        let path = dir.path().join(name);
        write_weights(&path, &tensors, meta);
        path
    };
    let p = variant("missing.safetensors", &|t| drop(t.remove("style_convs.1.activate.bias")), &meta);
    assert_input_error(Gcfsr::load(&p, &device), &p, "missing tensor style_convs.1.activate.bias");
    let p = variant("missing_arch.safetensors", &|t| drop(t.remove("final_linear.weight")), &meta);
    assert_input_error(Gcfsr::load(&p, &device), &p, "final_linear.weight");
    let p = variant(
        "shape.safetensors",
        &|t| {
            let w = t.get_mut("to_rgbs.0.modulated_conv.modulation.weight").unwrap();
            w.shape = vec![w.shape[1], w.shape[0]];
        },
        &meta,
    );
    assert_input_error(Gcfsr::load(&p, &device), &p, "to_rgbs.0.modulated_conv.modulation.weight has shape");
    let p = variant(
        "extra.safetensors",
        &|t| drop(t.insert("style_convs.9.weight".into(), HostTensor { shape: vec![1], data: vec![0.0] })),
        &meta,
    );
    assert_input_error(Gcfsr::load(&p, &device), &p, "unexpected tensor style_convs.9.weight");
    let p = variant("no_kind.safetensors", &|_| {}, &[]);
    assert_input_error(Gcfsr::load(&p, &device), &p, "kind");
    let other = if f.kind == GcfsrKind::Blind { GcfsrKind::Controllable } else { GcfsrKind::Blind };
    let p = variant("kind.safetensors", &|_| {}, &meta);
    assert_input_error(Gcfsr::load_as(&p, other, &device), &p, "not a");
    let p = dir.path().join("garbage.safetensors");
    std::fs::write(&p, b"not a safetensors file").unwrap();
    assert_input_error(Gcfsr::load(&p, &device), &p, "safetensors");
    assert!(Gcfsr::load_as(&variant("ok.safetensors", &|_| {}, &[]), f.kind, &device).is_ok());
}

fn python3() -> Option<&'static str> {
    let ok = Command::new("python3").args(["-c", "import zipfile, pickle"]).output().map(|o| o.status.success());
    ok.unwrap_or(false).then_some("python3")
}

/// Writes a PyTorch zip-format checkpoint without torch: stand-in `torch` modules make the pickle reference the
/// same globals torch.save writes (`torch._utils._rebuild_tensor_v2`, `torch.FloatStorage`, `torch.HalfStorage`,
/// `collections.OrderedDict`), with the storages as persistent ids. Biases are stored as float16 (exact at
/// GCFSR's initialisation), `final_linear.weight` as a transposed (non-contiguous) view, and the noise buffers as
/// views at offsets into one shared storage. Modes: `controllable` ({'params': zeros, 'params_ema': 'module.'
/// names}), `blind` (a plain state_dict) and `evil` (a pickle that calls os.system).
const MAKE_PTH: &str = r#"
import collections, json, pickle, struct, sys, types, zipfile
src, dst, mode = sys.argv[1:4]
torch = types.ModuleType('torch'); tu = types.ModuleType('torch._utils')
def _rebuild_tensor_v2(*args): raise RuntimeError('stand-in only')
_rebuild_tensor_v2.__module__ = 'torch._utils'; tu._rebuild_tensor_v2 = _rebuild_tensor_v2
def storage_class(name):
    c = type(name, (), {}); c.__module__ = 'torch'; setattr(torch, name, c); return c
Float, Half = storage_class('FloatStorage'), storage_class('HalfStorage')
torch._utils = tu; sys.modules['torch'] = torch; sys.modules['torch._utils'] = tu
raw = open(src, 'rb').read(); n = struct.unpack('<Q', raw[:8])[0]
header = json.loads(raw[8:8 + n]); header.pop('__metadata__', None); body = raw[8 + n:]
storages = []
class Storage:
    def __init__(self, cls, data, numel):
        self.cls, self.data, self.numel, self.key = cls, data, numel, str(len(storages)); storages.append(self)
class T:
    def __init__(self, st, off, size, stride): self.args = (st, off, tuple(size), tuple(stride), False, collections.OrderedDict())
    def __reduce__(self): return (_rebuild_tensor_v2, self.args)
def strides(shape):
    out, acc = [], 1
    for s in reversed(shape): out.insert(0, acc); acc *= s
    return out
def values(name):
    a, b = header[name]['data_offsets']; return list(struct.unpack(f'<{(b - a) // 4}f', body[a:b]))
state, shared, shared_vals = collections.OrderedDict(), [], []
for name in sorted(header):
    v, shape = values(name), header[name]['shape']
    if name.endswith('.bias'):
        state[name] = T(Storage(Half, struct.pack(f'<{len(v)}e', *v), len(v)), 0, shape, strides(shape))
    elif name == 'final_linear.weight':
        r, c = shape; tr = [v[i * c + j] for j in range(c) for i in range(r)]
        state[name] = T(Storage(Float, struct.pack(f'<{len(tr)}f', *tr), len(tr)), 0, shape, (1, r))
    elif name.startswith('noises.'):
        shared.append((name, len(shared_vals), shape)); shared_vals += v
    else:
        state[name] = T(Storage(Float, struct.pack(f'<{len(v)}f', *v), len(v)), 0, shape, strides(shape))
if shared:
    st = Storage(Float, struct.pack(f'<{len(shared_vals)}f', *shared_vals), len(shared_vals))
    for name, off, shape in shared: state[name] = T(st, off, shape, strides(shape))
if mode == 'controllable':
    zeros = collections.OrderedDict()
    for name, t in state.items():
        size = t.args[2]; k = 1
        for s in size: k *= s
        zeros[name] = T(Storage(Float, bytes(4 * k), k), 0, size, strides(list(size)))
    top = {'params': zeros, 'params_ema': collections.OrderedDict(('module.' + k, t) for k, t in state.items())}
else:
    top = state
class P(pickle.Pickler):
    def persistent_id(self, obj):
        return ('storage', obj.cls, obj.key, 'cpu', obj.numel) if isinstance(obj, Storage) else None
import io
buf = io.BytesIO()
if mode == 'evil':
    buf.write(b'\x80\x02cos\nsystem\nX\x04\x00\x00\x00trueq\x00\x85R.')
else:
    P(buf, protocol=2).dump(top)
with zipfile.ZipFile(dst, 'w') as z:
    z.writestr('archive/data.pkl', buf.getvalue()); z.writestr('archive/byteorder', 'little'); z.writestr('archive/version', '3\n')
    for st in storages: z.writestr(f'archive/data/{st.key}', st.data)
"#;

#[test]
fn converter_reads_a_synthetic_checkpoint_without_torch() {
    let Some(python) = python3() else {
        eprintln!("skipping: python3 is not available");
        return;
    };
    let device = Device::flex();
    let dir = tempfile::tempdir().unwrap();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/convert_gcfsr.py");
    let run = |args: &[&str]| Command::new(python).args(args).output().expect("python3 runs");
    for kind in [GcfsrKind::Controllable, GcfsrKind::Blind] {
        let config = small_config(kind);
        let model = Gcfsr::random(&config, 21, &device).unwrap();
        let original = dir.path().join(format!("{}_original.safetensors", kind.as_str()));
        model.save(&original).unwrap();
        let pth = dir.path().join(format!("{}.pth", kind.as_str()));
        let out = run(&["-c", MAKE_PTH, original.to_str().unwrap(), pth.to_str().unwrap(), kind.as_str()]);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let converted = dir.path().join(format!("{}.safetensors", kind.as_str()));
        let args =
            [script.to_str().unwrap(), "--kind", kind.as_str(), pth.to_str().unwrap(), converted.to_str().unwrap()];
        let out = run(&args);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        eprintln!("{}", String::from_utf8_lossy(&out.stdout).trim());

        let loaded = Gcfsr::load(&converted, &device).expect("the converted file loads strictly");
        assert_eq!(loaded.config, config);
        let (a, b) = (model.state_dict(), loaded.state_dict());
        for (name, t) in &a.tensors {
            assert!(t.data == b.tensors[name].data, "{name}");
        }
        let meta = WeightMap::load(&converted).unwrap().metadata;
        assert_eq!(meta["out_size"], "32");
        assert_eq!(meta["num_style_feat"], "8");
        assert_eq!(meta["source"], format!("{}.pth", kind.as_str()));
        assert!(meta["source_sha256"].len() == 64 && meta["source_sha256"].chars().all(|c| c.is_ascii_hexdigit()));
        let x = random_input(&config, 1, &device);
        let fwd =
            |g: &Gcfsr| host(g.forward(x.clone(), cond(&config, 1, &device), &GcfsrNoise::Seeded(2)).unwrap().image);
        assert!(fwd(&model) == fwd(&loaded), "identical forward after conversion");
    }
    let evil = dir.path().join("evil.pth");
    let original = dir.path().join("blind_original.safetensors");
    let out = run(&["-c", MAKE_PTH, original.to_str().unwrap(), evil.to_str().unwrap(), "evil"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let out = run(&[script.to_str().unwrap(), "--kind", "blind", evil.to_str().unwrap(), "/dev/null"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("refusing to load os.system"), "{stderr}");
    // The controllable checkpoint's top level is not a state_dict: converting it as blind is an error with a hint.
    let pth = dir.path().join("controllable.pth");
    let out = run(&[script.to_str().unwrap(), "--kind", "blind", pth.to_str().unwrap(), "/dev/null"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--key params_ema"));
}

/// Timing of one forward and one forward + backward (all parameters and the input) on flex, at the fixture's
/// tiny configuration and at a 128² one. Run with `cargo test --release --test gcfsr -- --ignored --nocapture`.
#[test]
#[ignore]
fn bench_forward_and_backward() {
    let device = Device::flex();
    let ad = device.clone().autodiff();
    let fixture = Fixture::load(fixture_paths().remove(0));
    let medium = GcfsrConfig {
        kind: GcfsrKind::Controllable,
        out_size: 128,
        num_style_feat: 64,
        channels: BTreeMap::from([(4, 64), (8, 64), (16, 64), (32, 64), (64, 32), (128, 16)]),
    };
    let tiny: &dyn Fn(&Device) -> Gcfsr = &|d| fixture.model(d);
    let mid: &dyn Fn(&Device) -> Gcfsr = &|d| Gcfsr::random(&medium, 0, d).unwrap();
    for (label, build) in [("tiny 64² (fixture)", tiny), ("128², widths 64…16, F 64", mid)] {
        let (g, ga) = (build(&device), build(&ad));
        let config = g.config.clone();
        let x = random_input(&config, 1, &device);
        let fwd = time_it(&|| {
            let out = g.forward(x.clone(), cond(&config, 1, &device), &GcfsrNoise::Seeded(0)).unwrap();
            host(out.image);
        });
        let bwd = time_it(&|| {
            let xa = Tensor::<4>::from_data(x.to_data(), &ad).require_grad();
            let out = ga.forward(xa.clone(), cond(&config, 1, &ad), &GcfsrNoise::Seeded(0)).unwrap();
            let grads = out.image.sum().backward();
            host(xa.grad(&grads).unwrap());
        });
        eprintln!(
            "bench GCFSR {label}: {} params, forward {:.1} ms, forward+backward {:.1} ms (flex, batch 1)",
            g.num_params(),
            fwd * 1e3,
            bwd * 1e3
        );
    }
}

/// Seconds per call of `f`, averaged over 3 calls after one warm-up.
fn time_it(f: &dyn Fn()) -> f64 {
    f();
    let reps = 3;
    let t0 = std::time::Instant::now();
    for _ in 0..reps {
        f();
    }
    t0.elapsed().as_secs_f64() / reps as f64
}
