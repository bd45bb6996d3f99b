//! The discriminator's camera conditioning: a StyleGAN2 `MappingNetwork` without latent (z_dim 0), without
//! broadcast and without a tracked average. The 25-value camera label is embedded (FC, lr_mul 1, linear),
//! normalised to unit second moment and passed through the lrelu FC layers (lr_mul 0.01), giving `cmap`.
//! Built from the generator port's [`EqLinear`] and [`normalize_2nd_moment`].

use anyhow::Result;
use burn::prelude::*;

use crate::prior::layers::{normalize_2nd_moment, EqLinear, Loader};

/// `mapping`: c [N, c_dim] → cmap [N, cmap_dim].
#[derive(Module, Debug)]
pub struct CameraMapping {
    /// `mapping.embed`: c → [N, cmap_dim], linear.
    pub embed: EqLinear,
    /// `mapping.fc0`, `mapping.fc1`, …: lrelu layers.
    pub fcs: Vec<EqLinear>,
}

impl CameraMapping {
    /// Loads `mapping.embed` and `mapping.fc0..fc{layers-1}` with the FC layers' multiplier `lr_mul`.
    pub fn load(l: &Loader, layers: usize, lr_mul: f32) -> Result<Self> {
        let embed = EqLinear::load(l, "mapping.embed", 1.0, false)?;
        let fcs =
            (0..layers).map(|i| EqLinear::load(l, &format!("mapping.fc{i}"), lr_mul, true)).collect::<Result<_>>()?;
        Ok(Self { embed, fcs })
    }

    /// The camera labels' embedding.
    pub fn forward(&self, c: Tensor<2>) -> Tensor<2> {
        let x = normalize_2nd_moment(self.embed.forward(c));
        self.fcs.iter().fold(x, |x, fc| fc.forward(x))
    }
}
