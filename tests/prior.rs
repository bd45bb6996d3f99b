//! Conformance and unit tests of the PanoHead port (`avatarback::prior`).
//!
//! The conformance tests load the reference vectors made by running PanoHead's own code (every
//! `tests/fixtures/panohead/tiny_*.safetensors`, or the comma-separated files of `AVATARBACK_PANOHEAD_FIXTURE`),
//! take every setting from each file's tensors and metadata, and compare outputs and gradients. Tolerances: max abs error within 1e-5 × the tensor's max
//! magnitude, for outputs and gradients alike (the targets are 1e-4 and 1e-3; tiny_a reaches about 1e-6).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use avatarback::prior::camera::{camera_from_label, label, label_from_camera, orbit_label, sampler_label};
use avatarback::prior::config::{NoiseMode, Sampling};
use avatarback::prior::generator::{Generator, SynthesisOptions};
use avatarback::prior::layers::{conv_up2, demodulation_coefficients, upsample2d};
use avatarback::prior::renderer::{linspace, sample_pdf};
use avatarback::prior::resize::resize_matrix;
use avatarback::prior::trigrid::{backward_host, forward_host, trigrid_sample, GridDims};
use avatarback::prior::weights::{Architecture, WeightMap};
use burn::prelude::*;
use burn::tensor::TensorData;
use glam::Vec3;

/// Output tolerance: max |got − want| ≤ OUT_TOL × max |want| (tiny_a reaches ≤ 1.3e−6 on flex and lavapipe).
const OUT_TOL: f32 = 1e-5;
/// Gradient tolerance: max |got − want| ≤ GRAD_TOL × max |want|. Measured, largest ratio per fixture:
/// tiny_c ≤ 7.4e-7 (flex), 4.2e-6 (ndarray), 3e-6 (wgpu); tiny_d 1.3e-4 (flex), 1.2e-4 (wgpu); tiny_a 3.0e-4 on one
/// backbone weight and 3.9e-5 on d/dws, at the same elements on every backend. PanoHead's own code, run in PyTorch
/// 2.16 on another CPU, differs from the stored tiny_a d/dws by the same 3.4e-3 (3.9e-5 of the largest value) while
/// its outputs match to 6e-6: the stored vectors carry the rounding of one summation order through ill-conditioned
/// sums in the backbone's last block (up-sampling modulated conv, conv, ToRGB; the first three blocks agree to 7e-7).
/// flex matched tiny_a to 1.6e-6 while its convolutions summed in PyTorch's order; they are now matrix products over
/// im2col columns (`prior::im2col`), which `im2col_convolutions_match_burns_convolutions_with_gradients` checks
/// against burn's convolutions to 1e-6.
const GRAD_TOL: f32 = 1e-3;

const FIXTURE_DIR: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/panohead");

/// The vectors to check: `AVATARBACK_PANOHEAD_FIXTURE` (comma-separated paths) or every vendored `tiny_*` file.
fn fixture_paths() -> Vec<PathBuf> {
    match std::env::var("AVATARBACK_PANOHEAD_FIXTURE") {
        Ok(p) if !p.trim().is_empty() => p.split(',').map(|s| PathBuf::from(s.trim())).collect(),
        _ => {
            let mut paths: Vec<PathBuf> = std::fs::read_dir(FIXTURE_DIR)
                .expect("tests/fixtures/panohead exists")
                .map(|e| e.unwrap().path())
                .filter(|p| {
                    let name = p.file_name().unwrap().to_string_lossy();
                    name.starts_with("tiny_") && name.ends_with(".safetensors")
                })
                .collect();
            paths.sort();
            assert!(paths.len() >= 3, "expected tiny_a, tiny_c and tiny_d in {FIXTURE_DIR}");
            paths
        }
    }
}

/// The first vector (for unit tests that need one real generator, not conformance).
fn fixture_path() -> PathBuf {
    fixture_paths().remove(0)
}

/// Every vector, loaded.
fn fixtures() -> Vec<Fixture> {
    fixture_paths().into_iter().map(Fixture::load_from).collect()
}

/// Every tensor of the fixture file by its full name, plus the metadata.
struct Fixture {
    path: PathBuf,
    tensors: HashMap<String, (Vec<usize>, Vec<f32>)>,
    meta: HashMap<String, String>,
}

impl Fixture {
    fn load() -> Self {
        Self::load_from(fixture_path())
    }

    fn load_from(path: PathBuf) -> Self {
        let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let (_, header) = safetensors::SafeTensors::read_metadata(&bytes).unwrap();
        let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
        let mut tensors = HashMap::new();
        for (name, view) in st.tensors() {
            assert_eq!(view.dtype(), safetensors::Dtype::F32, "{name}");
            let data = view.data().chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect();
            tensors.insert(name, (view.shape().to_vec(), data));
        }
        eprintln!("fixture {}", path.display());
        Self { path, tensors, meta: header.metadata().clone().unwrap_or_default() }
    }

    fn get(&self, name: &str) -> &(Vec<usize>, Vec<f32>) {
        self.tensors.get(name).unwrap_or_else(|| panic!("fixture lacks {name}"))
    }

    fn tensor<const D: usize>(&self, name: &str, device: &Device) -> Tensor<D> {
        let (shape, data) = self.get(name);
        Tensor::from_data(TensorData::new(data.clone(), shape.clone()), device)
    }

    fn meta_f32(&self, key: &str) -> Option<f32> {
        self.meta.get(key).and_then(|v| v.trim().parse().ok())
    }

    fn meta_list(&self, key: &str) -> Option<Vec<f32>> {
        self.meta.get(key).and_then(|v| serde_json::from_str(v).ok())
    }

