//! Conformance tests of the FID Inception-v3, FID and KID (`avatarback::metrics::fid`).
//!
//! The reference values in `tests/fixtures/inception/` were made by running pytorch-fid 0.3.0, torch-fidelity 0.4.0
//! and clean-fid 0.1.35 on seeded random weights (int8-quantised convs) and images: pool3 features of images at 299²,
//! 128×160 (upsampled, aspect changed) and 512² (downsampled without antialiasing), the intermediate maps of image 0,
//! the preprocessed input of image 2, FID and KID values with their parts and the subset indices the packages drew.
//! Tolerances are the fixture README's for a float32 port; the measured errors are printed. The FID maths is also
//! checked on sets whose sample mean and covariance are known exactly, against the closed form computed here.

use std::path::{Path, PathBuf};
use std::process::Command;

use avatarback::error::exit_code;
use avatarback::metrics::fid::inception::weights::sha256_hex;
use avatarback::metrics::fid::numpy_rng::NumpyRandomState;
use avatarback::metrics::fid::{
    frechet_distance, frechet_distance_with, kid, kid_full_unbiased, preprocess, subset_mmd2, FeatureSet, FidError,
    InceptionV3, InceptionWeights, KidOptions, KidStyle, TraceSqrtMethod,
};
use burn::prelude::*;
use burn::tensor::TensorData;
use rand::{Rng, SeedableRng};
use safetensors::tensor::TensorView;
use safetensors::{Dtype, SafeTensors};

const DIR: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/inception");

fn weights_path() -> PathBuf {
    Path::new(DIR).join("weights.safetensors")
}

/// The reference file `cases.safetensors`, read once per test.
struct Cases {
    bytes: Vec<u8>,
}

impl Cases {
    fn load() -> Self {
        Self { bytes: std::fs::read(Path::new(DIR).join("cases.safetensors")).expect("cases.safetensors") }
    }

    fn view(&self, name: &str) -> (Dtype, Vec<usize>, Vec<u8>) {
        let st = SafeTensors::deserialize(&self.bytes).unwrap();
        let v = st.tensor(name).unwrap_or_else(|e| panic!("{name}: {e}"));
        (v.dtype(), v.shape().to_vec(), v.data().to_vec())
    }

    fn f32(&self, name: &str) -> (Vec<usize>, Vec<f32>) {
        let (dtype, shape, data) = self.view(name);
        assert_eq!(dtype, Dtype::F32, "{name}");
        (shape, data.chunks_exact(4).map(|b| f32::from_le_bytes(b.try_into().unwrap())).collect())
    }

    fn f64s(&self, name: &str) -> Vec<f64> {
        let (dtype, _, data) = self.view(name);
        assert_eq!(dtype, Dtype::F64, "{name}");
        data.chunks_exact(8).map(|b| f64::from_le_bytes(b.try_into().unwrap())).collect()
    }

    fn scalar(&self, name: &str) -> f64 {
        self.f64s(name)[0]
    }

    fn indices(&self, name: &str) -> Vec<Vec<usize>> {
        let (dtype, shape, data) = self.view(name);
        assert_eq!(dtype, Dtype::I64, "{name}");
        let flat: Vec<usize> =
            data.chunks_exact(8).map(|b| i64::from_le_bytes(b.try_into().unwrap()) as usize).collect();
        flat.chunks_exact(shape[1]).map(<[usize]>::to_vec).collect()
    }

    fn tensor4(&self, name: &str, device: &Device) -> Tensor<4> {
        let (shape, data) = self.f32(name);
        Tensor::from_data(TensorData::new(data, [shape[0], shape[1], shape[2], shape[3]]), device)
    }

    fn features(&self, name: &str) -> FeatureSet {
        let (shape, data) = self.f32(name);
        FeatureSet::new(data, shape[1]).unwrap()
    }
}

fn host<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.try_into_vec_as::<f32>().expect("read back")
}

/// Asserts max |got − want| ≤ tol (and, when given, mean |got − want| ≤ mean_tol); prints both and returns the max.
fn assert_close(name: &str, got: &[f32], want: &[f32], tol: f32, mean_tol: Option<f32>) -> f32 {
    assert_eq!(got.len(), want.len(), "{name}: {} values, expected {}", got.len(), want.len());
    let (mut max, mut sum) = (0.0f32, 0.0f64);
    for (g, w) in got.iter().zip(want) {
        let e = (g - w).abs();
        assert!(e.is_finite(), "{name}: non-finite value");
        max = max.max(e);
        sum += e as f64;
    }
    let mean = (sum / got.len() as f64) as f32;
    let scale = want.iter().fold(0.0f32, |m, v| m.max(v.abs()));
    eprintln!("{name}: max |Δ| {max:.3e} (max |ref| {scale:.3}, rel {:.3e}), mean |Δ| {mean:.3e}", max / scale);
    assert!(max <= tol, "{name}: max |Δ| {max:e} > {tol:e}");
    if let Some(m) = mean_tol {
        assert!(mean <= m, "{name}: mean |Δ| {mean:e} > {m:e}");
    }
    max
}

