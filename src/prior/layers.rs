//! StyleGAN2's building blocks: equalised-learning-rate linear layers, modulated convolution with demodulation,
//! noise inputs, ToRGB, and the \[1,3,3,1\] FIR resampling used for up-sampling.
//!
//! Weights are kept exactly as PanoHead stores them (PyTorch [out, in] layout, without the equalised-lr gains); the
//! gains are applied at run time, so a loaded `state_dict` and the optimised parameters stay interchangeable.
//! Modulation is applied to the activations (scale inputs by the style, convolve with the shared weight, scale outputs
//! by the demodulation coefficients), which equals the per-sample modulated weight of the paper and batches well.
//! Up-sampling by 2 is a stride-2 transposed convolution followed by the 4×4 FIR filter with gain 4, the same
//! decomposition StyleGAN2's `conv2d_resample` uses; the image path's `upsample2d` is one grouped transposed
//! convolution with the filter. On the CPU backends both FIR passes are the [`super::fir`] op instead of grouped
//! convolutions (same values, a fast backward), the transposed convolution is a matrix product of the weights with
//! the input followed by [`super::overlap_add`], and the demodulation coefficients are the [`super::demod`] op.

use super::colprod::column_product;
use super::demod::demodulation;
use super::epilogue::modconv_epilogue;
use super::fir::upfirdn;
use super::im2col::conv::{self as columns, columns_of};
use super::im2col::{host_ops_apply, use_columns};
use super::overlap_add::overlap_add;
use burn::module::Param;
use burn::prelude::*;
use burn::tensor::activation::leaky_relu;
use burn::tensor::module::{conv2d, conv_transpose2d};
use burn::tensor::ops::{ConvOptions, ConvTransposeOptions};
use burn::tensor::{Distribution, TensorData};

use super::config::NoiseMode;
use super::weights::WeightMap;
use anyhow::Result;

const SQRT_2: f32 = std::f32::consts::SQRT_2;

/// Builds tensors on one device from a [`WeightMap`], under a name prefix.
pub struct Loader<'a> {
    /// The parsed weights file.
    pub weights: &'a WeightMap,
    /// Where the tensors are created.
    pub device: &'a Device,
}

impl<'a> Loader<'a> {
    /// The tensor `name` reshaped to rank `D`.
    pub fn tensor<const D: usize>(&self, name: &str) -> Result<Tensor<D>> {
        let t = self.weights.get(name)?;
        let mut shape: Vec<usize> = t.shape.clone();
        while shape.len() < D {
            shape.insert(0, 1);
        }
        anyhow::ensure!(shape.len() == D, "tensor {name}: rank {} where {D} is needed", t.shape.len());
        Ok(Tensor::from_data(TensorData::new(t.data.clone(), shape), self.device))
    }

    /// A learnable parameter.
    pub fn param<const D: usize>(&self, name: &str) -> Result<Param<Tensor<D>>> {
        Ok(Param::from_tensor(self.tensor::<D>(name)?))
    }
}

/// StyleGAN2's `FullyConnectedLayer`: y = act(x·(W·lr_mul/√in)ᵀ + b·lr_mul), act = linear or lrelu(0.2)·√2.
#[derive(Module, Debug)]
pub struct EqLinear {
    /// Weight [out, in] as stored, without the gain.
    pub weight: Param<Tensor<2>>,
    /// Bias, one per output, as stored, without the gain.
    pub bias: Param<Tensor<1>>,
    /// Run-time gain of the weight: lr_mul/√in.
    pub weight_gain: f32,
    /// Run-time gain of the bias: lr_mul.
    pub bias_gain: f32,
    /// Whether the output goes through lrelu(0.2)·√2 (otherwise linear).
    pub lrelu: bool,
}

impl EqLinear {
    /// Loads `{prefix}.weight` [out, in] and `{prefix}.bias` \[out\].
    pub fn load(l: &Loader, prefix: &str, lr_mul: f32, lrelu: bool) -> Result<Self> {
        let weight = l.param::<2>(&format!("{prefix}.weight"))?;
        let fan_in = weight.val().dims()[1];
        Ok(Self {
            weight,
            bias: l.param(&format!("{prefix}.bias"))?,
            weight_gain: lr_mul / (fan_in as f32).sqrt(),
            bias_gain: lr_mul,
            lrelu,
        })
    }

    /// Applies the layer to x [N, in] → [N, out].
    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        let w = self.weight.val().mul_scalar(self.weight_gain).transpose();
        let b = self.bias.val().mul_scalar(self.bias_gain).unsqueeze_dim::<2>(0);
        let y = x.matmul(w) + b;
        if self.lrelu {
            leaky_relu(y, 0.2).mul_scalar(SQRT_2)
        } else {
            y
        }
    }
}

