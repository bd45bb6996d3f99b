//! Differentiable image losses in burn tensor ops: L1 and D-SSIM (1 − SSIM) for the training objective.
//!
//! The SSIM here is the same definition as \[`super::ssim`\] (11-tap Gaussian window, σ 1.5, zero padding 5, per
//! channel), written as two depthwise `conv2d` passes (horizontal then vertical) over the five stacked statistics
//! x, y, x², y², xy, so one pair of convolutions serves all of them and autodiff differentiates through it. Inputs are
//! not clamped, as in GaussianAvatars' training loss.

use burn::prelude::*;
use burn::tensor::module::conv2d;
use burn::tensor::ops::ConvOptions;

use super::window::{gaussian_window, C1, C2, WINDOW_SIZE};

/// Mean absolute error of two images of the same shape.
pub fn l1_loss(a: Tensor<3>, b: Tensor<3>) -> Tensor<1> {
    (a - b).abs().mean()
}

/// D-SSIM = 1 − SSIM of two `[H, W, C]` images.
pub fn dssim_loss(a: Tensor<3>, b: Tensor<3>) -> Tensor<1> {
    ssim_tensor(a, b).neg().add_scalar(1.0)
}

/// SSIM (3DGS variant) of two `[H, W, C]` images as a one-element tensor, differentiable in both.
pub fn ssim_tensor(a: Tensor<3>, b: Tensor<3>) -> Tensor<1> {
    let c = a.dims()[2];
    let x: Tensor<4> = a.permute([2, 0, 1]).unsqueeze();
    let y: Tensor<4> = b.permute([2, 0, 1]).unsqueeze();
    let stats = Tensor::cat(vec![x.clone(), y.clone(), x.clone() * x.clone(), y.clone() * y.clone(), x * y], 1);
    let blurred = gaussian_blur(stats);
    let mut parts = blurred.chunk(5, 1).into_iter();
    let mut next = || parts.next().expect("five statistics");
    let (mu1, mu2, e11, e22, e12) = (next(), next(), next(), next(), next());
    debug_assert_eq!(mu1.dims()[1], c);
    let mu1_sq = mu1.clone() * mu1.clone();
    let mu2_sq = mu2.clone() * mu2.clone();
    let mu12 = mu1 * mu2;
    let sigma1 = e11 - mu1_sq.clone();
    let sigma2 = e22 - mu2_sq.clone();
    let sigma12 = e12 - mu12.clone();
    let numerator = (mu12.mul_scalar(2.0).add_scalar(C1)) * (sigma12.mul_scalar(2.0).add_scalar(C2));
    let denominator = (mu1_sq + mu2_sq).add_scalar(C1) * (sigma1 + sigma2).add_scalar(C2);
    (numerator / denominator).mean()
}

/// Same-size depthwise Gaussian blur of `[1, G, H, W]` with zero padding, as two 1-D passes.
fn gaussian_blur(x: Tensor<4>) -> Tensor<4> {
    let groups = x.dims()[1];
    let device = x.device();
    let taps: Vec<f32> = gaussian_window().iter().map(|&v| v as f32).collect();
    let weights: Vec<f32> = (0..groups).flat_map(|_| taps.iter().copied()).collect();
    let pad = WINDOW_SIZE / 2;
    let horizontal = Tensor::<4>::from_data(TensorData::new(weights.clone(), [groups, 1, 1, WINDOW_SIZE]), &device);
    let vertical = Tensor::<4>::from_data(TensorData::new(weights, [groups, 1, WINDOW_SIZE, 1]), &device);
    let x = conv2d(x, horizontal, None, ConvOptions::new([1, 1], [0, pad], [1, 1], groups));
    conv2d(x, vertical, None, ConvOptions::new([1, 1], [pad, 0], [1, 1], groups))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pattern(h: usize, w: usize, seed: usize) -> Vec<f32> {
        (0..h * w * 3).map(|i| (((i * 7919 + seed * 104729) % 1009) as f32) / 1008.0).collect()
    }

    #[test]
    fn tensor_ssim_matches_the_host_ssim() {
        let device = Device::flex();
        let (h, w) = (13, 17);
        let a = pattern(h, w, 1);
        let b: Vec<f32> = a.iter().zip(pattern(h, w, 2)).map(|(x, y)| 0.7 * x + 0.3 * y).collect();
        let host = crate::metrics::ssim(&a, &b, h, w, 3);
        let ta = Tensor::<3>::from_data(TensorData::new(a, [h, w, 3]), &device);
        let tb = Tensor::<3>::from_data(TensorData::new(b, [h, w, 3]), &device);
        let dev = ssim_tensor(ta, tb).into_scalar::<f32>() as f64;
        assert!((dev - host).abs() < 1e-5, "tensor {dev} vs host {host}");
    }

    #[test]
    fn dssim_gradient_vanishes_at_the_optimum_and_points_to_the_target() {
        let device = Device::flex().autodiff();
        let (h, w) = (8, 9);
        let target = pattern(h, w, 3);
        let tb = Tensor::<3>::from_data(TensorData::new(target.clone(), [h, w, 3]), &device);
        let ta = Tensor::<3>::from_data(TensorData::new(target, [h, w, 3]), &device).require_grad();
        let loss = dssim_loss(ta.clone(), tb.clone());
        assert!(loss.clone().into_scalar::<f32>().abs() < 1e-6);
        let grads = loss.backward();
        let g = ta.grad(&grads).expect("gradient").abs().max().into_scalar::<f32>();
        assert!(g < 1e-4, "gradient at the optimum {g}");
        // Away from the optimum a gradient step lowers the loss.
        let tc = (tb.clone() + Tensor::<3>::full([h, w, 3], 0.1, &device)).detach().require_grad();
        let loss = dssim_loss(tc.clone(), tb.clone()) + l1_loss(tc.clone(), tb.clone());
        let before = loss.clone().into_scalar::<f32>();
        let grads = loss.backward();
        let step = tc.clone().inner() - tc.grad(&grads).unwrap().mul_scalar(0.05);
        let after = (dssim_loss(step.clone(), tb.clone().inner()) + l1_loss(step, tb.inner())).into_scalar::<f32>();
        assert!(after < before, "{after} !< {before}");
    }
}