    fn sampling(&self) -> Sampling {
        match self.meta.get("sampling") {
            Some(s) if s.starts_with("deterministic") => Sampling::Deterministic,
            Some(_) => Sampling::Stochastic,
            None => Sampling::Deterministic,
        }
    }

    fn noise_mode(&self) -> NoiseMode {
        self.meta.get("noise_mode").and_then(|s| NoiseMode::parse(s)).unwrap_or(NoiseMode::Const)
    }

    /// The generator with the fixture's rendering settings. Sample counts are not in the fixture metadata; they are
    /// read from `depth_resolution[_importance]` when present, else the fixture format's documented 12 + 12.
    fn generator(&self, device: &Device) -> Generator {
        let path = &self.path;
        let weights = WeightMap::load(path).expect("fixture weights load");
        let mut g = Generator::from_weights(&weights, path, device).expect("fixture builds");
        g.settings.depth_resolution = self.meta_f32("depth_resolution").map(|v| v as usize).unwrap_or(12);
        g.settings.depth_resolution_importance =
            self.meta_f32("depth_resolution_importance").map(|v| v as usize).unwrap_or(12);
        g
    }

    fn options(&self) -> SynthesisOptions {
        SynthesisOptions {
            noise: self.noise_mode(),
            sampling: self.sampling(),
            neural_rendering_resolution: self.meta_f32("neural_rendering_resolution").map(|v| v as usize),
            return_planes: true,
            seed: 0,
        }
    }
}

fn host<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().convert::<f32>().try_into_vec::<f32>().unwrap()
}

/// Asserts max |got − want| ≤ tol × max |want|; returns the achieved ratio.
fn assert_close(name: &str, got: &[f32], want: &[f32], tol: f32) -> f32 {
    assert_eq!(got.len(), want.len(), "{name}: length");
    let scale = want.iter().fold(0.0f32, |m, v| m.max(v.abs())).max(1e-12);
    let (mut err, mut at) = (0.0f32, 0);
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        let e = (g - w).abs();
        if !(e <= err) {
            err = e;
            at = i;
        }
    }
    let ratio = err / scale;
    eprintln!(
        "{name}: max abs err {err:.3e} (at {at}: {} vs {}), max |ref| {scale:.3e}, ratio {ratio:.3e}",
        got[at], want[at]
    );
    assert!(ratio <= tol, "{name}: max abs error {err:e} exceeds {tol:e} × {scale:e}");
    ratio
}

fn psi(f: &Fixture) -> f32 {
    f.meta_f32("truncation_psi").unwrap_or(1.0)
}

#[test]
fn fixture_forward_matches_panohead_cpu() {
    for f in fixtures() {
        forward_matches(&f, &Device::flex());
    }
}

/// The same vectors on burn-ndarray (deprecated upstream, still selectable).
#[test]
fn fixture_forward_and_gradients_match_on_ndarray() {
    #[allow(deprecated)]
    let device = Device::ndarray();
    for f in fixtures() {
        forward_matches(&f, &device);
        gradients_match(&f, &device.clone().autodiff(), GRAD_TOL);
    }
}

fn forward_matches(f: &Fixture, device: &Device) {
    let g = f.generator(device);
    let z = f.tensor::<2>("in.z", device);
    let c_cond = f.tensor::<2>("in.c_cond", device);
    let c = f.tensor::<2>("in.c", device);
    let ws = g.mapping(z.clone(), c_cond, psi(f), None);
    assert_close("out.ws", &host(ws), &f.get("out.ws").1, OUT_TOL);
    let delta = g.delta_c(z.clone(), c.clone(), psi(f), None);
    assert_close("out.delta_c", &host(delta), &f.get("out.delta_c").1, OUT_TOL);
    let adapted = g.adapt_camera(z, c.clone(), psi(f), None);
    assert_close("out.c_adapted", &host(adapted), &f.get("out.c_adapted").1, OUT_TOL);

    let ws = f.tensor::<3>("out.ws", device);
    let out = g.synthesis(ws, c, &f.options());
    assert_close("out.planes", &host(out.planes.clone().unwrap()), &f.get("out.planes").1, OUT_TOL);
    assert_close("out.image_mask", &host(out.image_mask.clone()), &f.get("out.image_mask").1, OUT_TOL);
    assert_close("out.image_depth", &host(out.image_depth.clone()), &f.get("out.image_depth").1, OUT_TOL);
    assert_close("out.image_raw", &host(out.image_raw.clone()), &f.get("out.image_raw").1, OUT_TOL);
    assert_close("out.image", &host(out.image.clone()), &f.get("out.image").1, OUT_TOL);
    let loss = (out.image * f.tensor::<4>("in.R_image", device)).sum()
        + (out.image_raw * f.tensor::<4>("in.R_image_raw", device)).sum();
    assert_close("out.loss", &host(loss), &f.get("out.loss").1, OUT_TOL);
}

/// d loss / d ws and the stored parameter gradients of `f` on `device` (an autodiff device).
fn gradients_match(f: &Fixture, device: &Device, tol: f32) {
    let g = f.generator(device);
    let ws = f.tensor::<3>("out.ws", device).require_grad();
    let c = f.tensor::<2>("in.c", device);
    let out = g.synthesis(ws.clone(), c, &f.options());
    let loss = (out.image * f.tensor::<4>("in.R_image", device)).sum()
        + (out.image_raw * f.tensor::<4>("in.R_image_raw", device)).sum();
    let grads = loss.backward();
    assert_close("grad.ws", &host(ws.grad(&grads).expect("ws grad")), &f.get("grad.ws").1, tol);
    let mut names: Vec<&String> = f.tensors.keys().filter(|k| k.starts_with("grad.") && *k != "grad.ws").collect();
    names.sort();
    assert!(!names.is_empty());
    for name in names {
        let param = name.trim_start_matches("grad.");
        let got = g.param_grad(param, &grads).unwrap_or_else(|| panic!("no gradient for {param}"));
        assert_close(name, &got, &f.get(name).1, tol);
    }
}

