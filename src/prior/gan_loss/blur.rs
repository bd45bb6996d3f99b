//! The blur `StyleGAN2Loss.run_D` applies to D's image input early in training: a separable filter with taps
//! 2^(−(k/σ)²) for k = −⌊3σ⌋ … ⌊3σ⌋ (base 2, not e), normalised to sum 1, applied along the rows and then the
//! columns with zero padding ⌊3σ⌋, so the image keeps its size (`upfirdn2d.filter2d`). No blur when ⌊3σ⌋ = 0.

use burn::prelude::*;
use burn::tensor::module::conv2d;
use burn::tensor::ops::ConvOptions;
use burn::tensor::TensorData;

/// The normalised taps for `sigma`, or `None` when ⌊3σ⌋ = 0 (no blur).
pub fn blur_taps(sigma: f64) -> Option<Vec<f64>> {
    let half = (3.0 * sigma).floor();
    if !(half > 0.0) {
        return None;
    }
    let half = half as i64;
    let raw: Vec<f64> = (-half..=half).map(|k| (-(k as f64 / sigma).powi(2)).exp2()).collect();
    let total: f64 = raw.iter().sum();
    Some(raw.iter().map(|v| v / total).collect())
}

/// x [N, C, H, W] blurred with sigma (unchanged when there is no blur).
pub fn blur(x: Tensor<4>, sigma: f64) -> Tensor<4> {
    let Some(taps) = blur_taps(sigma) else { return x };
    let [_, c, _, _] = x.dims();
    let k = taps.len();
    let half = k / 2;
    let kernel = Tensor::<4>::from_data(TensorData::new(taps, [1, 1, 1, k]), &x.device()).repeat_dim(0, c);
    let x = conv2d(x, kernel.clone(), None, ConvOptions::new([1, 1], [0, half], [1, 1], c));
    conv2d(x, kernel.reshape([c, 1, k, 1]), None, ConvOptions::new([1, 1], [half, 0], [1, 1], c))
}
