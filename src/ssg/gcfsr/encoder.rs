//! GCFSR's encoder: the input image down to 16², the condition (two scales and a shift) at every encoder
//! resolution, and the style codes computed from the 16² features through two more down-sampling convolutions and
//! `final_linear`.
//!
//! The conditions are kept in encoder order (resolution S first, index j = L − log2 r), the order of the
//! `condition_*.{j}` keys; the decoder reads them the other way round. The scales are EqualLinear(1 → C) of
//! in_size, so they are [N, C] for the controllable model and one shared [1, C] for the blind model, whose in_size
//! is the constant 1.

use burn::prelude::*;

use super::forward::Tap;
use super::model::Gcfsr;
use super::modulated::Condition;

/// What the encoder hands to the decoder.
pub(super) struct Encoded {
    /// The encoder features at 16² [N, C\[16\], 16, 16].
    pub features: Tensor<4>,
    /// One condition per encoder resolution, resolution S first.
    pub conditions: Vec<Condition>,
    /// The style codes [N, 2L − 6, F].
    pub latent: Tensor<3>,
}

impl Gcfsr {
    /// Runs the encoder on x [N, 3, S, S] with in_size [N or 1, 1].
    pub(super) fn encode(&self, x: Tensor<4>, in_size: &Tensor<2>, tap: &mut Tap) -> Encoded {
        let mut features = self.conv_body_first.forward(x);
        tap.record(|| "conv_body_first".into(), &features);
        let mut conditions = vec![self.condition(0, &features, in_size, tap)];
        for (i, down) in self.conv_body_down.iter().enumerate() {
            features = down.forward(features);
            tap.record(|| format!("conv_body_down.{i}"), &features);
            conditions.push(self.condition(i + 1, &features, in_size, tap));
        }
        let latent = self.style_codes(features.clone(), tap);
        Encoded { features, conditions, latent }
    }

    /// The condition of encoder level `j` from its features.
    fn condition(&self, j: usize, features: &Tensor<4>, in_size: &Tensor<2>, tap: &mut Tap) -> Condition {
        let as_4d = |t: Tensor<2>| {
            let [m, c] = t.dims();
            t.reshape([m, c, 1, 1])
        };
        let scale1 = as_4d(self.condition_scale1[j].forward(in_size.clone()));
        let scale2 = as_4d(self.condition_scale2[j].forward(in_size.clone()));
        let shift = self.condition_shift[j].forward(features.clone());
        tap.record(|| format!("condition_scale1.{j}"), &scale1);
        tap.record(|| format!("condition_scale2.{j}"), &scale2);
        tap.record(|| format!("condition_shift.{j}"), &shift);
        Condition { scale1, scale2, shift }
    }

    /// features [N, C\[16\], 16, 16] → style codes [N, 2L − 6, F].
    fn style_codes(&self, features: Tensor<4>, tap: &mut Tap) -> Tensor<3> {
        let y = self.final_down1.forward(features);
        tap.record(|| "final_down1".into(), &y);
        let y = self.final_down2.forward(y);
        tap.record(|| "final_down2".into(), &y);
        let [n, c, h, w] = y.dims();
        let codes = self.final_linear.forward(y.reshape([n, c * h * w]));
        codes.reshape([n, self.config.num_latent(), self.config.num_style_feat])
    }
}