/// StyleGAN2's `SynthesisLayer`: modulated 3×3 convolution (optionally up-sampling ×2), demodulation, noise, bias,
/// lrelu·√2 and an optional clamp.
#[derive(Module, Debug)]
pub struct SynthesisLayer {
    /// w [N, w_dim] → styles [N, C_in].
    pub affine: EqLinear,
    /// Convolution weight [C_out, C_in, 3, 3] as stored (demodulation normalises it, so no gain).
    pub weight: Param<Tensor<4>>,
    /// Bias, one per output channel, added after the noise.
    pub bias: Param<Tensor<1>>,
    /// Scale of the noise input (a single value).
    pub noise_strength: Param<Tensor<1>>,
    /// Fixed noise image [H, W] at the output resolution, used with [`NoiseMode::Const`] (buffer).
    pub noise_const: Tensor<2>,
    /// 4×4 FIR filter of the ×2 up-sampling (buffer).
    pub resample_filter: Tensor<2>,
    /// Whether the convolution up-samples ×2.
    pub up: bool,
    /// Clamp of the output to ±value, if any (StyleGAN2's `conv_clamp`).
    pub conv_clamp: Option<f32>,
}

impl SynthesisLayer {
    /// Loads the layer stored under `prefix`.
    pub fn load(l: &Loader, prefix: &str, up: bool, conv_clamp: Option<f32>) -> Result<Self> {
        Ok(Self {
            affine: EqLinear::load(l, &format!("{prefix}.affine"), 1.0, false)?,
            weight: l.param(&format!("{prefix}.weight"))?,
            bias: l.param(&format!("{prefix}.bias"))?,
            noise_strength: l.param(&format!("{prefix}.noise_strength"))?,
            noise_const: l.tensor(&format!("{prefix}.noise_const"))?,
            resample_filter: l.tensor(&format!("{prefix}.resample_filter"))?,
            up,
            conv_clamp,
        })
    }

    /// x [N, C_in, H, W], w [N, w_dim] → [N, C_out, H', W'] (H' = 2H when up-sampling).
    pub fn forward(&self, x: Tensor<4>, w: Tensor<2>, noise: NoiseMode) -> Tensor<4> {
        let styles = self.affine.forward(w);
        let weight = self.weight.val();
        let dcoefs = demodulation_coefficients(&weight, &styles);
        let x = modulate_inputs(x, &styles);
        let x = if self.up { conv_up2(x, weight, &self.resample_filter) } else { conv_same(x, weight) };
        let [n, c, h, wd] = x.dims();
        if let Some(noise) = self.fused_noise(&x, noise, [n, h, wd]) {
            return modconv_epilogue(x, dcoefs, noise, self.noise_strength.val(), self.bias.val());
        }
        let x = x * dcoefs.reshape([n, c, 1, 1]);
        let x = self.add_noise(x, noise, [n, h, wd]);
        let x = x + self.bias.val().reshape([1, c, 1, 1]);
        clamp_opt(leaky_relu(x, 0.2).mul_scalar(SQRT_2), self.conv_clamp)
    }

    /// The noise image for the fused epilogue ([`modconv_epilogue`]), when it applies: CPU backends, no output
    /// clamp, and a noise image (constant or random).
    fn fused_noise(&self, x: &Tensor<4>, mode: NoiseMode, [n, h, w]: [usize; 3]) -> Option<Tensor<4>> {
        if self.conv_clamp.is_some() || !host_ops_apply(&x.device()) {
            return None;
        }
        match mode {
            NoiseMode::None => None,
            NoiseMode::Const => Some(self.noise_const.clone().reshape([1, 1, h, w])),
            NoiseMode::Random => Some(Tensor::<4>::random([n, 1, h, w], Distribution::Normal(0.0, 1.0), &x.device())),
        }
    }

    fn add_noise(&self, x: Tensor<4>, mode: NoiseMode, [n, h, w]: [usize; 3]) -> Tensor<4> {
        let strength = self.noise_strength.val().reshape([1, 1, 1, 1]);
        match mode {
            NoiseMode::None => x,
            NoiseMode::Const => x + self.noise_const.clone().reshape([1, 1, h, w]) * strength,
            NoiseMode::Random => {
                let noise = Tensor::<4>::random([n, 1, h, w], Distribution::Normal(0.0, 1.0), &x.device());
                x + noise * strength
            }
        }
    }
}

/// StyleGAN2's `ToRGBLayer`: 1×1 modulated convolution without demodulation, bias, optional clamp.
#[derive(Module, Debug)]
pub struct ToRgb {
    /// w [N, w_dim] → styles [N, C_in].
    pub affine: EqLinear,
    /// Convolution weight [C_out, C_in, 1, 1] as stored, without the gain.
    pub weight: Param<Tensor<4>>,
    /// Bias, one per output channel.
    pub bias: Param<Tensor<1>>,
    /// Run-time gain, applied to the styles: 1/√(C_in·k_h·k_w).
    pub weight_gain: f32,
    /// Clamp of the output to ±value, if any.
    pub conv_clamp: Option<f32>,
}

