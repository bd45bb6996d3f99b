//! The per-layer noise images of GCFSR's StyleConvs.
//!
//! GCFSR's inference draws fresh N(0, 1) noise on every call (its stored `noises.*` buffers have StyleGAN2's
//! resolutions and cannot be used), so a port needs two modes: explicit images, which reproduce a reference run,
//! and noise drawn from a seeded generator, which makes a run repeatable. Layer n's image has that layer's
//! resolution: 16, then 32, 32, 64, 64, …, S, S.

use burn::prelude::*;
use burn::tensor::TensorData;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::config::GcfsrConfig;
use super::error::GcfsrError;
use crate::prior::weights::gaussian;

/// Where the StyleConv noise comes from.
#[derive(Debug, Clone)]
pub enum GcfsrNoise {
    /// One image [batch (or 1), 1, r, r] per StyleConv layer, in layer order.
    Explicit(Vec<Tensor<4>>),
    /// N(0, 1) noise drawn from a ChaCha8 generator with this seed.
    Seeded(u64),
}

impl GcfsrNoise {
    /// The noise images for a batch of `batch` on `device`, checked against `config`.
    pub fn resolve(&self, config: &GcfsrConfig, batch: usize, device: &Device) -> Result<Vec<Tensor<4>>, GcfsrError> {
        match self {
            GcfsrNoise::Seeded(seed) => Ok(draw_noise(config, batch, *seed, device)),
            GcfsrNoise::Explicit(list) => {
                check_noise(list, config, batch)?;
                Ok(list.iter().map(|t| t.clone().to_device(device)).collect())
            }
        }
    }
}

/// N(0, 1) noise images [batch, 1, r, r] for every StyleConv layer, from a ChaCha8 generator seeded with `seed`.
pub fn draw_noise(config: &GcfsrConfig, batch: usize, seed: u64, device: &Device) -> Vec<Tensor<4>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..config.num_layers())
        .map(|n| {
            let r = config.noise_resolution(n);
            let data: Vec<f32> = (0..batch * r * r).map(|_| gaussian(&mut rng)).collect();
            Tensor::from_data(TensorData::new(data, [batch, 1, r, r]), device)
        })
        .collect()
}

fn check_noise(list: &[Tensor<4>], config: &GcfsrConfig, batch: usize) -> Result<(), GcfsrError> {
    if list.len() != config.num_layers() {
        return Err(GcfsrError::NoiseCount { got: list.len(), want: config.num_layers() });
    }
    for (index, t) in list.iter().enumerate() {
        let got = t.dims();
        let size = config.noise_resolution(index);
        if (got[0] != batch && got[0] != 1) || got[1..] != [1, size, size] {
            return Err(GcfsrError::NoiseShape { index, got, batch, size });
        }
    }
    Ok(())
}