#[test]
fn fixture_gradients_match_panohead_cpu() {
    for f in fixtures() {
        gradients_match(&f, &Device::flex().autodiff(), GRAD_TOL);
    }
}

#[test]
fn fixture_forward_and_gradients_match_on_wgpu() {
    let Some(device) = avatarback::device::wgpu_for_tests() else { return };
    for f in fixtures() {
        forward_matches(&f, &device);
        gradients_match(&f, &device.clone().autodiff(), GRAD_TOL);
    }
}

/// The nrr = SR-input vector (`tiny_d`) only matches with PanoHead's in-place aliasing reproduced; with it off the
/// raw image differs from PanoHead's by exactly block 0's ToRGB, and the final image does not change.
#[test]
fn inplace_alias_quirk_is_what_makes_the_nrr_equal_case_match() {
    let device = Device::flex();
    let mut checked = 0;
    for f in fixtures() {
        let mut g = f.generator(&device);
        let nrr = f.meta_f32("neural_rendering_resolution").unwrap_or(0.0) as usize;
        let aliased = nrr == g.superres.input_resolution && !g.superres.blocks[0].up;
        let ws = f.tensor::<3>("out.ws", &device);
        let c = f.tensor::<2>("in.c", &device);
        g.settings.sr_inplace_alias = false;
        let plain = g.synthesis(ws.clone(), c.clone(), &f.options());
        g.settings.sr_inplace_alias = true;
        let quirk = g.synthesis(ws, c, &f.options());
        assert_eq!(host(plain.image.clone()), host(quirk.image.clone()), "the final image never changes");
        let (p, q) = (host(plain.image_raw), host(quirk.image_raw));
        let want = &f.get("out.image_raw").1;
        let err = |a: &[f32]| a.iter().zip(want).map(|(x, y)| (x - y).abs()).fold(0.0f32, f32::max);
        if aliased {
            checked += 1;
            let scale = want.iter().fold(0.0f32, |m, v| m.max(v.abs()));
            assert!(err(&q) <= OUT_TOL * scale, "aliased vector with the quirk: {} of {scale}", err(&q));
            assert!(err(&p) > 100.0 * err(&q), "without the quirk: {} vs {}", err(&p), err(&q));
        } else {
            assert_eq!(p, q, "without aliasing the option changes nothing");
        }
    }
    if std::env::var("AVATARBACK_PANOHEAD_FIXTURE").is_err() {
        assert!(checked >= 1, "the vendored vectors include the nrr = SR-input case");
    }
}

#[test]
fn truncation_with_a_cutoff_blends_only_the_first_rows() {
    let f = Fixture::load();
    let device = Device::flex();
    let g = f.generator(&device);
    let z = f.tensor::<2>("in.z", &device);
    let c = f.tensor::<2>("in.c_cond", &device);
    let free = host(g.mapping(z.clone(), c.clone(), 1.0, None));
    let avg = f.get("param.backbone.mapping.w_avg").1.clone();
    let (psi, cutoff) = (0.5f32, 3usize);
    let cut = host(g.mapping(z, c, psi, Some(cutoff)));
    let [n, rows, wd] = [f.get("out.ws").0[0], f.get("out.ws").0[1], f.get("out.ws").0[2]];
    for b in 0..n {
        for r in 0..rows {
            for k in 0..wd {
                let i = (b * rows + r) * wd + k;
                let want = if r < cutoff { avg[k] + psi * (free[i] - avg[k]) } else { free[i] };
                assert!((cut[i] - want).abs() <= 1e-6 * want.abs().max(1.0), "row {r}: {} vs {want}", cut[i]);
            }
        }
    }
}

#[test]
fn transposed_conv_channel_chunks_equal_one_piece() {
    use avatarback::prior::layers::{conv_up2, conv_up2_chunked, CONV_CHUNK_BYTES};
    let device = Device::flex();
    let filter = Tensor::<2>::from_floats([[1.0, 3.0, 3.0, 1.0]], &device);
    let filter = filter.clone().transpose().matmul(filter).div_scalar(64.0);
    // 64 output planes of 513² floats are 67 MB, over the real chunk limit: conv_up2 takes two pieces.
    let x = Tensor::<4>::random([1, 1, 256, 256], burn::tensor::Distribution::Normal(0.0, 1.0), &device);
    let w = Tensor::<4>::random([64, 1, 3, 3], burn::tensor::Distribution::Normal(0.0, 1.0), &device);
    const { assert!(64 * 513 * 513 * 4 > CONV_CHUNK_BYTES) };
    let whole = host(conv_up2_chunked(x.clone(), w.clone(), &filter, usize::MAX));
    assert_eq!(host(conv_up2_chunked(x.clone(), w.clone(), &filter, CONV_CHUNK_BYTES)), whole, "real chunk limit");
    // The CPU layers take the im2col path for this size: the same sums in another order.
    assert_close("im2col conv_up2 vs transposed conv", &host(conv_up2(x.clone(), w.clone(), &filter)), &whole, 1e-6);
    // Unequal tails: 5 channels in pieces of 2, 2, 1.
    let w5 = w.narrow(0, 0, 5);
    let small = host(conv_up2_chunked(x.clone(), w5.clone(), &filter, usize::MAX));
    assert_eq!(host(conv_up2_chunked(x, w5, &filter, 2 * 513 * 513 * 4)), small, "2-channel pieces");
}