impl ToRgb {
    /// Loads the layer stored under `prefix`.
    pub fn load(l: &Loader, prefix: &str, conv_clamp: Option<f32>) -> Result<Self> {
        let weight = l.param::<4>(&format!("{prefix}.weight"))?;
        let [_, cin, kh, kw] = weight.val().dims();
        Ok(Self {
            affine: EqLinear::load(l, &format!("{prefix}.affine"), 1.0, false)?,
            weight,
            bias: l.param(&format!("{prefix}.bias"))?,
            weight_gain: 1.0 / ((cin * kh * kw) as f32).sqrt(),
            conv_clamp,
        })
    }

    /// x [N, C_in, H, W], w [N, w_dim] → [N, C_out, H, W].
    pub fn forward(&self, x: Tensor<4>, w: Tensor<2>) -> Tensor<4> {
        let styles = self.affine.forward(w).mul_scalar(self.weight_gain);
        let x = conv_same(modulate_inputs(x, &styles), self.weight.val());
        let c = x.dims()[1];
        clamp_opt(x + self.bias.val().reshape([1, c, 1, 1]), self.conv_clamp)
    }
}

/// d\[n,o\] = 1/√(Σ_{i,k} (W\[o,i,k\]·s\[n,i\])² + 1e-8), computed as (s²)·(Σ_k W²)ᵀ.
/// On the CPU backends this is the fused [`super::demod`] op; elsewhere the composed ops below.
pub fn demodulation_coefficients(weight: &Tensor<4>, styles: &Tensor<2>) -> Tensor<2> {
    if host_ops_apply(&styles.device()) {
        return demodulation(styles.clone(), weight.clone());
    }
    composed_demodulation(weight, styles)
}

/// [`demodulation_coefficients`] as burn tensor ops (the wgpu path, and the fused op's test reference).
pub fn composed_demodulation(weight: &Tensor<4>, styles: &Tensor<2>) -> Tensor<2> {
    let [o, i, _, _] = weight.dims();
    let wsq = weight.clone().square().sum_dims(&[2, 3]).reshape([o, i]);
    styles.clone().square().matmul(wsq.transpose()).add_scalar(1e-8).sqrt().recip()
}

/// x·s broadcast over the spatial dimensions: x \[N,C,H,W\], s \[N,C\].
pub fn modulate_inputs(x: Tensor<4>, styles: &Tensor<2>) -> Tensor<4> {
    let [n, c] = styles.dims();
    x * styles.clone().reshape([n, c, 1, 1])
}

/// Cross-correlation with "same" zero padding (odd kernels).
pub fn conv_same(x: Tensor<4>, weight: Tensor<4>) -> Tensor<4> {
    let k = weight.dims()[2];
    if use_columns(&x.device(), columns_of(&x, k, k / 2, 1)) {
        return columns::dense(x, weight, k / 2, 1);
    }
    conv2d(x, weight, None, ConvOptions::new([1, 1], [k / 2, k / 2], [1, 1], 1))
}

/// StyleGAN2's conv with up = 2 (3×3 kernel): transposed conv stride 2, then the FIR filter (gain 4) padded by 1.
///
/// The transposed output (2H + k − 2)² is a little larger than the result: at 512² with 128 channels it is 513² · 128
/// floats = 128.5 MiB, just over the 128 MiB storage-binding limit of common wgpu adapters (lavapipe's included).
/// Output channels are therefore convolved in groups whose transposed output stays under [`CONV_CHUNK_BYTES`]; each
/// output channel depends only on its own filters, so the groups concatenate to the same result.
pub fn conv_up2(x: Tensor<4>, weight: Tensor<4>, filter: &Tensor<2>) -> Tensor<4> {
    let [n, _, h, w] = x.dims();
    let [cout, _, k, _] = weight.dims();
    if use_columns(&x.device(), n * cout * k * k * h * w) {
        return fir_filter(transposed_by_taps(x, weight), filter, (5 - k) / 2);
    }
    conv_up2_chunked(x, weight, filter, CONV_CHUNK_BYTES)
}

/// The ×2 transposed convolution as one matrix product and an overlap-add: the weights as a matrix
/// [(C_out, ty, tx), C_in] times the input's pixels [C_in, H·W] give every tap's contribution, which
/// [`overlap_add`] adds at (2·iy + ty, 2·ix + tx) → [N, C_out, 2H + k − 2, 2W + k − 2].
fn transposed_by_taps(x: Tensor<4>, weight: Tensor<4>) -> Tensor<4> {
    let [n, cin, h, w] = x.dims();
    let [cout, _, k, _] = weight.dims();
    let matrix = weight.permute([0, 2, 3, 1]).reshape([cout * k * k, cin]);
    let taps = column_product(matrix, x.reshape([n, cin, h * w])).reshape([n, cout, k * k, h * w]);
    overlap_add(taps, [h, w], k, 2)
}

