//! Conformance and unit tests of the dual discriminator and the GAN losses (`avatarback::prior::discriminator`,
//! `avatarback::prior::gan_loss`).
//!
//! The conformance tests load `tests/fixtures/panohead/disc_tiny.safetensors` (made by PanoHead's own
//! `MaskDualDiscriminatorV2` and `StyleGAN2Loss`, see `DISC_README.md` there) or the file named by
//! `AVATARBACK_DISC_FIXTURE`, take every setting from it (sizes and widths from the weights, batch from the inputs,
//! blur sigmas, image counts, gains, gammas, nrr and loss kwargs from the metadata) and compare part A (D at each
//! blur sigma: logits, losses, intermediates, input and parameter gradients, R1) and part B (the loss phases
//! Gmain, Dmain, Dreg and their gradients). Every comparison prints max |got − want| / max |want|; the tolerances
//! are in [`Tol`].

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use avatarback::prior::discriminator::{DiscArchitecture, DiscInput, DualDiscriminator};
use avatarback::prior::gan_loss::{self, blur::blur, GanLossConfig, LazyRegularisation};
use avatarback::prior::layers::softplus;
use avatarback::prior::weights::{HostTensor, WeightMap};
use burn::prelude::*;
use burn::tensor::{Gradients, TensorData};
use serde_json::Value;

/// Tolerances, as max |got − want| ≤ tol × max |want| per tensor. The issue asks 1e-5 for everything, and the port
/// reaches it everywhere except the R1 gradients of the block parameters (before the minibatch stddev). Those reach
/// R1 only through the curvature of √(var + 1e-8), large where two group members nearly agree, so float32 rounding
/// of the forward activations is amplified there: run in float64, the port shows PanoHead's own float32 values off
/// the exact result by 2.7e-4 (part A) and 1.4e-3 (part B), as the fixture README measured with an independent
/// float64 implementation, and the port's float32 values by up to 1.2e-3 / 2.7e-3
/// ([`float64_port_deviates_from_panohead_as_the_exact_maths_does`]). Comparing two float32 results, those
/// tolerances cover the sum of both errors.
struct Tol;

impl Tol {
    /// Logits, softplus losses, objectives, blurred images, activations.
    const FORWARD: f32 = 1e-5;
    /// First-order gradients (inputs and parameters).
    const GRAD: f32 = 1e-5;
    /// R1 input gradients, penalties, `loss_Dr1`, `D_reg`, Dreg objective.
    const R1: f32 = 1e-5;
    /// R1 parameter gradients of the epilogue and the mapping.
    const R1_LATE: f32 = 1e-5;
    /// R1 parameter gradients of block weights (README's recommendation: 2e-3; measured up to 1.5e-3).
    const R1_BLOCK_WEIGHT: f32 = 5e-3;
    /// R1 parameter gradients of block biases, which reach R1 through that curvature alone (README: 1e-2).
    const R1_BLOCK_BIAS: f32 = 1e-2;
    /// The block-bias errors against the largest R1 gradient of the phase over all parameters (README: 1e-4;
    /// PanoHead float32 reaches 1.1e-5 on that scale).
    const R1_BIAS_OF_LARGEST: f32 = 1e-4;
}

const VENDORED: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/panohead/disc_tiny.safetensors");

fn fixture_path() -> PathBuf {
    match std::env::var("AVATARBACK_DISC_FIXTURE") {
        Ok(p) if !p.trim().is_empty() => PathBuf::from(p.trim()),
        _ => PathBuf::from(VENDORED),
    }
}

/// Every tensor of the fixture by its full name, and the metadata as JSON.
struct Fixture {
    path: PathBuf,
    tensors: HashMap<String, (Vec<usize>, Vec<f32>)>,
    meta: HashMap<String, Value>,
}

impl Fixture {
    fn load() -> Self {
        let path = fixture_path();
        let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let (_, header) = safetensors::SafeTensors::read_metadata(&bytes).unwrap();
        let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
        let mut tensors = HashMap::new();
        for (name, view) in st.tensors() {
            assert_eq!(view.dtype(), safetensors::Dtype::F32, "{name}");
            let data = view.data().chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect();
            tensors.insert(name, (view.shape().to_vec(), data));
        }
        let meta = header.metadata().clone().unwrap_or_default();
        let meta = meta.into_iter().map(|(k, v)| (k, serde_json::from_str(&v).unwrap_or(Value::String(v)))).collect();
        eprintln!("fixture {}", path.display());
        Self { path, tensors, meta }
    }

    fn get(&self, name: &str) -> &(Vec<usize>, Vec<f32>) {
        self.tensors.get(name).unwrap_or_else(|| panic!("fixture lacks {name}"))
    }

    fn has(&self, name: &str) -> bool {
        self.tensors.contains_key(name)
    }

    fn tensor<const D: usize>(&self, name: &str, device: &Device) -> Tensor<D> {
        let (shape, data) = self.get(name);
        Tensor::from_data(TensorData::new(data.clone(), shape.clone()), device)
    }

    fn meta(&self, key: &str) -> &Value {
        self.meta.get(key).unwrap_or_else(|| panic!("fixture metadata lacks {key}"))
    }

    fn blur_sigmas(&self) -> Vec<f64> {
        self.meta("blur_sigmas").as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect()
    }

    fn gain(&self, phase: &str) -> f32 {
        self.meta("gains")[phase].as_f64().unwrap() as f32
    }

