//! Randomly initialised weights of any architecture (used by benchmarks), following StyleGAN2's initialisation,
//! with the standard normal sampler and the resampling filter they need.

use std::collections::{BTreeMap, HashMap};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::{Architecture, HostTensor, WeightMap};

impl WeightMap {
    /// Randomly initialised weights for `arch`, following StyleGAN2's initialisation (weights N(0,1)/lr_mul, biases
    /// 0, affine biases 1, the \[1,3,3,1\] filter, noise buffers N(0,1), noise strengths 0, zero `w_avg`).
    pub fn random(arch: &Architecture, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut tensors = BTreeMap::new();
        for (name, shape) in arch.keys() {
            let n: usize = shape.iter().product::<usize>().max(1);
            let data = random_init(&name, n, arch, &mut rng);
            tensors.insert(name, HostTensor { shape, data });
        }
        Self { tensors, metadata: HashMap::new() }
    }
}

fn random_init(name: &str, n: usize, arch: &Architecture, rng: &mut ChaCha8Rng) -> Vec<f32> {
    let normal = |rng: &mut ChaCha8Rng, scale: f32| -> Vec<f32> { (0..n).map(|_| gaussian(rng) * scale).collect() };
    if name.ends_with("resample_filter") {
        return resample_filter_4x4().to_vec();
    }
    if name.ends_with("noise_strength") || name.ends_with("w_avg") {
        return vec![0.0; n];
    }
    if name.ends_with("affine.bias") {
        return vec![1.0; n];
    }
    if name.ends_with(".bias") {
        return vec![0.0; n];
    }
    let is_mapping_fc = name.contains("backbone.mapping.fc");
    let lr_mul = if is_mapping_fc { arch.mapping_lr_mul } else { 1.0 };
    normal(rng, 1.0 / lr_mul)
}

/// A standard normal sample (Box–Muller).
pub fn gaussian(rng: &mut impl Rng) -> f32 {
    let u1: f64 = rng.random::<f64>().max(1e-12);
    let u2: f64 = rng.random::<f64>();
    ((-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()) as f32
}

/// StyleGAN2's default resampling filter: outer(\[1,3,3,1\], \[1,3,3,1\]) / 64, row-major.
pub fn resample_filter_4x4() -> [f32; 16] {
    let k = [1.0f32, 3.0, 3.0, 1.0];
    let mut f = [0.0; 16];
    for i in 0..4 {
        for j in 0..4 {
            f[i * 4 + j] = k[i] * k[j] / 64.0;
        }
    }
    f
}