fn assert_rel(name: &str, got: f64, want: f64, tol: f64) {
    let rel = (got - want).abs() / want.abs();
    eprintln!("{name}: {got:.15} vs {want:.15} (rel {rel:.2e})");
    assert!(rel <= tol, "{name}: {got} vs {want}, relative error {rel:e} > {tol:e}");
}

fn flex_net() -> InceptionV3 {
    InceptionV3::load(&weights_path(), &Device::flex()).expect("fixture weights load")
}

/// Interleaved RGB host images (pixels, height, width) of a [N, 3, H, W] tensor.
fn to_rgb(images: Tensor<4>) -> Vec<(Vec<f32>, usize, usize)> {
    let [n, _, h, w] = images.dims();
    let chw = host(images);
    (0..n)
        .map(|i| {
            let img = &chw[i * 3 * h * w..(i + 1) * 3 * h * w];
            let px = (0..h * w).flat_map(|p| (0..3).map(move |c| img[c * h * w + p])).collect();
            (px, h, w)
        })
        .collect()
}

// ---------------------------------------------------------------- the network

#[test]
fn pool3_matches_pytorch_fid_at_299_128x160_and_512() {
    let (cases, net, device) = (Cases::load(), flex_net(), Device::flex());
    let (_, want) = cases.f32("pool3");
    let t0 = std::time::Instant::now();
    let got_299 = host(net.pool3(cases.tensor4("images_299", &device)));
    assert_close("pool3 images 0-1 (299²)", &got_299, &want[..2 * 2048], 5e-3, Some(2e-4));
    let got_small = host(net.pool3(cases.tensor4("images_128x160", &device)));
    assert_close("pool3 images 2-3 (128×160 → 299²)", &got_small, &want[2 * 2048..], 5e-3, Some(2e-4));
    let got_512 = host(net.pool3(cases.tensor4("image_512", &device)));
    assert_close("pool3_512 (512² → 299²)", &got_512, &cases.f32("pool3_512").1, 5e-3, Some(2e-4));
    eprintln!("5 images on flex in {:.1} s", t0.elapsed().as_secs_f64());
}

#[test]
fn features_rgb_takes_host_images_of_mixed_sizes() {
    let (cases, net, device) = (Cases::load(), flex_net(), Device::flex());
    let (_, want) = cases.f32("pool3");
    let mut images = to_rgb(cases.tensor4("images_128x160", &device).narrow(0, 0, 1));
    images.extend(to_rgb(cases.tensor4("images_299", &device).narrow(0, 0, 1)));
    let features = net.features_rgb(&images).unwrap();
    assert_eq!((features.len(), features.dim()), (2, 2048));
    assert_close("features_rgb image 2 (128×160)", features.row(0), &want[2 * 2048..3 * 2048], 5e-3, Some(2e-4));
    assert_close("features_rgb image 0 (299²)", features.row(1), &want[..2048], 5e-3, Some(2e-4));
    let short = vec![(vec![0.5f32; 10], 2, 2)];
    assert!(matches!(net.features_rgb(&short), Err(FidError::Image { index: 0, .. })));
}

#[test]
fn intermediates_of_image_0_match_pytorch_fid() {
    let (cases, net, device) = (Cases::load(), flex_net(), Device::flex());
    let s = net.stages(cases.tensor4("images_299", &device).narrow(0, 0, 1));
    assert_close("img0.block0", &host(s.block0), &cases.f32("img0.block0").1, 1e-4, None);
    assert_close("img0.block1", &host(s.block1), &cases.f32("img0.block1").1, 2e-4, None);
    assert_close("img0.Mixed_5d", &host(s.mixed_5d), &cases.f32("img0.Mixed_5d").1, 5e-4, None);
    assert_close("img0.Mixed_6e", &host(s.mixed_6e), &cases.f32("img0.Mixed_6e").1, 5e-3, None);
    assert_close("img0.Mixed_7c", &host(s.mixed_7c), &cases.f32("img0.Mixed_7c").1, 1e-2, None);
    assert_close("img0 pool3 (stages)", &host(s.pool3), &cases.f32("pool3").1[..2048], 5e-3, Some(2e-4));
}

#[test]
fn preprocessed_input_of_image_2_matches_pytorch_fid() {
    let cases = Cases::load();
    let device = Device::flex();
    let input = preprocess(cases.tensor4("images_128x160", &device).narrow(0, 0, 1));
    assert_eq!(input.dims(), [1, 3, 299, 299]);
    assert_close("img2.input", &host(input), &cases.f32("img2.input").1, 3e-5, None);
    let same = cases.tensor4("images_299", &device);
    let identity = host(preprocess(same.clone()));
    let twice_minus_one: Vec<f32> = host(same).iter().map(|v| 2.0 * v - 1.0).collect();
    assert_eq!(identity, twice_minus_one, "at 299² the resize is the identity");
}