    fn loss_config(&self) -> GanLossConfig {
        let cfg = GanLossConfig::from_kwargs(self.meta("loss_kwargs"), self.meta.get("G_rendering_kwargs_stub"));
        assert_eq!(cfg.r1_gamma as f64, self.meta("r1_gamma").as_f64().unwrap());
        assert_eq!(cfg.r1_gamma_seg as f64, self.meta("r1_gamma_seg").as_f64().unwrap());
        cfg
    }

    fn names(&self, key: &str) -> Vec<String> {
        self.meta(key).as_array().unwrap().iter().map(|v| v.as_str().unwrap().to_string()).collect()
    }

    /// Keys under `prefix` with the prefix removed, sorted.
    fn suffixes(&self, prefix: &str) -> Vec<String> {
        let mut v: Vec<String> =
            self.tensors.keys().filter_map(|k| k.strip_prefix(prefix).map(str::to_string)).collect();
        v.sort();
        v
    }

    fn disc(&self, device: &Device) -> DualDiscriminator {
        DualDiscriminator::load(&self.path, device).expect("fixture discriminator loads")
    }

    fn fake(&self, device: &Device) -> DiscInput {
        DiscInput {
            image: self.tensor("in.image", device),
            image_raw: self.tensor("in.image_raw", device),
            image_mask: self.tensor("in.image_mask", device),
        }
    }
}

fn host<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().convert::<f32>().try_into_vec::<f32>().unwrap()
}

/// The largest ratio seen per quantity, printed at the end of a test.
#[derive(Default)]
struct Report(BTreeMap<String, f32>);

impl Report {
    /// Asserts max |got − want| ≤ tol × max |want| and records the ratio under `class`.
    fn check(&mut self, class: &str, name: &str, got: &[f32], want: &[f32], tol: f32) {
        assert_eq!(got.len(), want.len(), "{name}: length");
        let scale = want.iter().fold(0.0f32, |m, v| m.max(v.abs())).max(1e-30);
        let err = max_abs_diff(got, want);
        let ratio = err / scale;
        eprintln!("  {name}: max abs err {err:.3e}, max |ref| {scale:.3e}, ratio {ratio:.3e}");
        assert!(ratio <= tol, "{name}: error {err:e} exceeds {tol:e} x {scale:e}");
        self.record(class, ratio);
    }

    fn record(&mut self, class: &str, ratio: f32) {
        let e = self.0.entry(class.to_string()).or_insert(0.0);
        *e = e.max(ratio);
    }

    fn print(&self, title: &str) {
        eprintln!("== {title}: largest max|err|/max|ref| per quantity");
        for (k, v) in &self.0 {
            eprintln!("   {k:<28} {v:.2e}");
        }
    }
}

/// The tolerance class and tolerance of an R1 parameter gradient.
fn r1_param_class(name: &str) -> (&'static str, f32) {
    if name.starts_with("b4.") || name.starts_with("mapping.") {
        ("r1 grad epilogue+mapping", Tol::R1_LATE)
    } else if name.ends_with(".bias") {
        ("r1 grad block biases", Tol::R1_BLOCK_BIAS)
    } else {
        ("r1 grad block weights", Tol::R1_BLOCK_WEIGHT)
    }
}

/// Compares the fixture's `{prefix}{param}` gradients; a parameter burn left without a gradient counts as zeros.
fn check_param_grads(r: &mut Report, f: &Fixture, d: &DualDiscriminator, grads: &Gradients, prefix: &str, r1: bool) {
    let names = f.suffixes(prefix);
    assert!(!names.is_empty(), "no {prefix}* in the fixture");
    let largest =
        names.iter().flat_map(|n| f.get(&format!("{prefix}{n}")).1.iter()).fold(0.0f32, |m, v| m.max(v.abs()));
    for name in names {
        let want = &f.get(&format!("{prefix}{name}")).1;
        let got = d.param_grad(&name, grads).unwrap_or_else(|| vec![0.0; want.len()]);
        if want.iter().all(|v| *v == 0.0) {
            assert!(got.iter().all(|v| *v == 0.0), "{prefix}{name} must be exactly zero");
            eprintln!("  {prefix}{name}: exactly zero, as in PanoHead");
            continue;
        }
        let (class, tol) = if r1 { r1_param_class(&name) } else { ("first-order param grads", Tol::GRAD) };
        r.check(class, &format!("{prefix}{name}"), &got, want, tol);
        if class == "r1 grad block biases" {
            // The README's second scale for these: the largest gradient of the phase over all parameters.
            let ratio = max_abs_diff(&got, want) / largest;
            assert!(ratio <= Tol::R1_BIAS_OF_LARGEST, "{prefix}{name}: {ratio:e} of the largest gradient");
            r.record(&format!("{class}, largest-grad scale"), ratio);
        }
    }
}

fn max_abs_diff(got: &[f32], want: &[f32]) -> f32 {
    got.iter().zip(want).map(|(g, w)| (g - w).abs()).fold(0.0f32, |m, e| if e > m || e.is_nan() { e } else { m })
}

