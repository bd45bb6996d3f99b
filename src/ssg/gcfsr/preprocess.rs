//! The image preparation around GCFSR, as its inference scripts do it.
//!
//! The controllable model takes an S×S image and the factor it was degraded by: a high-resolution face is shrunk
//! by 1/scale and enlarged back with [`imresize`] ([`degrade`]; a real low-resolution face is only enlarged), then
//! BGR becomes RGB, values are rounded to 8 bits and mapped to \[−1, 1\] ([`model_input`]), and the condition is
//! in_size = scale / 64 ([`in_size`]). The blind model takes its degraded S×S face as it is, with the same rounding
//! and mapping. The output is clamped to \[−1, 1\], mapped back to 8 bits and returned as BGR ([`output_to_bgr_u8`]).
//! Roundings are half-to-even, as NumPy's and PyTorch's `round`.

use burn::prelude::*;
use burn::tensor::TensorData;

use super::imresize::{imresize, HwcImage};
use super::params::to_host;

/// The training condition's normalisation: in_size = scale / 64.
pub const COND_NORM: f32 = 64.0;

/// GCFSR's condition for a down-sampling factor: scale / 64 (1, 0.5, 0.25, 0.125 and 0.0625 in training).
pub fn in_size(scale: f32) -> f32 {
    scale / COND_NORM
}

/// in_size [N, 1] for one factor per image.
pub fn in_size_tensor(scales: &[f32], device: &Device) -> Tensor<2> {
    let values: Vec<f32> = scales.iter().map(|&s| in_size(s)).collect();
    Tensor::from_data(TensorData::new(values, [scales.len(), 1]), device)
}

/// The low-resolution version of a high-resolution image, back at its size: shrink by 1/scale, enlarge by scale.
pub fn degrade(hr: &HwcImage, scale: f64) -> HwcImage {
    imresize(&imresize(hr, 1.0 / scale), scale)
}

/// x ∈ \[0, 1\] rounded to the nearest of 256 levels: round(x·255) clamped to \[0, 255\], / 255.
pub fn quantize_8bit(x: f32) -> f32 {
    (x * 255.0).round_ties_even().clamp(0.0, 255.0) / 255.0
}

/// Equal-sized BGR images in \[0, 1\] (HWC) → the network input [N, 3, H, W]: RGB, 8-bit rounded, (x − 0.5)/0.5.
/// `None` when the list is empty, the sizes differ or an image does not have 3 channels.
pub fn model_input(images: &[HwcImage], device: &Device) -> Option<Tensor<4>> {
    let first = images.first()?;
    let (h, w) = (first.height, first.width);
    if images.iter().any(|im| (im.height, im.width, im.channels) != (h, w, 3)) {
        return None;
    }
    let mut data = Vec::with_capacity(images.len() * 3 * h * w);
    for im in images {
        for rgb in 0..3 {
            let bgr = 2 - rgb;
            data.extend((0..h * w).map(|p| (quantize_8bit(im.data[p * 3 + bgr]) - 0.5) / 0.5));
        }
    }
    Some(Tensor::from_data(TensorData::new(data, [images.len(), 3, h, w]), device))
}

/// The network output [N, 3, H, W] → one 8-bit BGR HWC image per sample: clamp to \[−1, 1\], (x + 1)/2·255,
/// rounded.
pub fn output_to_bgr_u8(image: Tensor<4>) -> Vec<Vec<u8>> {
    let [n, c, h, w] = image.dims();
    let values = to_host(image.clamp(-1.0, 1.0));
    (0..n)
        .map(|b| {
            let plane = |ch: usize, p: usize| values[((b * c + ch) * h * w) + p];
            (0..h * w)
                .flat_map(|p| (0..3).map(move |bgr| (p, 2 - bgr)))
                .map(|(p, rgb)| ((plane(rgb, p) + 1.0) / 2.0 * 255.0).round_ties_even() as u8)
                .collect()
        })
        .collect()
}