/// 3×3 pooling with stride 1 and padding 1 on the host: the mean over the window's in-image values only
/// (`count_include_pad=False`), or their maximum.
fn pool_reference(x: &[f32], c: usize, h: usize, w: usize, max: bool) -> Vec<f32> {
    let mut out = vec![0.0f32; c * h * w];
    for ch in 0..c {
        for y in 0..h {
            for xx in 0..w {
                let mut vals = Vec::new();
                for dy in -1i64..=1 {
                    for dx in -1i64..=1 {
                        let (yy, xs) = (y as i64 + dy, xx as i64 + dx);
                        if yy >= 0 && xs >= 0 && (yy as usize) < h && (xs as usize) < w {
                            vals.push(x[ch * h * w + yy as usize * w + xs as usize]);
                        }
                    }
                }
                out[ch * h * w + y * w + xx] = if max {
                    vals.iter().copied().fold(f32::MIN, f32::max)
                } else {
                    vals.iter().sum::<f32>() / vals.len() as f32
                };
            }
        }
    }
    out
}

/// The stem (`blocks.0`, `blocks.1`) of image 0 on wgpu against pytorch-fid, and the two stride-1 poolings of the
/// FID blocks on a small map against the host definition. The whole network takes about a minute on lavapipe,
/// most of it compiling shaders, so the mixed blocks are left to the flex tests.
#[test]
fn wgpu_stem_and_fid_poolings_match() {
    let Some(device) = avatarback::device::wgpu_for_tests() else { return };
    let cases = Cases::load();
    let net = InceptionV3::load(&weights_path(), &device).unwrap();
    let t0 = std::time::Instant::now();
    let block0 = net.block0(preprocess(cases.tensor4("images_299", &device).narrow(0, 0, 1)));
    let block1 = net.block1(block0.clone());
    assert_close("wgpu img0.block0", &host(block0), &cases.f32("img0.block0").1, 1e-4, None);
    assert_close("wgpu img0.block1", &host(block1), &cases.f32("img0.block1").1, 2e-4, None);
    let (c, h, w) = (2, 5, 6);
    let x: Vec<f32> = (0..c * h * w).map(|i| ((i * 37) % 23) as f32 / 7.0 - 1.5).collect();
    let t = Tensor::<4>::from_data(TensorData::new(x.clone(), [1, c, h, w]), &device);
    let avg = host(avatarback::metrics::fid::inception::conv::avg_pool_3x3_same(t.clone()));
    assert_close("wgpu avg_pool count_include_pad=False", &avg, &pool_reference(&x, c, h, w, false), 1e-6, None);
    let max = host(avatarback::metrics::fid::inception::conv::max_pool_3x3_same(t));
    assert_close("wgpu max_pool 3/1/1", &max, &pool_reference(&x, c, h, w, true), 0.0, None);
    eprintln!("wgpu checks in {:.1} s", t0.elapsed().as_secs_f64());
}

// ---------------------------------------------------------------- FID

#[test]
fn fid_matches_pytorch_fid_and_the_exact_trace() {
    let cases = Cases::load();
    let (a, b) = (cases.features("fid.feats_a"), cases.features("fid.feats_b"));
    let fid = frechet_distance(&a, &b).unwrap();
    eprintln!("FID {fid}");
    assert_eq!((fid.n_a, fid.n_b, fid.dim, fid.method), (64, 80, 2048, TraceSqrtMethod::SampleSvd));
    assert_rel("‖Δμ‖²", fid.mu_diff_sq, cases.scalar("fid.mu_diff_sq"), 1e-9);
    assert_rel("tr Σa", fid.trace_sigma_a, cases.scalar("fid.trace_sigma_a"), 1e-9);
    assert_rel("tr Σb", fid.trace_sigma_b, cases.scalar("fid.trace_sigma_b"), 1e-9);
    assert_rel("tr √(ΣaΣb)", fid.trace_sqrt, cases.scalar("fid.trace_sqrt"), 1e-9);
    for key in ["fid.value", "fid.value_svd"] {
        let want = cases.scalar(key);
        eprintln!("FID vs {key}: |Δ| {:.3e}", (fid.value - want).abs());
        assert!((fid.value - want).abs() <= 5e-4, "{key}: {} vs {want}", fid.value);
    }
    assert!((fid.value - cases.scalar("fid.value_svd")).abs() <= 1e-8, "the exact route reproduces value_svd");
}

#[test]
fn fid_feature_space_route_on_the_fixture() {
    let cases = Cases::load();
    let (a, b) = (cases.features("fid.feats_a"), cases.features("fid.feats_b"));
    let t0 = std::time::Instant::now();
    let fid = frechet_distance_with(&a, &b, TraceSqrtMethod::FeatureEigen).unwrap();
    eprintln!("d×d route (2048², two eigendecompositions) in {:.1} s: {fid}", t0.elapsed().as_secs_f64());
    assert_eq!(fid.method, TraceSqrtMethod::FeatureEigen);
    for key in ["fid.value", "fid.value_svd"] {
        let want = cases.scalar(key);
        eprintln!("d×d FID vs {key}: |Δ| {:.3e}", (fid.value - want).abs());
        assert!((fid.value - want).abs() <= 5e-4, "{key}: {} vs {want}", fid.value);
    }
}