/// Part A for blur index k: D via `run_D` on the `in.*` batch, its input and parameter gradients, and R1.
fn part_a(r: &mut Report, f: &Fixture, device: &Device, k: usize, sigma: f64, with_params: bool) {
    let p = format!("d.blur{k}.");
    let d = f.disc(device);
    let c = f.tensor::<2>("in.c", device);
    let fake = f.fake(device);
    let input = DiscInput {
        image: fake.image.clone().require_grad(),
        image_raw: fake.image_raw.clone().require_grad(),
        image_mask: fake.image_mask.clone().require_grad(),
    };
    let (seen, logits) = gan_loss::run_d(&d, &input, c.clone(), sigma);
    let out = |n: &str| f.get(&format!("{p}out.{n}")).1.clone();
    r.check("logits", &format!("{p}out.logits"), &host(logits.clone()), &out("logits"), Tol::FORWARD);
    if f.has(&format!("{p}out.image_blurred")) {
        r.check("blurred image", "image_blurred", &host(seen.image.clone()), &out("image_blurred"), Tol::FORWARD);
    }
    let sp_neg = softplus(logits.clone().neg());
    let sp_pos = softplus(logits.clone());
    r.check("softplus losses", "softplus_neg", &host(sp_neg.clone()), &out("softplus_neg"), Tol::FORWARD);
    r.check("softplus losses", "softplus_pos", &host(sp_pos.clone()), &out("softplus_pos"), Tol::FORWARD);
    r.check("softplus losses", "loss_G", &host(sp_neg.clone().mean()), &out("loss_G"), Tol::FORWARD);
    r.check("softplus losses", "loss_D_real", &host(sp_neg.mean()), &out("loss_D_real"), Tol::FORWARD);
    r.check("softplus losses", "loss_D_fake", &host(sp_pos.mean()), &out("loss_D_fake"), Tol::FORWARD);
    if k == 0 {
        check_activations(r, f, &d, &seen, c.clone());
    }
    let grads = logits.sum().backward();
    for (name, leaf) in [("image", &input.image), ("image_raw", &input.image_raw), ("image_mask", &input.image_mask)] {
        let want = &f.get(&format!("{p}grad.{name}")).1;
        r.check(
            "first-order input grads",
            &format!("{p}grad.{name}"),
            &host(leaf.grad(&grads).unwrap()),
            want,
            Tol::GRAD,
        );
    }
    if with_params {
        for name in f.names("named_params") {
            let want = &f.get(&format!("{p}grad.{name}")).1;
            let got = d.param_grad(&name, &grads).expect("first-order gradient");
            r.check("first-order param grads", &format!("{p}grad.{name}"), &got, want, Tol::GRAD);
        }
    }
    part_a_r1(r, f, &d, &gan_loss::phases::blurred(&fake, sigma), c, &p, with_params);
}

/// Part A's R1: the penalty on the blurred `in.*` batch, and d mean(loss_Dr1) / d params.
fn part_a_r1(
    r: &mut Report,
    f: &Fixture,
    d: &DualDiscriminator,
    seen: &DiscInput,
    c: Tensor<2>,
    p: &str,
    params: bool,
) {
    let cfg = f.loss_config();
    let r1 = gan_loss::r1_penalty(d, seen, c);
    let out = |n: &str| f.get(&format!("{p}out.{n}")).1.clone();
    r.check("r1 input grad, penalties", "r1_grad_image", &host(r1.grads.image.clone()), &out("r1_grad_image"), Tol::R1);
    r.check("r1 input grad, penalties", "r1_penalty", &host(r1.penalty.clone()), &out("r1_penalty"), Tol::R1);
    r.check(
        "r1 input grad, penalties",
        "r1_penalty_seg",
        &host(r1.penalty_seg.clone()),
        &out("r1_penalty_seg"),
        Tol::R1,
    );
    let loss = r1.loss(cfg.r1_gamma, cfg.r1_gamma_seg);
    r.check("r1 input grad, penalties", "loss_Dr1", &host(loss.clone()), &out("loss_Dr1"), Tol::R1);
    let mean = loss.mean();
    r.check("r1 input grad, penalties", "loss_Dr1_mean", &host(mean.clone()), &out("loss_Dr1_mean"), Tol::R1);
    if params {
        let grads = mean.backward();
        check_param_grads(r, f, d, &grads, &format!("{p}grad_r1."), true);
        assert!(d.param_grad("b4.out.bias", &grads).is_none(), "R1 gives b4.out.bias no gradient");
    }
}

/// The intermediates stored for blur 0.
fn check_activations(r: &mut Report, f: &Fixture, d: &DualDiscriminator, seen: &DiscInput, c: Tensor<2>) {
    let t = d.forward_traced(seen, c);
    let act = |n: &str| f.get(&format!("d.blur0.act.{n}")).1.clone();
    r.check("activations", "act.d_input", &host(t.d_input.clone()), &act("d_input"), Tol::FORWARD);
    for (res, x) in d.arch.block_resolutions.iter().zip(&t.block_outputs) {
        r.check("activations", &format!("act.x_b{res}"), &host(x.clone()), &act(&format!("x_b{res}")), Tol::FORWARD);
    }
    let e = &t.epilogue;
    r.check("activations", "act.b4_mbstd", &host(e.mbstd.clone()), &act("b4_mbstd"), Tol::FORWARD);
    r.check("activations", "act.b4_conv", &host(e.conv.clone()), &act("b4_conv"), Tol::FORWARD);
    r.check("activations", "act.b4_fc", &host(e.fc.clone()), &act("b4_fc"), Tol::FORWARD);
    r.check("activations", "act.b4_out", &host(e.out.clone()), &act("b4_out"), Tol::FORWARD);
    r.check("activations", "act.cmap", &host(e.cmap.clone()), &act("cmap"), Tol::FORWARD);
    r.check("logits", "traced logits", &host(t.logits.clone()), &f.get("d.blur0.out.logits").1, Tol::FORWARD);
}

