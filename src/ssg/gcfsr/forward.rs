//! GCFSR's forward pass as callers see it: argument checks, the condition of each kind, the noise, and an
//! optional record of every top-level block's output (the blocks a reference fixture stores, under their module
//! names).

use burn::prelude::*;
use burn::tensor::TensorData;

use super::config::GcfsrKind;
use super::error::GcfsrError;
use super::model::Gcfsr;
use super::noise::GcfsrNoise;

/// What GCFSR returns.
#[derive(Debug, Clone)]
pub struct GcfsrOutput {
    /// The restored image [N, 3, S, S], roughly in [−1, 1] (not clamped, as in GCFSR).
    pub image: Tensor<4>,
    /// The style codes [N, 2L − 6, F] (`final_linear`'s output).
    pub latent: Tensor<3>,
}

/// Block outputs by module name, in the order they were computed. Condition scales are stored as
/// [N or 1, C, 1, 1], the shape they are used in.
pub type Intermediates = Vec<(String, Tensor<4>)>;

/// Collects block outputs when switched on; costs nothing when off.
pub(super) struct Tap {
    blocks: Option<Intermediates>,
}

impl Tap {
    /// Records `t` under `name()` when recording.
    pub(super) fn record(&mut self, name: impl FnOnce() -> String, t: &Tensor<4>) {
        if let Some(blocks) = &mut self.blocks {
            blocks.push((name(), t.clone()));
        }
    }
}

impl Gcfsr {
    /// Restores x [N, 3, S, S] in [−1, 1]. `in_size` [N, 1] (or [1, 1]) is scale / 64 for the controllable model
    /// and must be `None` for the blind one; `noise` gives or draws the StyleConv noise.
    pub fn forward(
        &self,
        x: Tensor<4>,
        in_size: Option<Tensor<2>>,
        noise: &GcfsrNoise,
    ) -> Result<GcfsrOutput, GcfsrError> {
        self.run(x, in_size, noise, &mut Tap { blocks: None })
    }

    /// [`Gcfsr::forward`] that also returns every top-level block's output (`conv_body_first`,
    /// `conv_body_down.i`, `condition_scale1/2.j`, `condition_shift.j`, `final_down1/2`, `final_conv`,
    /// `style_conv1`, `to_rgb1`, `style_convs.n`, `to_rgbs.k`).
    pub fn forward_with_intermediates(
        &self,
        x: Tensor<4>,
        in_size: Option<Tensor<2>>,
        noise: &GcfsrNoise,
    ) -> Result<(GcfsrOutput, Intermediates), GcfsrError> {
        let mut tap = Tap { blocks: Some(Vec::new()) };
        let out = self.run(x, in_size, noise, &mut tap)?;
        Ok((out, tap.blocks.unwrap_or_default()))
    }

    fn run(
        &self,
        x: Tensor<4>,
        in_size: Option<Tensor<2>>,
        noise: &GcfsrNoise,
        tap: &mut Tap,
    ) -> Result<GcfsrOutput, GcfsrError> {
        let [batch, c, h, w] = x.dims();
        let size = self.config.out_size;
        if (c, h, w) != (3, size, size) {
            return Err(GcfsrError::InputShape { got: [batch, c, h, w], size });
        }
        let device = x.device();
        let in_size = self.condition_input(in_size, batch, &device)?;
        let noise = noise.resolve(&self.config, batch, &device)?;
        let encoded = self.encode(x, &in_size, tap);
        let image = self.decode(&encoded, &noise, tap);
        Ok(GcfsrOutput { image, latent: encoded.latent })
    }

    /// The in_size the condition layers read: the caller's for the controllable model, the constant 1 for the
    /// blind one.
    fn condition_input(
        &self,
        in_size: Option<Tensor<2>>,
        batch: usize,
        device: &Device,
    ) -> Result<Tensor<2>, GcfsrError> {
        match (self.config.kind, in_size) {
            (GcfsrKind::Controllable, None) => Err(GcfsrError::MissingInSize),
            (GcfsrKind::Controllable, Some(t)) => {
                let got = t.dims();
                if (got[0] != batch && got[0] != 1) || got[1] != 1 {
                    return Err(GcfsrError::InSizeShape { got, batch });
                }
                Ok(t)
            }
            (GcfsrKind::Blind, Some(_)) => Err(GcfsrError::UnexpectedInSize),
            (GcfsrKind::Blind, None) => Ok(Tensor::from_data(TensorData::new(vec![1.0f32], [1, 1]), device)),
        }
    }
}