/// A Gaussian normal draw (Box–Muller).
fn normal(rng: &mut impl Rng) -> f64 {
    let (u, v) = (1.0 - rng.random::<f64>(), rng.random::<f64>());
    (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
}

/// Orthonormalises `v` against `basis` (twice, for accuracy) and appends it.
fn push_orthonormal(basis: &mut Vec<Vec<f64>>, mut v: Vec<f64>) {
    for _ in 0..2 {
        for q in basis.iter() {
            let dot: f64 = q.iter().zip(&v).map(|(a, b)| a * b).sum();
            v.iter_mut().zip(q).for_each(|(x, qi)| *x -= dot * qi);
        }
    }
    let norm = v.iter().map(|x| x * x).sum::<f64>().sqrt();
    basis.push(v.into_iter().map(|x| x / norm).collect());
}

/// `k` orthonormal n-vectors, each orthogonal to the all-ones vector (k ≤ n − 1).
fn centred_orthonormal(n: usize, k: usize, rng: &mut impl Rng) -> Vec<Vec<f64>> {
    let mut basis = vec![vec![1.0 / (n as f64).sqrt(); n]];
    for _ in 0..k {
        push_orthonormal(&mut basis, (0..n).map(|_| normal(rng)).collect());
    }
    basis.remove(0);
    basis
}

/// A random rotation d × d (rows orthonormal).
fn rotation(d: usize, rng: &mut impl Rng) -> Vec<Vec<f64>> {
    let mut basis = Vec::new();
    for _ in 0..d {
        push_orthonormal(&mut basis, (0..d).map(|_| normal(rng)).collect());
    }
    basis
}

/// n samples whose sample mean is exactly `mu` and whose sample covariance (divisor n − 1) is exactly
/// R diag(σ²) Rᵀ: x_i = μ + R z_i with z_ij = √(n − 1)·σ_j·q_j\[i\], the q_j orthonormal and centred. Only the
/// coordinates with σ_j ≠ 0 get a q_j, so at most n − 1 of them may be non-zero.
fn exact_set(n: usize, mu: &[f64], sigma: &[f64], r: &[Vec<f64>], rng: &mut impl Rng) -> FeatureSet {
    let d = mu.len();
    let support: Vec<usize> = (0..d).filter(|&j| sigma[j] != 0.0).collect();
    let q = centred_orthonormal(n, support.len(), rng);
    let scale = ((n - 1) as f64).sqrt();
    let mut data = Vec::with_capacity(n * d);
    for i in 0..n {
        let mut z = vec![0.0f64; d];
        for (k, &j) in support.iter().enumerate() {
            z[j] = scale * sigma[j] * q[k][i];
        }
        data.extend((0..d).map(|row| (mu[row] + r[row].iter().zip(&z).map(|(a, b)| a * b).sum::<f64>()) as f32));
    }
    FeatureSet::new(data, d).unwrap()
}

/// FID of two Gaussians with a common eigenbasis: ‖μa − μb‖² + Σ (σa − σb)².
fn closed_form(mu_a: &[f64], sa: &[f64], mu_b: &[f64], sb: &[f64]) -> (f64, f64) {
    let mu: f64 = mu_a.iter().zip(mu_b).map(|(a, b)| (a - b) * (a - b)).sum();
    let tr_sqrt: f64 = sa.iter().zip(sb).map(|(a, b)| a * b).sum();
    (mu + sa.iter().map(|s| s * s).sum::<f64>() + sb.iter().map(|s| s * s).sum::<f64>() - 2.0 * tr_sqrt, tr_sqrt)
}

#[test]
fn fid_equals_the_closed_form_of_exact_sample_statistics() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    // (d, n_a, n_b, support of σa, support of σb): more samples than dimensions, then fewer (singular Σ, partly
    // overlapping supports, so tr √(ΣaΣb) only sums the shared coordinates).
    for (d, na, nb, sup_a, sup_b) in [(24, 300, 500, 0..24, 0..24), (64, 20, 30, 0..19, 10..39)] {
        let r = rotation(d, &mut rng);
        let draw = |rng: &mut rand_chacha::ChaCha8Rng, sup: &std::ops::Range<usize>| -> (Vec<f64>, Vec<f64>) {
            let mu = (0..d).map(|_| rng.random_range(-1.0..1.0)).collect();
            let sigma = (0..d).map(|j| if sup.contains(&j) { rng.random_range(0.5..2.0) } else { 0.0 }).collect();
            (mu, sigma)
        };
        let ((mu_a, sa), (mu_b, sb)) = (draw(&mut rng, &sup_a), draw(&mut rng, &sup_b));
        let a = exact_set(na, &mu_a, &sa, &r, &mut rng);
        let b = exact_set(nb, &mu_b, &sb, &r, &mut rng);
        let (want, want_tr) = closed_form(&mu_a, &sa, &mu_b, &sb);
        let magnitude = sa.iter().chain(&sb).map(|s| s * s).sum::<f64>();
        for method in [TraceSqrtMethod::Auto, TraceSqrtMethod::SampleSvd, TraceSqrtMethod::FeatureEigen] {
            let fid = frechet_distance_with(&a, &b, method).unwrap();
            let err = (fid.value - want).abs() / magnitude;
            eprintln!(
                "d {d}, N {na} vs {nb}, {method:?} → {:?}: FID {:.9} vs closed form {want:.9} (err/tr {err:.2e})",
                fid.method, fid.value
            );
            assert!(err <= 1e-5, "FID {} vs {want}", fid.value);
            assert!((fid.trace_sqrt - want_tr).abs() / magnitude <= 1e-5, "tr √ {} vs {want_tr}", fid.trace_sqrt);
        }
        let auto = frechet_distance(&a, &b).unwrap().method;
        assert_eq!(auto, if na > d { TraceSqrtMethod::FeatureEigen } else { TraceSqrtMethod::SampleSvd });
    }
}