/// Part B for blur index k: `accumulate_gradients` for Gmain, Dmain and Dreg at the stored image count.
fn part_b(r: &mut Report, f: &Fixture, device: &Device, k: usize) {
    let p = format!("l.blur{k}.");
    let cfg = f.loss_config();
    let nimg = f.meta("cur_nimgs_part_b")[k].as_u64().unwrap();
    let sched = cfg.schedule(nimg);
    let stored = &f.meta("schedule_part_b")[k];
    assert_eq!(sched.blur_sigma, stored["blur_sigma"].as_f64().unwrap());
    assert_eq!(sched.blur_sigma, f.blur_sigmas()[k]);
    assert_eq!(sched.neural_rendering_resolution as u64, stored["neural_rendering_resolution"].as_u64().unwrap());
    let want = |n: &str| f.get(&format!("{p}{n}")).1.clone();
    let (gen_c, real_c) = (f.tensor::<2>("in.c", device), f.tensor::<2>("in.real_c", device));
    let real = gan_loss::real_images(
        f.tensor("in.real_img", device),
        f.tensor("in.real_seg", device),
        sched.neural_rendering_resolution,
        sched.blur_sigma,
        &cfg,
    );
    r.check("real dict", "real_image_raw", &host(real.image_raw.clone()), &want("real_image_raw"), Tol::FORWARD);
    r.check("real dict", "real_image_mask", &host(real.image_mask.clone()), &want("real_image_mask"), Tol::FORWARD);

    // Gmain.
    let d = f.disc(device);
    let fake = f.fake(device);
    let leaves = DiscInput {
        image: fake.image.clone().require_grad(),
        image_raw: fake.image_raw.clone().require_grad(),
        image_mask: fake.image_mask.clone().require_grad(),
    };
    let delta_c = stub_delta_c(f, device).require_grad();
    let g =
        gan_loss::g_main(&d, &leaves, gen_c.clone(), Some(delta_c.clone()), sched.blur_sigma, &cfg, f.gain("Gmain"));
    r.check("logits", "Gmain.scores_fake", &host(g.scores_fake.clone()), &want("Gmain.scores_fake"), Tol::FORWARD);
    assert_eq!(host(g.scores_fake.clone().sign()), want("Gmain.signs_fake"));
    r.check("softplus losses", "Gmain.G_loss", &host(g.g_loss.clone()), &want("Gmain.G_loss"), Tol::FORWARD);
    let trans = host(g.trans_reg_loss.clone());
    r.check("softplus losses", "Gmain.G_trans_reg_loss", &trans, &want("Gmain.G_trans_reg_loss"), Tol::FORWARD);
    r.check("objectives", "Gmain.objective", &host(g.objective.clone()), &want("Gmain.objective"), Tol::FORWARD);
    let grads = g.objective.backward();
    let pairs =
        [("fake_image", &leaves.image), ("fake_image_raw", &leaves.image_raw), ("fake_image_mask", &leaves.image_mask)];
    for (name, leaf) in pairs {
        let got = host(leaf.grad(&grads).unwrap());
        r.check(
            "first-order input grads",
            &format!("Gmain.grad.{name}"),
            &got,
            &want(&format!("Gmain.grad.{name}")),
            Tol::GRAD,
        );
    }
    let got = host(delta_c.grad(&grads).unwrap());
    r.check("first-order input grads", "Gmain.grad.delta_c", &got, &want("Gmain.grad.delta_c"), Tol::GRAD);

    // Dmain.
    let d = f.disc(device);
    let dm = gan_loss::d_main(&d, &fake, gen_c, &real, real_c.clone(), sched.blur_sigma, f.gain("Dmain"));
    r.check("logits", "Dmain.scores_fake", &host(dm.scores_fake.clone()), &want("Dmain.scores_fake"), Tol::FORWARD);
    r.check("logits", "Dmain.scores_real", &host(dm.scores_real.clone()), &want("Dmain.scores_real"), Tol::FORWARD);
    assert_eq!(host(dm.scores_real.clone().sign()), want("Dmain.signs_real"));
    r.check("softplus losses", "Dmain.D_loss", &host(dm.d_loss.clone()), &want("Dmain.D_loss"), Tol::FORWARD);
    r.check("objectives", "Dmain.objective", &host(dm.objective.clone()), &want("Dmain.objective"), Tol::FORWARD);
    let grads = dm.objective.backward();
    check_param_grads(r, f, &d, &grads, &format!("{p}Dmain.grad."), false);

    // Dreg.
    let d = f.disc(device);
    let dr = gan_loss::d_reg(&d, &real, real_c, sched.blur_sigma, &cfg, f.gain("Dreg"));
    r.check("logits", "Dreg.scores_real", &host(dr.r1.logits.clone()), &want("Dreg.scores_real"), Tol::FORWARD);
    r.check(
        "r1 input grad, penalties",
        "Dreg.r1_penalty",
        &host(dr.r1.penalty.clone()),
        &want("Dreg.r1_penalty"),
        Tol::R1,
    );
    let seg = host(dr.r1.penalty_seg.clone());
    r.check("r1 input grad, penalties", "Dreg.r1_penalty_seg", &seg, &want("Dreg.r1_penalty_seg"), Tol::R1);
    r.check("r1 input grad, penalties", "Dreg.D_reg", &host(dr.d_reg.clone()), &want("Dreg.D_reg"), Tol::R1);
    r.check(
        "r1 input grad, penalties",
        "Dreg.objective",
        &host(dr.objective.clone()),
        &want("Dreg.objective"),
        Tol::R1,
    );
    let grads = dr.objective.backward();
    check_param_grads(r, f, &d, &grads, &format!("{p}Dreg.grad."), true);
    for name in f.meta("params_without_grad")["Dreg"].as_array().unwrap() {
        let name = name.as_str().unwrap();
        assert!(d.param_grad(name, &grads).is_none(), "Dreg must leave {name} without a gradient");
        assert!(!f.has(&format!("{p}Dreg.grad.{name}")));
    }
}

