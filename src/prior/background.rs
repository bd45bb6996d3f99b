//! PanoHead's background: a second StyleGAN2 synthesis network drawing a 32-channel feature image from the first
//! ws rows, resized to the neural rendering resolution (bilinear, antialiased) and composited behind the rendered
//! features with the rays' leftover transmittance: features + (1 − Σw)·background.

use burn::prelude::*;

use super::config::NoiseMode;
use super::resize::resize_bilinear;
use super::synthesis::SynthesisNetwork;

/// The background feature image for ws [N, num_ws, w_dim] at `res` × `res`.
pub fn background_features(
    net: &SynthesisNetwork,
    ws: Tensor<3>,
    res: usize,
    noise: NoiseMode,
    antialias: bool,
) -> Tensor<4> {
    let [n, _, wd] = ws.dims();
    let k = net.num_ws();
    let bcg = net.forward(ws.narrow(1, 0, k).reshape([n, k, wd]), noise);
    resize_bilinear(bcg, res, res, antialias)
}

/// features + (1 − weights)·background; features [N, C, H, W], weights [N, 1, H, W].
pub fn composite(features: Tensor<4>, weights: Tensor<4>, background: Tensor<4>) -> Tensor<4> {
    features + weights.neg().add_scalar(1.0) * background
}