#[test]
fn fid_refuses_what_it_cannot_compute() {
    let a = FeatureSet::new(vec![0.0; 8], 4).unwrap();
    let one = FeatureSet::new(vec![0.0; 4], 4).unwrap();
    assert!(matches!(frechet_distance(&a, &one), Err(FidError::TooFewSamples { n: 1, needed: 2, .. })));
    let other_dim = FeatureSet::new(vec![0.0; 6], 3).unwrap();
    assert!(matches!(frechet_distance(&a, &other_dim), Err(FidError::DimensionMismatch { a: 4, b: 3 })));
    let nan = FeatureSet::new(vec![0.0, 1.0, f32::NAN, 0.0, 1.0, 2.0, 3.0, 4.0], 4).unwrap();
    let err = frechet_distance(&a, &nan).unwrap_err();
    assert_eq!(err.to_string(), "feature set B: row 0, column 2 is not finite");
    assert!(FeatureSet::from_rows(&[vec![1.0, 2.0], vec![3.0]]).is_err());
}

// ---------------------------------------------------------------- KID

#[test]
fn kid_matches_torch_fidelity_and_clean_fid() {
    let cases = Cases::load();
    let (a, b) = (cases.features("fid.feats_a"), cases.features("fid.feats_b"));
    assert_rel("KID full set", kid_full_unbiased(&a, &b).unwrap(), cases.scalar("kid.full_unbiased"), 1e-9);
    let first64: Vec<usize> = (0..64).collect();
    let v = subset_mmd2(&a, &b, &first64, &first64).unwrap();
    assert_rel("KID A vs B[:64]", v, cases.scalar("kid.first64_unbiased"), 1e-9);

    // torch-fidelity: RandomState(2020), A's subset then B's; 10 subsets of 50.
    let (ia, ib) = (cases.indices("kid.tf.subset_idx_a"), cases.indices("kid.tf.subset_idx_b"));
    let mut rng = NumpyRandomState::new(2020);
    for i in 0..10 {
        assert_eq!(rng.choice_without_replacement(64, 50), ia[i], "torch-fidelity subset {i} of A");
        assert_eq!(rng.choice_without_replacement(80, 50), ib[i], "torch-fidelity subset {i} of B");
    }
    let options = KidOptions { subsets: 10, subset_size: 50, seed: 2020, style: KidStyle::TorchFidelity };
    let tf = kid(&a, &b, &options).unwrap();
    let want = cases.f64s("kid.tf.subset_values");
    for i in 0..10 {
        assert_rel(&format!("torch-fidelity subset {i}"), tf.subset_values[i], want[i], 1e-9);
        let direct = subset_mmd2(&a, &b, &ia[i], &ib[i]).unwrap();
        assert_rel(&format!("subset {i} from the stored indices"), direct, want[i], 1e-9);
    }
    assert_rel("torch-fidelity mean", tf.mean, cases.scalar("kid.tf.mean"), 1e-9);
    assert_rel("torch-fidelity std", tf.std, cases.scalar("kid.tf.std"), 1e-9);
    assert_eq!((tf.subsets, tf.subset_size, tf.seed, tf.n_a, tf.n_b), (10, 50, 2020, 64, 80));

    // clean-fid: np.random.seed(2020), B's subset then A's; m = min(64, 80, 1000) = 64.
    let (ca, cb) = (cases.indices("kid.cf.subset_idx_a"), cases.indices("kid.cf.subset_idx_b"));
    let mut rng = NumpyRandomState::new(2020);
    for i in 0..10 {
        assert_eq!(rng.choice_without_replacement(80, 64), cb[i], "clean-fid subset {i} of B");
        assert_eq!(rng.choice_without_replacement(64, 64), ca[i], "clean-fid subset {i} of A");
    }
    let cf = kid(&a, &b, &KidOptions { subsets: 10, ..KidOptions::clean_fid() }).unwrap();
    assert_eq!(cf.subset_size, 64);
    let want = cases.f64s("kid.cf.subset_values");
    for i in 0..10 {
        assert_rel(&format!("clean-fid subset {i}"), cf.subset_values[i], want[i], 1e-9);
    }
    assert_rel("clean-fid mean", cf.mean, cases.scalar("kid.cf.mean"), 1e-9);
}