fn stub_delta_c(f: &Fixture, device: &Device) -> Tensor<2> {
    let rows: Vec<Vec<f32>> = serde_json::from_value(f.meta("stub_delta_c").clone()).unwrap();
    let (n, w) = (rows.len(), rows[0].len());
    Tensor::from_data(TensorData::new(rows.concat(), [n, w]), device)
}

fn conformance(device: &Device, title: &str, blur_indices: &[usize]) {
    let f = Fixture::load();
    let mut r = Report::default();
    let sigmas = f.blur_sigmas();
    for &k in blur_indices {
        eprintln!("blur {k} (sigma {})", sigmas[k]);
        part_a(&mut r, &f, device, k, sigmas[k], true);
        part_b(&mut r, &f, device, k);
    }
    r.print(title);
}

#[test]
fn fixture_matches_panohead_on_flex() {
    let f = Fixture::load();
    conformance(&Device::flex().autodiff(), "flex", &(0..f.blur_sigmas().len()).collect::<Vec<_>>());
}

#[test]
fn fixture_matches_panohead_on_ndarray() {
    #[allow(deprecated)]
    let device = Device::ndarray().autodiff();
    let f = Fixture::load();
    conformance(&device, "ndarray", &(0..f.blur_sigmas().len()).collect::<Vec<_>>());
}

/// A small wgpu case: part A and part B at the first and the last blur sigma.
#[test]
fn fixture_matches_panohead_on_wgpu() {
    let Some(device) = avatarback::device::wgpu_for_tests() else { return };
    let last = Fixture::load().blur_sigmas().len() - 1;
    conformance(&device.autodiff(), "wgpu", &[0, last]);
}

// ---------------------------------------------------------------------------------------------------------------
// Loading, validation, export, initialisation.

/// `w` as a safetensors file (f32, names as they are).
fn write_weights(w: &WeightMap, path: &Path) {
    let encoded: Vec<(String, Vec<usize>, Vec<u8>)> = w
        .tensors
        .iter()
        .map(|(n, t)| (n.clone(), t.shape.clone(), t.data.iter().flat_map(|v| v.to_le_bytes()).collect()))
        .collect();
    let views: Vec<(&str, safetensors::tensor::TensorView)> = encoded
        .iter()
        .map(|(n, s, b)| {
            (n.as_str(), safetensors::tensor::TensorView::new(safetensors::Dtype::F32, s.clone(), b).unwrap())
        })
        .collect();
    std::fs::write(path, safetensors::serialize(views, Some(w.metadata.clone())).unwrap()).unwrap();
}

/// The error of loading `w` from a file, which must be an input error naming that file and `needle`.
fn assert_load_fails(w: &WeightMap, dir: &Path, file: &str, needle: &str) {
    let path = dir.join(file);
    write_weights(w, &path);
    let err = DualDiscriminator::load(&path, &Device::flex()).expect_err("a broken file must not load");
    let msg = format!("{err:#}");
    eprintln!("{file}: {msg}");
    assert!(msg.contains(file), "the error names the file: {msg}");
    assert!(msg.contains(needle), "the error names {needle}: {msg}");
    assert_eq!(avatarback::error::exit_code(&err), 2, "an input error: {msg}");
}

#[test]
fn broken_weights_are_input_errors_naming_the_file() {
    let weights = WeightMap::load(&fixture_path()).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let mut missing = weights.clone();
    missing.tensors.remove("b16.conv1.bias");
    assert_load_fails(&missing, dir.path(), "missing.safetensors", "b16.conv1.bias");
    let mut reshaped = weights.clone();
    reshaped.tensors.insert("b4.fc.weight".into(), HostTensor { shape: vec![32, 256], data: vec![0.0; 32 * 256] });
    assert_load_fails(&reshaped, dir.path(), "reshaped.safetensors", "b4.fc.weight");
    let mut extra = weights.clone();
    extra.tensors.insert("b64.sb.weight".into(), HostTensor { shape: vec![1], data: vec![0.0] });
    assert_load_fails(&extra, dir.path(), "extra.safetensors", "b64.sb.weight");
    let mut nonfinite = weights;
    nonfinite.tensors.get_mut("mapping.fc3.weight").unwrap().data[5] = f32::NAN;
    assert_load_fails(&nonfinite, dir.path(), "nan.safetensors", "mapping.fc3.weight");
    let absent = dir.path().join("absent.safetensors");
    let err = DualDiscriminator::load(&absent, &Device::flex()).unwrap_err();
    assert!(format!("{err:#}").contains("absent.safetensors"));
}