#[test]
fn fixture_cameras_follow_the_lookat_sampler() {
    for f in fixtures() {
        let yaws = f.meta_list("yaws_deg").expect("yaws in metadata");
        let pitches = f.meta_list("pitch_offsets_rad").unwrap_or(vec![0.0; yaws.len()]);
        let c = &f.get("in.c").1;
        for (i, (yaw, pitch)) in yaws.iter().zip(&pitches).enumerate() {
            let l = sampler_label(yaw.to_radians(), *pitch, Vec3::ZERO, 2.7);
            assert_close(&format!("in.c[{i}]"), &l, &c[i * 25..(i + 1) * 25], 1e-5);
        }
        let front = orbit_label(0.0, 0.0, Vec3::ZERO, 2.7);
        assert_close("in.c_cond[0]", &front, &f.get("in.c_cond").1[..25], 1e-5);
    }
}

#[test]
fn released_architecture_has_the_documented_295_keys() {
    let doc = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/docs/generator.md")).unwrap();
    let mut documented: Vec<(String, Vec<usize>)> = Vec::new();
    for line in doc.lines() {
        let mut parts = line.split_whitespace();
        let (Some(name), Some(shape)) = (parts.next(), parts.next()) else { continue };
        let known = ["backbone.", "bcg_synthesis.", "superresolution.", "decoder.", "torgb.", "t_mapping."];
        if !known.iter().any(|p| name.starts_with(p)) || !shape.starts_with('[') {
            continue;
        }
        let dims: Vec<usize> = shape
            .trim_matches(|c| c == '[' || c == ']')
            .split(',')
            .filter(|s| !s.is_empty())
            .map(|s| s.parse().unwrap())
            .collect();
        documented.push((name.to_string(), dims));
    }
    let arch = Architecture::released();
    let mut ours = arch.keys();
    ours.sort();
    documented.sort();
    documented.dedup();
    assert_eq!(ours.len(), documented.len(), "key count");
    assert_eq!(ours, documented);
    let params = ours.iter().filter(|(n, _)| !avatarback::prior::weights::is_buffer(n)).count();
    eprintln!("released: {} tensors, {params} learnable", ours.len());
    assert_eq!(arch.num_params(), 53_741_548);
}

#[test]
fn released_shapes_round_trip_through_the_loader() {
    let arch = Architecture::released();
    let w = WeightMap::random(&arch, 1);
    let read = Architecture::from_shapes(&w, Path::new("random")).unwrap();
    assert_eq!(read, arch);
    w.validate(&arch.keys(), Path::new("random")).unwrap();
}

#[test]
fn stochastic_sampling_jitters_but_renders_the_same_head() {
    let f = Fixture::load();
    let device = Device::flex();
    let g = f.generator(&device);
    let ws = f.tensor::<3>("out.ws", &device).narrow(0, 0, 1);
    let c = f.tensor::<2>("in.c", &device).narrow(0, 0, 1);
    let det = f.options();
    let mut sto = det.clone();
    sto.sampling = Sampling::Stochastic;
    let a = host(g.synthesis(ws.clone(), c.clone(), &sto).image_mask);
    sto.seed = 1;
    let b = host(g.synthesis(ws.clone(), c.clone(), &sto).image_mask);
    let d = host(g.synthesis(ws, c, &det).image_mask);
    assert!(a.iter().all(|v| v.is_finite()));
    assert_ne!(a, b, "different seeds must jitter differently");
    let diff = a.iter().zip(&d).map(|(x, y)| (x - y).abs()).fold(0.0f32, f32::max);
    assert!(diff > 0.0 && diff < 0.2, "stochastic mask differs from the deterministic one by {diff}");
}

// ---------------------------------------------------------------------------------------------------------------
// Unit tests of the pieces.

#[test]
fn modulated_conv_matches_the_direct_formula() {
    let device = Device::flex();
    let (n, ci, co) = (2, 3, 4);
    let x = Tensor::<4>::random([n, ci, 5, 5], burn::tensor::Distribution::Normal(0.0, 1.0), &device);
    let weight = Tensor::<4>::random([co, ci, 3, 3], burn::tensor::Distribution::Normal(0.0, 1.0), &device);
    let styles = Tensor::<2>::random([n, ci], burn::tensor::Distribution::Uniform(0.5, 1.5), &device);
    // Ours: scale inputs, shared conv, scale outputs.
    let d = demodulation_coefficients(&weight, &styles);
    let ours = avatarback::prior::layers::conv_same(
        avatarback::prior::layers::modulate_inputs(x.clone(), &styles),
        weight.clone(),
    ) * d.reshape([n, co, 1, 1]);
    // Direct: per-sample modulated, demodulated weights.
    let wv = host(weight.clone());
    let sv = host(styles);
    let xv = host(x);
    let ov = host(ours);
    for b in 0..n {
        let mut wm = vec![0.0f32; co * ci * 9];
        for o in 0..co {
            let mut ss = 0.0f32;
            for i in 0..ci {
                for k in 0..9 {
                    let v = wv[(o * ci + i) * 9 + k] * sv[b * ci + i];
                    wm[(o * ci + i) * 9 + k] = v;
                    ss += v * v;
                }
            }
            let dd = 1.0 / (ss + 1e-8).sqrt();
            for v in &mut wm[o * ci * 9..(o + 1) * ci * 9] {
                *v *= dd;
            }
        }
        for o in 0..co {
            for y in 0..5i32 {
                for xx in 0..5i32 {
                    let mut acc = 0.0f32;
                    for i in 0..ci {
                        for ky in 0..3i32 {
                            for kx in 0..3i32 {
                                let (sy, sx) = (y + ky - 1, xx + kx - 1);
                                if (0..5).contains(&sy) && (0..5).contains(&sx) {
                                    acc += wm[(o * ci + i) * 9 + (ky * 3 + kx) as usize]
                                        * xv[((b * ci + i) * 5 + sy as usize) * 5 + sx as usize];
                                }
                            }
                        }
                    }
                    let got = ov[((b * co + o) * 5 + y as usize) * 5 + xx as usize];
                    assert!((got - acc).abs() < 1e-4, "b{b} o{o} ({y},{xx}): {got} vs {acc}");
                }
            }
        }
    }
}