#[test]
fn kid_defaults_and_refusals() {
    let cases = Cases::load();
    let (a, b) = (cases.features("fid.feats_a"), cases.features("fid.feats_b"));
    assert_eq!(
        KidOptions::default(),
        KidOptions { subsets: 100, subset_size: 1000, seed: 2020, style: KidStyle::TorchFidelity }
    );
    let err = kid(&a, &b, &KidOptions::default()).unwrap_err();
    assert_eq!(err, FidError::SubsetTooLarge { subset_size: 1000, n_a: 64, n_b: 80 });
    let cf = kid(&a, &b, &KidOptions::clean_fid()).unwrap();
    assert_eq!((cf.subsets, cf.subset_size, cf.subset_values.len()), (100, 64, 100));
    eprintln!("clean-fid defaults: KID {:.6} ± {:.6} (100 subsets of 64)", cf.mean, cf.std);
    let zero = KidOptions { subsets: 0, ..KidOptions::clean_fid() };
    assert!(matches!(kid(&a, &b, &zero), Err(FidError::KidOptions(_))));
}

// ---------------------------------------------------------------- weights files

/// One stored tensor: name, dtype, shape, little-endian bytes.
type RawTensor = (String, Dtype, Vec<usize>, Vec<u8>);

/// Writes a copy of the fixture weights with `edit` applied to its tensor list.
fn variant(dir: &Path, file: &str, edit: &dyn Fn(&mut Vec<RawTensor>)) -> PathBuf {
    let bytes = std::fs::read(weights_path()).unwrap();
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let mut list: Vec<RawTensor> =
        st.iter().map(|(n, v)| (n.to_string(), v.dtype(), v.shape().to_vec(), v.data().to_vec())).collect();
    edit(&mut list);
    let views: Vec<(String, TensorView)> =
        list.iter().map(|(n, d, s, b)| (n.clone(), TensorView::new(*d, s.clone(), b).unwrap())).collect();
    let path = dir.join(file);
    std::fs::write(&path, safetensors::serialize(views, None).unwrap()).unwrap();
    path
}

fn f32_bytes(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

fn assert_weights_error(path: &Path, needle: &str) {
    let err = InceptionV3::load(path, &Device::flex()).expect_err(needle);
    let text = err.to_string();
    assert!(text.starts_with(&path.display().to_string()), "{text}");
    assert!(text.contains(needle), "{text} does not contain {needle}");
    assert!(!text.contains('\n'), "{text}");
    assert_eq!(exit_code(&err.into_anyhow()), 2, "a weights problem exits with code 2");
}

#[test]
fn loader_reads_both_storage_forms_and_names_file_and_tensor_in_errors() {
    let dir = tempfile::tempdir().unwrap();
    let fixture = InceptionWeights::read(&weights_path()).unwrap();
    assert_eq!(fixture.tensors.len(), 470, "94 BasicConv2d × 5 tensors");
    assert_eq!(fixture.sha256, sha256_hex(&std::fs::read(weights_path()).unwrap()));
    // The storage rule: int8 q times the f32 scale, one f32 multiplication.
    let raw = std::fs::read(weights_path()).unwrap();
    let st = SafeTensors::deserialize(&raw).unwrap();
    let q = st.tensor("Mixed_6e.branch1x1.conv.weight").unwrap();
    assert_eq!(q.dtype(), Dtype::I8);
    let scale_bytes = st.tensor("Mixed_6e.branch1x1.conv.weight.__scale__").unwrap().data().to_vec();
    let scale = f32::from_le_bytes(scale_bytes.try_into().unwrap());
    let want: Vec<f32> = q.data().iter().map(|&b| b as i8 as f32 * scale).collect();
    assert_eq!(fixture.tensors["Mixed_6e.branch1x1.conv.weight"].data, want);

    // Plain f32 (the converted .pth form), with fc.* and num_batches_tracked present: loads, same tensors.
    let plain = variant(dir.path(), "plain.safetensors", &|l| {
        l.clear();
        for (name, t) in &fixture.tensors {
            l.push((name.clone(), Dtype::F32, t.shape.clone(), f32_bytes(&t.data)));
        }
        l.push(("fc.weight".into(), Dtype::F32, vec![2, 2], f32_bytes(&[0.0; 4])));
        l.push(("fc.bias".into(), Dtype::F32, vec![2], f32_bytes(&[0.0; 2])));
        l.push(("Mixed_5b.branch1x1.bn.num_batches_tracked".into(), Dtype::I64, vec![], 7i64.to_le_bytes().to_vec()));
    });
    let loaded = InceptionWeights::read(&plain).unwrap();
    assert_eq!(loaded.tensors, fixture.tensors);
    assert!(InceptionV3::load(&plain, &Device::flex()).is_ok());

    let drop = |name: &'static str| move |l: &mut Vec<RawTensor>| l.retain(|t| t.0 != name);
    let p = variant(dir.path(), "missing.safetensors", &drop("Mixed_7c.branch_pool.bn.running_var"));
    assert_weights_error(&p, "missing tensor Mixed_7c.branch_pool.bn.running_var");
    let p = variant(dir.path(), "noscale.safetensors", &drop("Mixed_5b.branch1x1.conv.weight.__scale__"));
    assert_weights_error(
        &p,
        "tensor Mixed_5b.branch1x1.conv.weight: int8 without its Mixed_5b.branch1x1.conv.weight.__scale__ partner",
    );
    let p = variant(dir.path(), "shape.safetensors", &|l| {
        let t = l.iter_mut().find(|t| t.0 == "Conv2d_2a_3x3.bn.bias").unwrap();
        (t.2, t.3) = (vec![31], f32_bytes(&[0.0; 31]));
    });
    assert_weights_error(&p, "tensor Conv2d_2a_3x3.bn.bias has shape [31]; the FID Inception needs [32]");
    let p = variant(dir.path(), "extra.safetensors", &|l| {
        l.push(("AuxLogits.fc.weight".into(), Dtype::F32, vec![2], f32_bytes(&[0.0; 2])));
    });
    assert_weights_error(&p, "unexpected tensor AuxLogits.fc.weight");
    let p = variant(dir.path(), "f16.safetensors", &|l| {
        let t = l.iter_mut().find(|t| t.0 == "Conv2d_2a_3x3.bn.bias").unwrap();
        (t.1, t.3) = (Dtype::F16, vec![0; 64]);
    });
    assert_weights_error(&p, "tensor Conv2d_2a_3x3.bn.bias has dtype F16");
    let p = variant(dir.path(), "nan.safetensors", &|l| {
        let t = l.iter_mut().find(|t| t.0 == "Mixed_6a.branch3x3.bn.running_var").unwrap();
        t.3[..4].copy_from_slice(&f32::NAN.to_le_bytes());
    });
    assert_weights_error(&p, "tensor Mixed_6a.branch3x3.bn.running_var holds a non-finite value");
    let p = dir.path().join("garbage.safetensors");
    std::fs::write(&p, b"not a safetensors file").unwrap();
    assert_weights_error(&p, "not a safetensors file");
    assert_weights_error(&dir.path().join("absent.safetensors"), "cannot read");
}

// ---------------------------------------------------------------- conversion of pytorch-fid's .pth

fn python3() -> Option<&'static str> {
    let ok = Command::new("python3").args(["-c", "import zipfile, pickle"]).output().map(|o| o.status.success());
    ok.unwrap_or(false).then_some("python3")
}

