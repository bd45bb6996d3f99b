//! Randomly initialised GCFSR weights of any configuration, following GCFSR's own initialisation, for training a
//! small refiner from scratch and for benchmarks.
//!
//! GCFSR draws every convolution and linear weight (EqualConv2d, EqualLinear, ModulatedConv2d) from N(0, 1), since
//! the equalised-learning-rate gain is applied at run time; biases start at 0 except the modulation and condition
//! scale biases (1), the noise strengths start at 0, and the unused noise buffers are N(0, 1).

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::Result;
use burn::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::config::GcfsrConfig;
use super::model::Gcfsr;
use crate::prior::weights::{gaussian, HostTensor, WeightMap};

impl Gcfsr {
    /// A network of `config` with GCFSR's initialisation, drawn from a ChaCha8 generator seeded with `seed`.
    pub fn random(config: &GcfsrConfig, seed: u64, device: &Device) -> Result<Self> {
        config.check(Path::new("<random GCFSR configuration>"))?;
        Self::build(config, &random_weights(config, seed), device)
    }
}

/// The `state_dict` of `config` with GCFSR's initialisation.
pub fn random_weights(config: &GcfsrConfig, seed: u64) -> WeightMap {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut tensors = BTreeMap::new();
    for (name, shape) in config.keys() {
        let n = shape.iter().product::<usize>();
        let data = match initial_value(&name) {
            Some(v) => vec![v; n],
            None => (0..n).map(|_| gaussian(&mut rng)).collect(),
        };
        tensors.insert(name, HostTensor { shape, data });
    }
    WeightMap { tensors, metadata: Default::default() }
}

/// The constant a tensor starts at, or `None` for N(0, 1).
fn initial_value(name: &str) -> Option<f32> {
    let is_scale_bias = name.starts_with("condition_scale") && name.ends_with(".bias");
    if is_scale_bias || name.ends_with("modulation.bias") {
        Some(1.0)
    } else if name.ends_with(".bias") || is_noise_strength(name) {
        Some(0.0)
    } else {
        None
    }
}

/// `style_conv1.weight`, `style_convs.{n}.weight`: a StyleConv's noise strength (not a modulated weight).
fn is_noise_strength(name: &str) -> bool {
    let Some(stem) = name.strip_suffix(".weight") else { return false };
    stem == "style_conv1" || stem.strip_prefix("style_convs.").is_some_and(|n| n.parse::<usize>().is_ok())
}