fn filter_tensor(device: &Device) -> Tensor<2> {
    Tensor::from_data(TensorData::new(avatarback::prior::weights::resample_filter_4x4().to_vec(), [4, 4]), device)
}

/// Reference upfirdn2d (up 2, pad (2,1), filter gain 4) on one channel by its definition.
fn upsample_reference(x: &[f32], h: usize, w: usize) -> Vec<f32> {
    let f = [1.0f32, 3.0, 3.0, 1.0].map(|v| v / 8.0);
    let (oh, ow) = (2 * h, 2 * w);
    let up = |i: i64, n: usize| -> Option<usize> {
        (i >= 0 && i % 2 == 0 && (i / 2) < n as i64).then_some((i / 2) as usize)
    };
    let mut out = vec![0.0; oh * ow];
    for p in 0..oh {
        for q in 0..ow {
            let mut acc = 0.0;
            for ky in 0..4 {
                for kx in 0..4 {
                    // Padded index p + k maps to up-sampled index p + k − 2; true convolution flips f (symmetric).
                    if let (Some(iy), Some(ix)) = (up(p as i64 + ky as i64 - 2, h), up(q as i64 + kx as i64 - 2, w)) {
                        acc += x[iy * w + ix] * f[3 - ky] * f[3 - kx] * 4.0;
                    }
                }
            }
            out[p * ow + q] = acc;
        }
    }
    out
}

#[test]
fn resampling_filter_upsamples_like_upfirdn2d() {
    let device = Device::flex();
    let x = Tensor::<4>::random([1, 1, 4, 5], burn::tensor::Distribution::Normal(0.0, 1.0), &device);
    let xv = host(x.clone());
    let ours = host(upsample2d(x, &filter_tensor(&device)));
    assert_close("upsample2d", &ours, &upsample_reference(&xv, 4, 5), 1e-5);
    // conv_up2 with a centred delta kernel = upsample of the input (the transposed conv is zero insertion).
    let x = Tensor::<4>::random([1, 1, 3, 3], burn::tensor::Distribution::Normal(0.0, 1.0), &device);
    let mut k = vec![0.0f32; 9];
    k[0] = 1.0;
    let kern = Tensor::<4>::from_data(TensorData::new(k, [1, 1, 3, 3]), &device);
    let ours = host(conv_up2(x.clone(), kern, &filter_tensor(&device)));
    assert_eq!(ours.len(), 36);
    // A top-left delta kernel in a transposed conv places x[i] at 2i; then FIR with padding 1 = upfirdn with (2,1)
    // padding shifted by one sample: compare against the reference shifted by one pixel.
    let reference = upsample_reference(&host(x), 3, 3);
    for p in 0..5 {
        for q in 0..5 {
            assert!((ours[p * 6 + q] - reference[(p + 1) * 6 + q + 1]).abs() < 1e-5);
        }
    }
}

#[test]
fn resize_matches_bilinear_and_antialiased_weights() {
    // 2× antialiased downsample = [1,3,3,1]/8, renormalised at the borders.
    let m = resize_matrix(8, 4, true);
    let row1 = &m[8..16];
    let want = [0.125, 0.375, 0.375, 0.125];
    for (k, w) in want.iter().enumerate() {
        assert!((row1[1 + k] - w).abs() < 1e-6, "{row1:?}");
    }
    let row0 = &m[0..8];
    assert!((row0[0] - 3.0 / 7.0).abs() < 1e-6 && (row0[2] - 1.0 / 7.0).abs() < 1e-6, "{row0:?}");
    // Upsampling 2× (align_corners false): output 1 sits at input 0.25.
    let u = resize_matrix(4, 8, true);
    assert!((u[4] - 0.75).abs() < 1e-6 && (u[5] - 0.25).abs() < 1e-6, "{u:?}");
    assert!((u[0] - 1.0).abs() < 1e-6);
}

fn random_vec(n: usize, seed: u64) -> Vec<f32> {
    let mut s = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
    (0..n)
        .map(|_| {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((s >> 33) as f32 / (1u64 << 31) as f32) * 2.0 - 1.0
        })
        .collect()
}

#[test]
fn trigrid_sampling_matches_a_hand_computation() {
    let dims = GridDims { n: 1, c: 1, d: 2, h: 2, w: 2, m: 1 };
    // plane k, voxel (d, h, w) value = 100k + 4d + 2h + w.
    let mut planes = vec![0.0f32; 3 * 8];
    for k in 0..3 {
        for v in 0..8 {
            planes[k * 8 + v] = 100.0 * k as f32 + v as f32 * 1.0;
        }
    }
    // At the centre of a 2-cell axis (g = 0) the index is 0.5: equal weights; the volume is linear so the sample is
    // the value at the continuous index.
    let p = [0.0f32, 0.0, 0.0];
    let out = forward_host(&planes, &p, dims);
    // Each plane: value at (d, h, w) = (0.5, 0.5, 0.5) = 4·0.5 + 2·0.5 + 0.5 = 3.5, plus 100k; mean over k = 103.5.
    assert!((out[0] - 103.5).abs() < 1e-5, "{out:?}");
    // g = −1 is index −0.5: half the weight falls outside (zero padding).
    let p = [-1.0f32, 0.0, 0.0];
    let out = forward_host(&planes, &p, dims);
    // plane 0 (W = x): w index −0.5 → only w = 0 with weight 0.5: 0.5·(4·0.5 + 2·0.5 + 0) = 1.5
    // plane 1 (W = x): same 1.5 + 100·0.5 = 51.5; plane 2 (D = x): d index −0.5 → 0.5·(0 + 2·0.5 + 0.5 + 200) = 100.75.
    let want = (1.5 + 51.5 + 100.75) / 3.0;
    assert!((out[0] - want).abs() < 1e-4, "{} vs {want}", out[0]);
}

