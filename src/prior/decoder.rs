//! PanoHead's OSG decoder: the mean tri-grid feature of a point → raw density and 32 raw features.
//!
//! FC 32→64 (equalised lr, `decoder_lr_mul`), softplus, FC 64→33. Output 0 is the density before the renderer's
//! softplus, outputs 1… are the colour features, left raw (PanoHead's `decoder_activation='none'`). The plane mean is
//! fused into the tri-grid op, so the decoder takes it directly; the view direction is unused, as in PanoHead.

use burn::prelude::*;

use super::im2col::host_ops_apply;
use super::layers::{softplus, EqLinear, Loader};
use super::mlp::decoder_mlp;
use anyhow::Result;

/// The two-layer decoder MLP.
#[derive(Module, Debug)]
pub struct Decoder {
    /// `decoder.net.0`: C → hidden (32 → 64 released), followed by softplus.
    pub fc0: EqLinear,
    /// `decoder.net.2`: hidden → 1 + features (64 → 33 released): density first, then the colour features.
    pub fc1: EqLinear,
}

impl Decoder {
    /// Loads `decoder.net.0` and `decoder.net.2`.
    pub fn load(l: &Loader, lr_mul: f32) -> Result<Self> {
        Ok(Self {
            fc0: EqLinear::load(l, "decoder.net.0", lr_mul, false)?,
            fc1: EqLinear::load(l, "decoder.net.2", lr_mul, false)?,
        })
    }

    /// Mean features [N, M, C] → (density [N, M, 1], features [N, M, C_out − 1]).
    pub fn forward(&self, features: Tensor<3>) -> (Tensor<3>, Tensor<3>) {
        let [n, m, c] = features.dims();
        let x = features.reshape([n * m, c]);
        let out = if host_ops_apply(&x.device()) {
            let (a, b) = (&self.fc0, &self.fc1);
            let gains = [a.weight_gain, a.bias_gain, b.weight_gain, b.bias_gain];
            decoder_mlp(x, a.weight.val(), a.bias.val(), b.weight.val(), b.bias.val(), gains)
        } else {
            self.fc1.forward(softplus(self.fc0.forward(x)))
        };
        let k = out.dims()[1];
        let out = out.reshape([n, m, k]);
        (out.clone().narrow(2, 0, 1), out.narrow(2, 1, k - 1))
    }
}