/// Writes a PyTorch checkpoint of an f32 safetensors file without torch, in the zip format (`zip`), the legacy
/// pre-1.6 format (`legacy`), or as a pickle that calls os.system (`evil`); `wrongfc` is `zip` with a 1000-class
/// classifier. Stand-in `torch` modules make the pickle name the globals torch.save writes. Besides the pool3
/// tensors, it adds `fc.weight` [1008, 2048] and `fc.bias` (zeros) and an int64 `num_batches_tracked` per BatchNorm,
/// stores one bias as float64, one 1×1 conv weight as a transposed (non-contiguous) view, and two BatchNorm vectors
/// as views at offsets into one shared storage.
const MAKE_PTH: &str = r#"
import collections, io, json, pickle, struct, sys, types, zipfile
src, dst, mode = sys.argv[1:4]
torch = types.ModuleType('torch'); tu = types.ModuleType('torch._utils')
def _rebuild_tensor_v2(*args): raise RuntimeError('stand-in only')
_rebuild_tensor_v2.__module__ = 'torch._utils'; tu._rebuild_tensor_v2 = _rebuild_tensor_v2
def storage_class(name):
    c = type(name, (), {}); c.__module__ = 'torch'; setattr(torch, name, c); return c
Float, Double, Long = storage_class('FloatStorage'), storage_class('DoubleStorage'), storage_class('LongStorage')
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
def data_of(name):
    a, b = header[name]['data_offsets']; return body[a:b]
shared = ('Conv2d_1a_3x3.bn.weight', 'Conv2d_1a_3x3.bn.bias')
state = collections.OrderedDict()
for name in sorted(header):
    shape, data = header[name]['shape'], data_of(name); k = len(data) // 4
    if name in shared:
        continue
    if name == 'Conv2d_2a_3x3.bn.bias':
        state[name] = T(Storage(Double, struct.pack(f'<{k}d', *struct.unpack(f'<{k}f', data)), k), 0, shape, strides(shape))
    elif name == 'Conv2d_3b_1x1.conv.weight':
        o, i = shape[0], shape[1]; v = struct.unpack(f'<{k}f', data)
        tr = [v[a * i + b] for b in range(i) for a in range(o)]
        state[name] = T(Storage(Float, struct.pack(f'<{k}f', *tr), k), 0, shape, (1, o, 1, 1))
    else:
        state[name] = T(Storage(Float, data, k), 0, shape, strides(shape))
    if name.endswith('.bn.running_var'):
        state[name[:-len('running_var')] + 'num_batches_tracked'] = T(Storage(Long, struct.pack('<q', 7), 1), 0, (), ())