#[test]
fn architecture_is_read_from_the_file_and_matches_the_kwargs() {
    let f = Fixture::load();
    let d = f.disc(&Device::flex());
    let kw = f.meta("D_kwargs");
    let (res, base, max) =
        (kw["img_resolution"].as_u64().unwrap(), kw["channel_base"].as_u64(), kw["channel_max"].as_u64());
    let built = DiscArchitecture::from_kwargs(res as usize, base.unwrap() as usize, max.unwrap() as usize, None);
    assert_eq!(d.arch, built);
    assert_eq!(d.arch.c_dim, f.get("in.c").0[1]);
    assert_eq!(d.arch.img_resolution, f.get("in.image").0[2]);
    let params: usize = f
        .suffixes("param.")
        .iter()
        .filter(|n| !n.ends_with("resample_filter"))
        .map(|n| f.get(&format!("param.{n}")).1.len())
        .sum();
    assert_eq!(d.arch.num_params(), params);
    eprintln!("tiny discriminator: {params} parameters");
    let released = DiscArchitecture::released();
    assert_eq!(released.block_resolutions, vec![512, 256, 128, 64, 32, 16, 8]);
    assert_eq!(released.channels, vec![64, 128, 256, 512, 512, 512, 512, 512]);
    assert_eq!(released.cmap_dim, 512);
    eprintln!("released discriminator: {} parameters", released.num_params());
}

#[test]
fn export_round_trips_bit_for_bit() {
    let f = Fixture::load();
    let device = Device::flex();
    let d = f.disc(&device);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("d.safetensors");
    d.save(&path).unwrap();
    let original = WeightMap::load(&f.path).unwrap();
    let exported = WeightMap::load(&path).unwrap();
    assert_eq!(exported.tensors.keys().collect::<Vec<_>>(), original.tensors.keys().collect::<Vec<_>>());
    for (name, t) in &original.tensors {
        assert_eq!(exported.tensors[name].shape, t.shape, "{name}");
        assert_eq!(exported.tensors[name].data, t.data, "{name}");
    }
    let again = DualDiscriminator::load(&path, &device).unwrap();
    assert_eq!(again.arch, d.arch);
    let c = f.tensor::<2>("in.c", &device);
    assert_eq!(host(again.forward(&f.fake(&device), c.clone())), host(d.forward(&f.fake(&device), c)));
}

#[test]
fn random_init_follows_stylegan2_and_round_trips() {
    let arch = DiscArchitecture::from_kwargs(32, 512, 16, None);
    let device = Device::flex();
    let d = DualDiscriminator::random(&arch, 7, &device).unwrap();
    let w = d.to_weight_map();
    arch.validate(&w, Path::new("random")).unwrap();
    let stats = |name: &str| {
        let v = &w.tensors[name].data;
        let mean = v.iter().sum::<f32>() / v.len() as f32;
        (mean, (v.iter().map(|x| (x - mean).powi(2)).sum::<f32>() / v.len() as f32).sqrt())
    };
    let (_, sd) = stats("b32.conv0.weight");
    assert!((sd - 1.0).abs() < 0.1, "conv weights ~ N(0, 1): sd {sd}");
    let (_, sd) = stats("mapping.fc0.weight");
    assert!((sd - 100.0).abs() < 10.0, "mapping weights ~ N(0, 1)/0.01: sd {sd}");
    assert!(w.tensors["b4.fc.bias"].data.iter().all(|v| *v == 0.0));
    assert_eq!(w.tensors["resample_filter"].data[5], 9.0 / 64.0);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("random.safetensors");
    d.save(&path).unwrap();
    assert_eq!(DualDiscriminator::load(&path, &device).unwrap().arch, arch);
    let n = 2;
    let input = DiscInput {
        image: Tensor::random([n, 3, 32, 32], burn::tensor::Distribution::Normal(0.0, 0.5), &device),
        image_raw: Tensor::random([n, 3, 16, 16], burn::tensor::Distribution::Normal(0.0, 0.5), &device),
        image_mask: Tensor::random([n, 1, 16, 16], burn::tensor::Distribution::Uniform(0.0, 1.0), &device),
    };
    let c = Tensor::random([n, 25], burn::tensor::Distribution::Normal(0.0, 1.0), &device);
    let logits = host(d.forward(&input, c));
    assert!(logits.iter().all(|v| v.is_finite()), "{logits:?}");
}

// ---------------------------------------------------------------------------------------------------------------
// The hand-written input gradient and the loss helpers.

/// The R1 input gradient equals burn's own first-order gradient, on a random D with batch 4 (groups of 4).
#[test]
fn hand_written_input_gradient_equals_autodiff() {
    let arch = DiscArchitecture::from_kwargs(32, 512, 16, None);
    let device = Device::flex().autodiff();
    let d = DualDiscriminator::random(&arch, 3, &device).unwrap();
    let n = 4;
    let dist = burn::tensor::Distribution::Normal(0.0, 0.5);
    let input = DiscInput {
        image: Tensor::random([n, 3, 32, 32], dist, &device).require_grad(),
        image_raw: Tensor::random([n, 3, 8, 8], dist, &device).require_grad(),
        image_mask: Tensor::random([n, 1, 8, 8], burn::tensor::Distribution::Uniform(0.0, 1.0), &device).require_grad(),
    };
    let c = Tensor::random([n, 25], burn::tensor::Distribution::Normal(0.0, 1.0), &device);
    let trace = d.forward_traced(&input, c.clone());
    let ours = d.input_gradient(&trace);
    assert_eq!(host(trace.logits.clone()), host(d.forward(&input, c)));
    let grads = trace.logits.sum().backward();
    let mut r = Report::default();
    r.check("vjp", "image", &host(ours.image), &host(input.image.grad(&grads).unwrap()), 1e-5);
    r.check("vjp", "image_raw", &host(ours.image_raw), &host(input.image_raw.grad(&grads).unwrap()), 1e-5);
    r.check("vjp", "image_mask", &host(ours.image_mask), &host(input.image_mask.grad(&grads).unwrap()), 1e-5);
}