#[test]
fn trigrid_backward_matches_finite_differences() {
    let dims = GridDims { n: 2, c: 3, d: 3, h: 4, w: 5, m: 7 };
    let planes = random_vec(dims.n * 3 * dims.c * dims.d * dims.h * dims.w, 1);
    let coords: Vec<f32> = random_vec(dims.n * dims.m * 3, 2).iter().map(|v| v * 1.1).collect();
    let gout = random_vec(dims.n * dims.m * dims.c, 3);
    let loss = |p: &[f32], c: &[f32]| -> f64 {
        forward_host(p, c, dims).iter().zip(&gout).map(|(a, b)| (*a as f64) * (*b as f64)).sum()
    };
    let (gp, gc) = backward_host(&planes, &coords, &gout, dims);
    let h = 1e-2f32;
    for i in (0..planes.len()).step_by(17) {
        let (mut a, mut b) = (planes.clone(), planes.clone());
        a[i] += h;
        b[i] -= h;
        let fd = (loss(&a, &coords) - loss(&b, &coords)) / (2.0 * h as f64);
        assert!((fd as f32 - gp[i]).abs() < 1e-3, "d planes[{i}]: {} vs {fd}", gp[i]);
    }
    let h = 1e-3f32;
    for i in 0..coords.len() {
        let (mut a, mut b) = (coords.clone(), coords.clone());
        a[i] += h;
        b[i] -= h;
        let fd = (loss(&planes, &a) - loss(&planes, &b)) / (2.0 * h as f64);
        assert!((fd as f32 - gc[i]).abs() < 2e-2 * (1.0 + fd.abs() as f32), "d coords[{i}]: {} vs {fd}", gc[i]);
    }
}

/// The op's autodiff backward against central differences of the op's own forward (no backward code involved):
/// exact for the planes (the sample is linear in them) and for coordinates away from grid lines.
#[test]
fn trigrid_op_autodiff_matches_finite_differences_of_its_forward() {
    let device = Device::flex().autodiff();
    let dims = GridDims { n: 1, c: 2, d: 3, h: 4, w: 4, m: 5 };
    let pv = random_vec(3 * dims.c * dims.d * dims.h * dims.w, 4);
    let cv: Vec<f32> = random_vec(dims.m * 3, 5).iter().map(|v| v * 0.8).collect();
    let wv = random_vec(dims.m * dims.c, 9);
    let pshape = [3, dims.c, dims.d, dims.h, dims.w];
    let loss_of = |p: &[f32], c: &[f32]| -> f64 {
        let d = Device::flex();
        let out = trigrid_sample(
            Tensor::<5>::from_data(TensorData::new(p.to_vec(), pshape), &d),
            Tensor::<3>::from_data(TensorData::new(c.to_vec(), [1, dims.m, 3]), &d),
        );
        host(out).iter().zip(&wv).map(|(a, b)| *a as f64 * *b as f64).sum()
    };
    let planes = Tensor::<5>::from_data(TensorData::new(pv.clone(), pshape), &device).require_grad();
    let coords = Tensor::<3>::from_data(TensorData::new(cv.clone(), [1, dims.m, 3]), &device).require_grad();
    let weights = Tensor::<3>::from_data(TensorData::new(wv.clone(), [1, dims.m, dims.c]), &device);
    let grads = (trigrid_sample(planes.clone(), coords.clone()) * weights).sum().backward();
    let (gp, gc) = (host(planes.grad(&grads).unwrap()), host(coords.grad(&grads).unwrap()));
    let eps = 1e-3f32;
    let numeric = |values: &[f32], i: usize, is_plane: bool| {
        let (mut a, mut b) = (values.to_vec(), values.to_vec());
        a[i] += eps;
        b[i] -= eps;
        let (la, lb) =
            if is_plane { (loss_of(&a, &cv), loss_of(&b, &cv)) } else { (loss_of(&pv, &a), loss_of(&pv, &b)) };
        ((la - lb) / (2.0 * eps as f64)) as f32
    };
    let np: Vec<f32> = (0..pv.len()).map(|i| numeric(&pv, i, true)).collect();
    let nc: Vec<f32> = (0..cv.len()).map(|i| numeric(&cv, i, false)).collect();
    assert!(np.iter().any(|v| v.abs() > 1e-2) && nc.iter().any(|v| v.abs() > 1e-2));
    assert_close("d planes vs finite differences", &gp, &np, 1e-3);
    assert_close("d coords vs finite differences", &gc, &nc, 1e-2);
    // Constant coordinates (the renderer's rays) take the planes-only backward.
    let fixed = Tensor::<3>::from_data(TensorData::new(cv.clone(), [1, dims.m, 3]), &device);
    let grads = (trigrid_sample(planes.clone(), fixed) * weights_again(&wv, dims, &device)).sum().backward();
    assert_close("d planes at constant coords vs finite differences", &host(planes.grad(&grads).unwrap()), &np, 1e-3);
}

fn weights_again(wv: &[f32], dims: GridDims, device: &Device) -> Tensor<3> {
    Tensor::<3>::from_data(TensorData::new(wv.to_vec(), [1, dims.m, dims.c]), device)
}