/// [`conv_up2`] with transposed outputs of at most `chunk_bytes` per piece (`usize::MAX`: one piece).
pub fn conv_up2_chunked(x: Tensor<4>, weight: Tensor<4>, filter: &Tensor<2>, chunk_bytes: usize) -> Tensor<4> {
    let [n, _, h, w] = x.dims();
    let [cout, _, k, _] = weight.dims();
    let plane_bytes = n * (2 * h + k - 2) * (2 * w + k - 2) * 4;
    let most = (chunk_bytes / plane_bytes.max(1)).clamp(1, cout.max(1));
    // Equal groups (128 channels at 513² → 43 + 43 + 42 rather than 63 + 63 + 2).
    let group = cout.div_ceil(cout.div_ceil(most).max(1)).max(1);
    let one = |x: Tensor<4>, weight: Tensor<4>| {
        let opts = ConvTransposeOptions::new([2, 2], [0, 0], [0, 0], [1, 1], 1);
        let y = conv_transpose2d(x, weight.swap_dims(0, 1), None, opts);
        // The transposed output is 2H + k − 2; the 4-tap FIR with padding p gives 2H + k − 5 + 2p = 2H.
        fir_filter(y, filter, (5 - k) / 2)
    };
    if group >= cout {
        return one(x, weight);
    }
    let parts =
        (0..cout).step_by(group).map(|o0| one(x.clone(), weight.clone().narrow(0, o0, group.min(cout - o0)))).collect();
    Tensor::cat(parts, 1)
}

/// Largest transposed-convolution output [`conv_up2`] produces in one piece, in bytes.
pub const CONV_CHUNK_BYTES: usize = 64 << 20;

/// Depthwise true convolution with `filter` × 4 and symmetric zero padding `pad` (StyleGAN2 `upfirdn2d`, up = 1).
pub fn fir_filter(x: Tensor<4>, filter: &Tensor<2>, pad: usize) -> Tensor<4> {
    if let Some((taps, f)) = host_filter(&x, filter) {
        return upfirdn(x, &f, taps, 4.0, 1, [pad, pad]);
    }
    let c = x.dims()[1];
    let [fh, fw] = filter.dims();
    let f = filter.clone().flip([0, 1]).mul_scalar(4.0).reshape([1, 1, fh, fw]).repeat_dim(0, c);
    conv2d(x, f, None, ConvOptions::new([1, 1], [pad, pad], [1, 1], c))
}

/// StyleGAN2's `upsample2d` (×2, filter gain 4): zero insertion, padding (2,1), FIR — one grouped transposed conv.
pub fn upsample2d(x: Tensor<4>, filter: &Tensor<2>) -> Tensor<4> {
    if let Some((taps, f)) = host_filter(&x, filter) {
        // upfirdn2d's padding for up = 2: ((t + 1) / 2, (t − 2) / 2), i.e. (2, 1) for 4 taps.
        return upfirdn(x, &f, taps, 4.0, 2, [taps.div_ceil(2), taps.saturating_sub(2) / 2]);
    }
    let c = x.dims()[1];
    let [fh, fw] = filter.dims();
    let f = filter.clone().mul_scalar(4.0).reshape([1, 1, fh, fw]).repeat_dim(0, c);
    conv_transpose2d(x, f, None, ConvTransposeOptions::new([2, 2], [1, 1], [0, 0], [1, 1], c))
}

/// The filter's host values and side when the [`super::fir`] op applies: a CPU backend and a square filter of at
/// most [`super::fir::MAX_TAPS`] taps.
fn host_filter(x: &Tensor<4>, filter: &Tensor<2>) -> Option<(usize, Vec<f32>)> {
    let [fh, fw] = filter.dims();
    if fh != fw || !(2..=super::fir::MAX_TAPS).contains(&fh) || !host_ops_apply(&x.device()) {
        return None;
    }
    let values = filter.clone().into_data().convert::<f32>().try_into_vec::<f32>().ok()?;
    Some((fh, values))
}

/// Clamps to ±c when a clamp is set.
pub fn clamp_opt(x: Tensor<4>, clamp: Option<f32>) -> Tensor<4> {
    match clamp {
        Some(c) => x.clamp(-c, c),
        None => x,
    }
}

pub use super::softplus::softplus;

/// x / √(mean(x², dim 1) + 1e-8) for x [N, F].
pub fn normalize_2nd_moment(x: Tensor<2>) -> Tensor<2> {
    let ms = x.clone().square().mean_dim(1).add_scalar(1e-8).sqrt().recip();
    x * ms
}