#[test]
fn blur_taps_follow_the_base_2_recipe() {
    assert!(gan_loss::blur::blur_taps(0.0).is_none());
    assert!(gan_loss::blur::blur_taps(0.33).is_none());
    let taps = gan_loss::blur::blur_taps(1.5).unwrap();
    assert_eq!(taps.len(), 9);
    let centre = 1.0 / (-4..=4).map(|k: i32| 2f64.powf(-(k as f64 / 1.5).powi(2))).sum::<f64>();
    assert!((taps[4] as f64 - centre).abs() < 1e-7);
    assert_eq!(gan_loss::blur::blur_taps(10.0).unwrap().len(), 61);
    // A constant image stays constant away from the zero-padded border.
    let x = Tensor::<4>::ones([1, 1, 16, 16], &Device::flex());
    let y = host(blur(x, 1.5));
    assert!((y[8 * 16 + 8] - 1.0).abs() < 1e-6 && y[0] < 0.9);
}

#[test]
fn schedules_and_lazy_regularisation_follow_panohead() {
    let f = Fixture::load();
    let cfg = f.loss_config();
    for stored in f.meta("schedule_part_b").as_array().unwrap() {
        let s = cfg.schedule(stored["cur_nimg"].as_u64().unwrap());
        assert_eq!(s.blur_sigma, stored["blur_sigma"].as_f64().unwrap());
        assert!((s.swapping_prob - stored["swapping_prob"].as_f64().unwrap()).abs() < 1e-12);
        assert!((s.density_noise - stored["density_noise"].as_f64().unwrap()).abs() < 1e-12);
    }
    let released = GanLossConfig::released();
    assert_eq!(released.schedule(400_000).blur_sigma, 0.0);
    let mut stage2 = released.clone();
    stage2.nrr_final = Some(128);
    assert_eq!(stage2.schedule(1_000_000).neural_rendering_resolution, 128);
    assert_eq!(stage2.schedule(500_000).neural_rendering_resolution, 96);
    let lazy = LazyRegularisation::RELEASED;
    assert_eq!(f.gain("Dreg"), lazy.gain());
    assert!(lazy.is_due(0) && lazy.is_due(32) && !lazy.is_due(17));
    let (lr, (b1, b2)) = lazy.adam_settings(0.002, (0.0, 0.99));
    assert!((lr - 0.002 * 16.0 / 17.0).abs() < 1e-15 && b1 == 0.0 && (b2 - 0.99f64.powf(16.0 / 17.0)).abs() < 1e-15);
}

// ---------------------------------------------------------------------------------------------------------------
// Float64: the R1 parameter gradients before the minibatch stddev are ill-conditioned in float32, so PanoHead's own
// values carry an error there (the fixture README measures it against an independent float64 implementation).
// The port, run in float64, must deviate from PanoHead by that same measured amount: then it computes the exact
// maths, and the looser tolerances above only absorb PanoHead's float32 rounding.

/// Set when this test binary re-runs itself in a fresh process whose CPU device computes in float64.
const F64_CHILD: &str = "AVATARBACK_DISC_F64_CHILD";
const F64_TEST: &str = "float64_port_deviates_from_panohead_as_the_exact_maths_does";

#[test]
fn float64_port_deviates_from_panohead_as_the_exact_maths_does() {
    if let Ok(out) = std::env::var(F64_CHILD) {
        return float64_child(Path::new(&out));
    }
    let dir = tempfile::tempdir().unwrap();
    let exact_path = dir.path().join("exact.json");
    let exe = std::env::current_exe().unwrap();
    let out = std::process::Command::new(exe)
        .args([F64_TEST, "--exact", "--nocapture", "--test-threads", "1"])
        .env(F64_CHILD, &exact_path)
        .output()
        .unwrap();
    assert!(out.status.success(), "float64 run failed:\n{}", String::from_utf8_lossy(&out.stderr));
    let exact: BTreeMap<String, Vec<f32>> = serde_json::from_slice(&std::fs::read(&exact_path).unwrap()).unwrap();
    let f = Fixture::load();
    let flex = r1_param_grads(&f, &Device::flex().autodiff());
    #[allow(deprecated)]
    let ndarray = r1_param_grads(&f, &Device::ndarray().autodiff());
    let to_exact = |k: &str| exact[k].clone();
    let panohead = Deviations::of(&exact, |k: &str| f.get(k).1.clone());
    let (flex, ndarray) = (Deviations::of(&flex, to_exact), Deviations::of(&ndarray, to_exact));
    let documented = f.meta("max_rel_deviation_vs_independent_fp64")["grad_r1.params"].as_f64().unwrap() as f32;
    let documented_b = &f.meta("max_rel_deviation_part_b_vs_independent_fp64");
    let documented_before = documented_b["Dreg.grad.before_mbstd"].as_f64().unwrap() as f32;
    let documented_after = documented_b["Dreg.grad.after_mbstd"].as_f64().unwrap() as f32;
    eprintln!("R1 parameter gradients, max|err|/max|ref| per tensor over the cases, against the port run in float64:");
    eprintln!("                              PanoHead f32  [README: vs its f64 ref]  port f32 flex  port f32 ndarray");
    let row = |name: &str, p: f32, doc: f32, a: f32, b: f32| {
        eprintln!("  {name:<26}  {p:.4e}    [{doc:.4e}]            {a:.4e}     {b:.4e}");
    };
    row("part A grad_r1.*", panohead.a, documented, flex.a, ndarray.a);
    row("part B Dreg, before mbstd", panohead.b_before, documented_before, flex.b_before, ndarray.b_before);
    row("part B Dreg, after mbstd", panohead.b_after, documented_after, flex.b_after, ndarray.b_after);
    let agrees = |ours: f32, documented: f32| (ours - documented).abs() <= 0.05 * documented;
    assert!(agrees(panohead.a, documented), "part A: {} vs {documented}", panohead.a);
    assert!(agrees(panohead.b_before, documented_before), "part B: {} vs {documented_before}", panohead.b_before);
    assert!(panohead.b_after <= 2.0 * documented_after, "after mbstd: {}", panohead.b_after);
    for own in [&flex, &ndarray] {
        assert!(own.a.max(own.b_before) <= Tol::R1_BLOCK_BIAS / 2.0 && own.b_after <= Tol::R1_LATE);
    }
}