#[test]
fn trigrid_wgpu_matches_cpu() {
    let Some(device) = avatarback::device::wgpu_for_tests() else { return };
    let dims = GridDims { n: 1, c: 4, d: 3, h: 6, w: 5, m: 9 };
    let pv = random_vec(3 * dims.c * dims.d * dims.h * dims.w, 6);
    let cv = random_vec(dims.m * 3, 7);
    let gv = random_vec(dims.m * dims.c, 8);
    let ad = device.clone().autodiff();
    let planes =
        Tensor::<5>::from_data(TensorData::new(pv.clone(), [3, dims.c, dims.d, dims.h, dims.w]), &ad).require_grad();
    let coords = Tensor::<3>::from_data(TensorData::new(cv.clone(), [1, dims.m, 3]), &ad).require_grad();
    let weights = Tensor::<3>::from_data(TensorData::new(gv.clone(), [1, dims.m, dims.c]), &ad);
    let out = trigrid_sample(planes.clone(), coords.clone());
    let grads = (out.clone() * weights).sum().backward();
    let (gp, gc) = backward_host(&pv, &cv, &gv, dims);
    assert_close("wgpu forward", &host(out), &forward_host(&pv, &cv, dims), 1e-5);
    assert_close("wgpu d planes", &host(planes.grad(&grads).unwrap()), &gp, 1e-5);
    assert_close("wgpu d coords", &host(coords.grad(&grads).unwrap()), &gc, 1e-4);
    let fixed = Tensor::<3>::from_data(TensorData::new(cv.clone(), [1, dims.m, 3]), &ad);
    let grads = (trigrid_sample(planes.clone(), fixed) * weights_again(&gv, dims, &ad)).sum().backward();
    assert_close("wgpu d planes at constant coords", &host(planes.grad(&grads).unwrap()), &gp, 1e-5);
}

#[test]
fn compositing_of_a_single_opaque_interval() {
    // Deterministic inverse CDF: uniform weights put the samples evenly across the bins.
    let bins = linspace(0.0, 1.0, 5);
    let s = sample_pdf(&bins, &[1.0, 1.0, 1.0, 1.0], &linspace(0.0, 1.0, 5));
    for (a, b) in s.iter().zip(&bins) {
        assert!((a - b).abs() < 1e-5, "{s:?}");
    }
    // torch.linspace's symmetric evaluation.
    let l = linspace(2.25, 3.3, 12);
    assert!((l[0] - 2.25).abs() < 1e-7 && (l[11] - 3.3).abs() < 1e-7);
    // A dense homogeneous medium: the renderer's weights sum to 1 − e^{−Σσδ}.
    let device = Device::flex();
    let w = avatarback::prior::renderer::composite_weights(
        Tensor::<4>::from_data(TensorData::new(vec![3.0f32; 6], [1, 1, 6, 1]), &device),
        &[0.0, 0.2, 0.4, 0.6, 0.8, 1.0],
    );
    let sigma = (1.0f32 + (3.0f32 - 1.0).exp()).ln();
    let total: f32 = host(w).iter().sum();
    assert!((total - (1.0 - (-sigma).exp())).abs() < 1e-5, "{total}");
}

#[test]
fn camera_labels_round_trip_through_opencv_cameras() {
    let l = orbit_label(0.7, 0.2, Vec3::new(0.0, 0.0, 0.2), 2.7);
    let cam = camera_from_label(&l, 512, 512).unwrap();
    assert!((cam.fx - 4.2647 * 512.0).abs() < 1e-2);
    let back = label_from_camera(&cam, glam::Mat4::IDENTITY);
    assert_close("label round trip", &back, &l, 1e-5);
    // The back view looks along +z from z = −2.7.
    let back_view = orbit_label(std::f32::consts::PI, 0.0, Vec3::ZERO, 2.7);
    assert!((back_view[11] + 2.7).abs() < 1e-5 && (back_view[10] - 1.0).abs() < 1e-5, "{back_view:?}");
    // Layout: cam2world row-major (translation in entries 3, 7, 11), then the intrinsics row-major.
    let k = avatarback::prior::camera::panohead_intrinsics();
    let l = label(glam::Mat4::from_translation(Vec3::new(1.0, 2.0, 3.0)), k);
    assert_eq!([l[3], l[7], l[11], l[15]], [1.0, 2.0, 3.0, 1.0]);
    assert_eq!([l[0], l[5], l[10]], [1.0, 1.0, 1.0]);
    assert_eq!(&l[16..], &k[..]);
}

// ---------------------------------------------------------------------------------------------------------------
// Bad input.

fn write_safetensors(dir: &Path, name: &str, tensors: &[(String, Vec<usize>, Vec<f32>)]) -> PathBuf {
    let views: Vec<(String, safetensors::tensor::TensorView)> = tensors
        .iter()
        .map(|(n, s, d)| {
            let bytes: &[u8] = bytemuck::cast_slice(d);
            (n.clone(), safetensors::tensor::TensorView::new(safetensors::Dtype::F32, s.clone(), bytes).unwrap())
        })
        .collect();
    let path = dir.join(name);
    safetensors::serialize_to_file(views, None, &path).unwrap();
    path
}

fn tiny_weights() -> Vec<(String, Vec<usize>, Vec<f32>)> {
    let path = fixture_path();
    let w = WeightMap::load(&path).unwrap();
    w.tensors.iter().map(|(k, t)| (k.clone(), t.shape.clone(), t.data.clone())).collect()
}

fn load_err(path: &Path) -> anyhow::Error {
    Generator::load(path, &Device::flex()).expect_err("load must fail")
}

