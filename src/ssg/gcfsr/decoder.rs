//! GCFSR's decoder: from the 16² encoder features, one conditioned StyleConv and a ToRGB at 16², then per
//! resolution 32 … S an up-sampling StyleConv, a conditioned StyleConv and a ToRGB that adds to the up-sampled
//! image. The output is the last image, without tanh or clamp.
//!
//! Style code indices follow StyleGAN2: 0 and 1 at 16², then block k reads 2k + 1, 2k + 2 and 2k + 3, so code
//! 2k + 1 is shared by one block's ToRGB and the next block's up-sampling conv. Noise image n belongs to StyleConv
//! layer n in the order they run. The conditioned layer at resolution r takes the encoder's condition at r.

use burn::prelude::*;

use super::encoder::Encoded;
use super::forward::Tap;
use super::model::Gcfsr;

impl Gcfsr {
    /// Runs the decoder; `noise` holds one image per StyleConv layer.
    pub(super) fn decode(&self, enc: &Encoded, noise: &[Tensor<4>], tap: &mut Tap) -> Tensor<4> {
        let [n, _, f] = enc.latent.dims();
        let code = |i: usize| enc.latent.clone().narrow(1, i, 1).reshape([n, f]);
        let log_size = self.config.log_size();
        let condition = |res: usize| &enc.conditions[log_size - res.trailing_zeros() as usize];

        let x = self.final_conv.forward(enc.features.clone());
        tap.record(|| "final_conv".into(), &x);
        let mut x = self.style_conv1.forward(x, code(0), noise[0].clone(), Some(condition(16)));
        tap.record(|| "style_conv1".into(), &x);
        let mut image = self.to_rgb1.forward(x.clone(), code(1), None);
        tap.record(|| "to_rgb1".into(), &image);

        for (k, res) in self.config.decoder_resolutions().into_iter().enumerate() {
            let (up, conditioned) = (&self.style_convs[2 * k], &self.style_convs[2 * k + 1]);
            x = up.forward(x, code(2 * k + 1), noise[2 * k + 1].clone(), None);
            tap.record(|| format!("style_convs.{}", 2 * k), &x);
            x = conditioned.forward(x, code(2 * k + 2), noise[2 * k + 2].clone(), Some(condition(res)));
            tap.record(|| format!("style_convs.{}", 2 * k + 1), &x);
            image = self.to_rgbs[k].forward(x.clone(), code(2 * k + 3), Some(image));
            tap.record(|| format!("to_rgbs.{k}"), &image);
        }
        image
    }
}