/// Computes the R1 parameter gradients in float64 (on a fresh CPU device) and writes them to `out` as JSON.
fn float64_child(out: &Path) {
    let mut device = Device::flex();
    device.configure(burn::tensor::FloatDType::F64).expect("a fresh process configures the device first");
    let f = Fixture::load();
    assert_eq!(f.disc(&device).epilogue.fc.weight.val().dtype(), burn::tensor::DType::F64);
    let exact = r1_param_grads(&f, &device.autodiff());
    std::fs::write(out, serde_json::to_vec(&exact).unwrap()).unwrap();
}

/// Largest deviations of a set of R1 parameter gradients: part A, part B before and after the minibatch stddev.
struct Deviations {
    a: f32,
    b_before: f32,
    b_after: f32,
}

impl Deviations {
    fn of(got: &BTreeMap<String, Vec<f32>>, want: impl Fn(&str) -> Vec<f32> + Copy) -> Self {
        let (a, b) = (Deviation::between(got, want, "d."), Deviation::between(got, want, "l."));
        Self { a: a.before_mbstd.max(a.after_mbstd), b_before: b.before_mbstd, b_after: b.after_mbstd }
    }
}

/// max|got − want| / max|want| over R1 parameter gradients, by where they sit relative to the minibatch stddev.
#[derive(Default)]
struct Deviation {
    before_mbstd: f32,
    after_mbstd: f32,
}

impl Deviation {
    fn between(got: &BTreeMap<String, Vec<f32>>, want: impl Fn(&str) -> Vec<f32>, prefix: &str) -> Self {
        let mut d = Self::default();
        for (key, g) in got.iter().filter(|(k, _)| k.starts_with(prefix)) {
            let w = want(key);
            let scale = w.iter().fold(0.0f32, |m, v| m.max(v.abs()));
            if scale == 0.0 {
                continue;
            }
            let ratio = g.iter().zip(&w).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max) / scale;
            let name = key.rsplit_once("grad.").or_else(|| key.rsplit_once("grad_r1.")).unwrap().1;
            let late = name.starts_with("b4.") || name.starts_with("mapping.");
            let slot = if late { &mut d.after_mbstd } else { &mut d.before_mbstd };
            *slot = slot.max(ratio);
        }
        d
    }
}

/// Every R1 parameter gradient the fixture stores (part A `grad_r1.*`, part B `Dreg.grad.*`), computed on `device`,
/// by fixture key.
fn r1_param_grads(f: &Fixture, device: &Device) -> BTreeMap<String, Vec<f32>> {
    let cfg = f.loss_config();
    let mut out = BTreeMap::new();
    for (k, sigma) in f.blur_sigmas().into_iter().enumerate() {
        let d = f.disc(device);
        let seen = gan_loss::phases::blurred(&f.fake(device), sigma);
        let r1 = gan_loss::r1_penalty(&d, &seen, f.tensor("in.c", device));
        let grads = r1.loss(cfg.r1_gamma, cfg.r1_gamma_seg).mean().backward();
        for name in f.suffixes(&format!("d.blur{k}.grad_r1.")) {
            out.insert(format!("d.blur{k}.grad_r1.{name}"), d.param_grad(&name, &grads).unwrap_or_default());
        }
        let sched = cfg.schedule(f.meta("cur_nimgs_part_b")[k].as_u64().unwrap());
        let nrr = sched.neural_rendering_resolution;
        let real =
            gan_loss::real_images(f.tensor("in.real_img", device), f.tensor("in.real_seg", device), nrr, sigma, &cfg);
        let d = f.disc(device);
        let dr = gan_loss::d_reg(&d, &real, f.tensor("in.real_c", device), sched.blur_sigma, &cfg, f.gain("Dreg"));
        let grads = dr.objective.backward();
        for name in f.suffixes(&format!("l.blur{k}.Dreg.grad.")) {
            out.insert(format!("l.blur{k}.Dreg.grad.{name}"), d.param_grad(&name, &grads).unwrap_or_default());
        }
    }
    out
}