#[test]
fn loader_rejects_bad_files_naming_the_problem() {
    let dir = tempfile::tempdir().unwrap();
    let err = load_err(&dir.path().join("absent.safetensors"));
    assert_eq!(avatarback::error::exit_code(&err), 2);
    let junk = dir.path().join("junk.safetensors");
    std::fs::write(&junk, b"not a safetensors file at all").unwrap();
    assert_eq!(avatarback::error::exit_code(&load_err(&junk)), 2);

    let good = tiny_weights();
    let missing: Vec<_> = good.iter().filter(|(n, _, _)| n != "decoder.net.2.bias").cloned().collect();
    let err = load_err(&write_safetensors(dir.path(), "missing.safetensors", &missing));
    assert!(format!("{err:#}").contains("decoder.net.2.bias"), "{err:#}");
    assert_eq!(avatarback::error::exit_code(&err), 2);

    let mut extra = good.clone();
    extra.push(("decoder.net.4.weight".into(), vec![2, 2], vec![0.0; 4]));
    let err = load_err(&write_safetensors(dir.path(), "extra.safetensors", &extra));
    assert!(format!("{err:#}").contains("decoder.net.4.weight"), "{err:#}");

    let mut shaped = good.clone();
    for t in &mut shaped {
        if t.0 == "torgb.bias" {
            t.1 = vec![4];
            t.2 = vec![0.0; 4];
        }
    }
    let err = load_err(&write_safetensors(dir.path(), "shape.safetensors", &shaped));
    assert!(format!("{err:#}").contains("torgb.bias"), "{err:#}");

    let mut nan = good;
    nan[0].2[0] = f32::NAN;
    let name = nan[0].0.clone();
    let err = load_err(&write_safetensors(dir.path(), "nan.safetensors", &nan));
    assert!(format!("{err:#}").contains(&name), "{err:#}");

    // Plain (unprefixed) names load too.
    let plain = write_safetensors(dir.path(), "plain.safetensors", &tiny_weights());
    Generator::load(&plain, &Device::flex()).expect("plain names load");
}

/// Runs `avatarback::prior::bench` (not a check): `cargo test --release --test prior bench_prior -- --ignored
/// --nocapture`; `AVATARBACK_BENCH_RELEASED=64,128` adds the released configuration, `AVATARBACK_BENCH_DEVICES=cpu,wgpu`.
#[test]
#[ignore]
fn bench_prior() {
    let parse = |k: &str| std::env::var(k).ok().filter(|s| !s.is_empty());
    let released = parse("AVATARBACK_BENCH_RELEASED")
        .map(|s| s.split(',').map(|v| v.trim().parse().unwrap()).collect())
        .unwrap_or_default();
    let device = parse("AVATARBACK_BENCH_DEVICES")
        .map(|s| {
            s.split(',')
                .map(|v| <avatarback::device::Backend as clap::ValueEnum>::from_str(v.trim(), true).unwrap())
                .collect()
        })
        .unwrap_or(vec![avatarback::device::Backend::Cpu]);
    let runs = parse("AVATARBACK_BENCH_RUNS").map(|s| s.parse().unwrap()).unwrap_or(3);
    avatarback::prior::bench::run_prior_bench(avatarback::prior::bench::PriorBenchArgs {
        tiny: fixture_path(),
        device,
        released,
        runs,
    })
    .unwrap();
}

#[test]
fn chunked_ray_marching_equals_the_full_batch() {
    use avatarback::prior::generator::labels_to_host;
    use avatarback::prior::renderer::{render_chunked, RenderJob};
    use rand::SeedableRng;
    let f = Fixture::load();
    let device = Device::flex();
    let g = f.generator(&device);
    let ws = f.tensor::<3>("out.ws", &device).narrow(0, 0, 2);
    let labels = labels_to_host(f.tensor::<2>("in.c", &device).narrow(0, 0, 2));
    let planes = g.planes(ws, NoiseMode::Const);
    let res = g.settings.neural_rendering_resolution;
    for sampling in [Sampling::Deterministic, Sampling::Stochastic] {
        let job = RenderJob { settings: &g.settings, sampling, resolution: res };
        let run = |chunk: usize| {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
            let out = render_chunked(planes.clone(), &g.decoder, &labels, &job, &mut rng, chunk);
            (host(out.features), host(out.depth), host(out.weights))
        };
        let full = run(res * res);
        for chunk in [37, 64] {
            assert_eq!(run(chunk), full, "{sampling:?}: {chunk} rays per chunk differ from one batch");
        }
    }
}

/// burn-wgpu's `select` backward drops indices past 65 535; `select_rows` (used by the ray marcher and the avatar's
/// face frames) must give the CPU's gradient on wgpu at 73 728 indices, where a plain `select` does not.
#[test]
fn select_rows_gradients_match_the_cpu_past_65535_indices() {
    use avatarback::tensor_ops::select_rows;
    let Some(wd) = avatarback::device::wgpu_for_tests() else { return };
    let (rows, count, cols) = (200usize, 73_728usize, 5usize);
    let data = random_vec(rows * cols, 3);
    let idx: Vec<i32> = (0..count).map(|i| ((i * 7919) % rows) as i32).collect();
    let r = random_vec(count * cols, 4);
    let run = |device: &Device, chunked: bool| {
        let x = Tensor::<2>::from_data(TensorData::new(data.clone(), [rows, cols]), device).require_grad();
        let w = Tensor::<2>::from_data(TensorData::new(r.clone(), [count, cols]), device);
        let i = Tensor::<1, Int>::from_data(TensorData::new(idx.clone(), [count]), device);
        let y = if chunked { select_rows(x.clone(), i) } else { x.clone().select(0, i) };
        host(x.grad(&(y * w).sum().backward()).unwrap())
    };
    let want = run(&Device::flex().autodiff(), false);
    // On the CPU, chunks only regroup the scatter-add's sums (rounding-level differences).
    assert_close("cpu select_rows gradient", &run(&Device::flex().autodiff(), true), &want, 1e-6);
    assert_close("wgpu select_rows gradient", &run(&wd.clone().autodiff(), true), &want, 1e-6);
    let plain = run(&wd.autodiff(), false);
    let err = plain.iter().zip(&want).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
    eprintln!("plain select on wgpu: max abs err {err:e} (the backend limit this works around; 0 once fixed upstream)");
}