da, db = data_of(shared[0]), data_of(shared[1]); st = Storage(Float, da + db, (len(da) + len(db)) // 4)
state[shared[0]] = T(st, 0, header[shared[0]]['shape'], (1,)); state[shared[1]] = T(st, len(da) // 4, header[shared[1]]['shape'], (1,))
rows = 1000 if mode == 'wrongfc' else 1008
state['fc.weight'] = T(Storage(Float, bytes(4 * rows * 2048), rows * 2048), 0, (rows, 2048), (2048, 1))
state['fc.bias'] = T(Storage(Float, bytes(4 * rows), rows), 0, (rows,), (1,))
legacy = mode == 'legacy'
class P(pickle.Pickler):
    def persistent_id(self, obj):
        if not isinstance(obj, Storage): return None
        return ('storage', obj.cls, obj.key, 'cpu', obj.numel) + ((None,) if legacy else ())
buf = io.BytesIO()
if legacy:
    for obj in (0x1950a86a20f9469cfc6c, 1001, {'protocol_version': 1001, 'little_endian': True, 'type_sizes': {'short': 2, 'int': 4, 'long': 4}}):
        pickle.dump(obj, buf, protocol=2)
    P(buf, protocol=2).dump(state)
    used = sorted({t.args[0].key for t in state.values()}, key=int)
    pickle.dump(used, buf, protocol=2)
    for key in used:
        s = storages[int(key)]; buf.write(struct.pack('<q', s.numel)); buf.write(s.data)
    open(dst, 'wb').write(buf.getvalue())
else:
    if mode == 'evil':
        buf.write(b'\x80\x02cos\nsystem\nX\x04\x00\x00\x00trueq\x00\x85R.')
    else:
        P(buf, protocol=2).dump(state)
    with zipfile.ZipFile(dst, 'w') as z:
        z.writestr('archive/data.pkl', buf.getvalue()); z.writestr('archive/byteorder', 'little'); z.writestr('archive/version', '3\n')
        for s in storages: z.writestr(f'archive/data/{s.key}', s.data)
"#;

#[test]
fn converter_reads_zip_and_legacy_checkpoints_without_torch() {
    let Some(python) = python3() else {
        eprintln!("skipping: python3 is not available");
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/convert_inception.py");
    let run = |args: &[&str]| Command::new(python).args(args).output().expect("python3 runs");
    let fixture = InceptionWeights::read(&weights_path()).unwrap();
    let plain = variant(dir.path(), "plain.safetensors", &|l| {
        l.clear();
        for (name, t) in &fixture.tensors {
            l.push((name.clone(), Dtype::F32, t.shape.clone(), f32_bytes(&t.data)));
        }
    });
    let make = |mode: &str| {
        let pth = dir.path().join(format!("{mode}.pth"));
        let out = run(&["-c", MAKE_PTH, plain.to_str().unwrap(), pth.to_str().unwrap(), mode]);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        pth
    };
    for (mode, flags) in [("zip", vec![]), ("legacy", vec![]), ("zip", vec!["--no-verify"])] {
        let pth = make(mode);
        let converted = dir.path().join(format!("{mode}{}.safetensors", flags.len()));
        let mut args = vec![script.to_str().unwrap()];
        args.extend(&flags);
        args.extend([pth.to_str().unwrap(), converted.to_str().unwrap()]);
        let out = run(&args);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "{stderr}");
        eprintln!("{mode} {flags:?}: {} | {}", String::from_utf8_lossy(&out.stdout).trim(), stderr.trim());
        assert_eq!(stderr.contains("does not start with 6726825d"), flags.is_empty(), "{stderr}");
        let loaded = InceptionWeights::read(&converted).unwrap();
        assert_eq!(loaded.tensors, fixture.tensors, "{mode}: the converted tensors are the original ones");
        let raw = std::fs::read(&converted).unwrap();
        let (_, header) = SafeTensors::read_metadata(&raw).unwrap();
        let meta = header.metadata().clone().unwrap();
        assert_eq!(meta["source_sha256"], sha256_hex(&std::fs::read(&pth).unwrap()));
        assert_eq!(
            meta["sha256_prefix_check"],
            if flags.is_empty() { "mismatch (6726825d)" } else { "skipped (6726825d)" }
        );
        assert!(SafeTensors::deserialize(&raw)
            .unwrap()
            .names()
            .iter()
            .all(|n| !n.starts_with("fc.") && !n.ends_with("num_batches_tracked")));
        assert!(InceptionV3::load(&converted, &Device::flex()).is_ok(), "{mode}: the strict loader accepts it");
    }
    for (mode, needle) in [("evil", "refusing to load os.system"), ("wrongfc", "fc.weight has shape [1000, 2048]")] {
        let pth = make(mode);
        let target = dir.path().join(format!("{mode}.safetensors"));
        let out = run(&[script.to_str().unwrap(), pth.to_str().unwrap(), target.to_str().unwrap()]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{stderr}");
        assert!(stderr.contains(needle), "{stderr}");
        assert!(!target.exists(), "nothing is written on failure");
    }
}

// ---------------------------------------------------------------- command line

#[test]
fn bench_inception_rejects_a_bad_weights_file_with_exit_code_2() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.safetensors");
    std::fs::write(&bad, b"nope").unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_avatarback"))
        .args(["bench", "inception", "--weights", bad.to_str().unwrap(), "--repeats", "1"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
    assert!(stderr.contains("bad.safetensors") && stderr.contains("not a safetensors file"), "{stderr}");
}
