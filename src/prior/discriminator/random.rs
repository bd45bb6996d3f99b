//! Randomly initialised discriminators following StyleGAN2's initialisation: every weight N(0, 1) divided by its
//! layer's lr multiplier (so the mapping FC layers draw N(0, 1)/0.01), every bias 0, the resampling filters
//! \[1,3,3,1\]. The equalised-lr gains are applied at run time, as for loaded weights.

use std::collections::{BTreeMap, HashMap};

use anyhow::Result;
use burn::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::arch::DiscArchitecture;
use super::keys::is_buffer;
use super::model::DualDiscriminator;
use crate::prior::weights::{gaussian, resample_filter_4x4, HostTensor, WeightMap};

impl DiscArchitecture {
    /// StyleGAN2-initialised weights for this architecture from `seed`.
    pub fn random_weights(&self, seed: u64) -> WeightMap {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut tensors = BTreeMap::new();
        for (name, shape) in self.keys() {
            let n: usize = shape.iter().product();
            let data = if is_buffer(&name) {
                resample_filter_4x4().to_vec()
            } else if name.ends_with(".bias") {
                vec![0.0; n]
            } else {
                let scale = 1.0 / self.lr_mul_of(&name);
                (0..n).map(|_| gaussian(&mut rng) * scale).collect()
            };
            tensors.insert(name, HostTensor { shape, data });
        }
        let metadata = HashMap::from([("D_kwargs".to_string(), self.kwargs_json().to_string())]);
        WeightMap { tensors, metadata }
    }

    /// The equalised-lr multiplier of the layer that owns `name` (the mapping's FC layers, or 1).
    fn lr_mul_of(&self, name: &str) -> f32 {
        if name.starts_with("mapping.fc") {
            self.mapping_lr_mul
        } else {
            1.0
        }
    }
}

impl DualDiscriminator {
    /// A StyleGAN2-initialised discriminator of `arch` on `device`.
    pub fn random(arch: &DiscArchitecture, seed: u64, device: &Device) -> Result<Self> {
        Self::build(&arch.random_weights(seed), arch.clone(), device)
    }
}
