//! pytorch-fid's `InceptionV3` up to pool3: resize and normalise, the four blocks, and the global average pool
//! that gives the 2048-d FID feature.
//!
//! `blocks.0` is the stem up to the first max-pool (64 × 73 × 73 for a 299² input), `blocks.1` the second stem
//! part (192 × 35 × 35), `blocks.2` Mixed_5b–6e (768 × 17 × 17) and `blocks.3` Mixed_7a–7c (2048 × 8 × 8) with the
//! 1×1 adaptive average pool. Images go through the network in chunks of [`CHUNK`] so that a long list needs
//! no more memory than one chunk of activations.

use std::path::Path;

use burn::prelude::*;

use super::blocks::{EPool, FidInceptionA, FidInceptionC, FidInceptionE, InceptionB, InceptionD};
use super::conv::{max_pool_3x3_s2, BasicConv2d, ConvSpec};
use super::weights::{InceptionWeights, WeightTaker};
use crate::metrics::fid::error::FidError;
use crate::metrics::fid::features::FeatureSet;
use crate::metrics::fid::preprocess::{preprocess, rgb_tensor};

/// Images per forward pass.
pub const CHUNK: usize = 8;
/// Length of the pool3 feature.
pub const FEATURE_DIM: usize = 2048;

/// The FID Inception-v3 (inference only), with the SHA-256 of the weights file it was loaded from.
#[derive(Debug, Clone)]
pub struct InceptionV3 {
    stem0: [BasicConv2d; 3],
    stem1: [BasicConv2d; 2],
    mixed_5: [FidInceptionA; 3],
    mixed_6a: InceptionB,
    mixed_6: [FidInceptionC; 4],
    mixed_7a: InceptionD,
    mixed_7b: FidInceptionE,
    mixed_7c: FidInceptionE,
    sha256: String,
    device: Device,
}

/// The network input and the outputs of the stages pytorch-fid exposes, for one batch.
#[derive(Debug, Clone)]
pub struct Stages {
    /// After resize and 2x − 1: [N, 3, 299, 299].
    pub input: Tensor<4>,
    /// After `blocks.0` (the first max-pool): [N, 64, 73, 73].
    pub block0: Tensor<4>,
    /// After `blocks.1`: [N, 192, 35, 35].
    pub block1: Tensor<4>,
    /// After Mixed_5d: [N, 288, 35, 35].
    pub mixed_5d: Tensor<4>,
    /// After Mixed_6e (the output of `blocks.2`): [N, 768, 17, 17].
    pub mixed_6e: Tensor<4>,
    /// After Mixed_7c, before the average pool: [N, 2048, 8, 8].
    pub mixed_7c: Tensor<4>,
    /// The pool3 features: [N, 2048].
    pub pool3: Tensor<2>,
}

impl InceptionV3 {
    /// Loads a safetensors file with torchvision `Inception3` names (f32, or int8 + `NAME.__scale__`).
    pub fn load(path: &Path, device: &Device) -> Result<Self, FidError> {
        Self::from_weights(&InceptionWeights::read(path)?, device)
    }

    /// Builds the network from decoded weights; every tensor must be used, with the right shape.
    pub fn from_weights(weights: &InceptionWeights, device: &Device) -> Result<Self, FidError> {
        let w = WeightTaker::new(weights);
        let d = device;
        let c = |name: &str, spec| BasicConv2d::load(&w, name, spec, d);
        let a = |i: usize, cin, pool| FidInceptionA::load(&w, &format!("Mixed_5{}", ['b', 'c', 'd'][i]), cin, pool, d);
        let cc = |i: usize, c7| FidInceptionC::load(&w, &format!("Mixed_6{}", ['b', 'c', 'd', 'e'][i]), 768, c7, d);
        let net = Self {
            stem0: [
                c("Conv2d_1a_3x3", ConvSpec::new(3, 32, 3).stride(2))?,
                c("Conv2d_2a_3x3", ConvSpec::new(32, 32, 3))?,
                c("Conv2d_2b_3x3", ConvSpec::same(32, 64, 3, 3))?,
            ],
            stem1: [c("Conv2d_3b_1x1", ConvSpec::new(64, 80, 1))?, c("Conv2d_4a_3x3", ConvSpec::new(80, 192, 3))?],
            mixed_5: [a(0, 192, 32)?, a(1, 256, 64)?, a(2, 288, 64)?],
            mixed_6a: InceptionB::load(&w, "Mixed_6a", 288, d)?,
            mixed_6: [cc(0, 128)?, cc(1, 160)?, cc(2, 160)?, cc(3, 192)?],
            mixed_7a: InceptionD::load(&w, "Mixed_7a", 768, d)?,
            mixed_7b: FidInceptionE::load(&w, "Mixed_7b", 1280, EPool::Average, d)?,
            mixed_7c: FidInceptionE::load(&w, "Mixed_7c", 2048, EPool::Max, d)?,
            sha256: weights.sha256.clone(),
            device: device.clone(),
        };
        w.finish()?;
        Ok(net)
    }

    /// Lower-case hex SHA-256 of the weights file (to record next to every FID/KID value).
    pub fn weights_sha256(&self) -> &str {
        &self.sha256
    }

    /// The device the weights live on.
    pub fn device(&self) -> &Device {
        &self.device
    }

    /// `blocks.0`: [N, 3, 299, 299] → [N, 64, 73, 73].
    pub fn block0(&self, input: Tensor<4>) -> Tensor<4> {
        max_pool_3x3_s2(self.stem0.iter().fold(input, |x, l| l.forward(x)))
    }

    /// `blocks.1`: → [N, 192, 35, 35].
    pub fn block1(&self, x: Tensor<4>) -> Tensor<4> {
        max_pool_3x3_s2(self.stem1.iter().fold(x, |x, l| l.forward(x)))
    }

    /// Mixed_5b–5d: → [N, 288, 35, 35].
    pub fn mixed_5(&self, x: Tensor<4>) -> Tensor<4> {
        self.mixed_5.iter().fold(x, |x, b| b.forward(x))
    }

    /// Mixed_6a–6e (the rest of `blocks.2`): → [N, 768, 17, 17].
    pub fn mixed_6(&self, x: Tensor<4>) -> Tensor<4> {
        self.mixed_6.iter().fold(self.mixed_6a.forward(x), |x, b| b.forward(x))
    }

    /// Mixed_7a–7c (`blocks.3` without the pool): → [N, 2048, 8, 8].
    pub fn mixed_7(&self, x: Tensor<4>) -> Tensor<4> {
        self.mixed_7c.forward(self.mixed_7b.forward(self.mixed_7a.forward(x)))
    }

    /// Every stage for images [N, 3, H, W] in [0, 1] (one pass, no chunking: for inspection and tests).
    pub fn stages(&self, images: Tensor<4>) -> Stages {
        let input = preprocess(images);
        let block0 = self.block0(input.clone());
        let block1 = self.block1(block0.clone());
        let mixed_5d = self.mixed_5(block1.clone());
        let mixed_6e = self.mixed_6(mixed_5d.clone());
        let mixed_7c = self.mixed_7(mixed_6e.clone());
        let pool3 = global_average(mixed_7c.clone());
        Stages { input, block0, block1, mixed_5d, mixed_6e, mixed_7c, pool3 }
    }

    /// pool3 features of a prepared input [N, 3, 299, 299] in [−1, 1] (one pass).
    pub fn pool3_of_input(&self, input: Tensor<4>) -> Tensor<2> {
        let x = self.mixed_7(self.mixed_6(self.mixed_5(self.block1(self.block0(input)))));
        global_average(x)
    }

    /// pool3 features [N, 2048] of images [N, 3, H, W] in [0, 1], any size (resized to 299² inside), computed
    /// in chunks of [`CHUNK`] images. Panics unless the images have 3 channels.
    pub fn pool3(&self, images: Tensor<4>) -> Tensor<2> {
        let [n, c, _, _] = images.dims();
        assert_eq!(c, 3, "the FID Inception takes RGB images [N, 3, H, W], got {c} channels");
        if n <= CHUNK {
            return self.pool3_of_input(preprocess(images));
        }
        let parts = (0..n)
            .step_by(CHUNK)
            .map(|start| self.pool3_of_input(preprocess(images.clone().narrow(0, start, CHUNK.min(n - start)))))
            .collect();
        Tensor::cat(parts, 0)
    }

    /// pool3 features of host images, one row of 2048 per image, in order. Each image is `(pixels, height, width)`
    /// with `pixels` interleaved RGB (`height × width × 3` values, row-major) in [0, 1]; sizes may differ, every
    /// image is resized to 299² on its own. Images go through the network [`CHUNK`] at a time.
    pub fn features_rgb(&self, images: &[(Vec<f32>, usize, usize)]) -> Result<FeatureSet, FidError> {
        let mut out = FeatureSet::empty(FEATURE_DIM);
        for (c, chunk) in images.chunks(CHUNK).enumerate() {
            let inputs = chunk
                .iter()
                .enumerate()
                .map(|(i, (px, h, w))| Ok(preprocess(rgb_tensor(px, *h, *w, c * CHUNK + i, &self.device)?)))
                .collect::<Result<Vec<_>, FidError>>()?;
            out.extend(&FeatureSet::from_tensor(self.pool3_of_input(Tensor::cat(inputs, 0))))?;
        }
        Ok(out)
    }
}

/// `adaptive_avg_pool2d(x, 1)` flattened: [N, C, H, W] → [N, C].
fn global_average(x: Tensor<4>) -> Tensor<2> {
    let [n, c, h, w] = x.dims();
    x.reshape([n, c, h * w]).mean_dim(2).reshape([n, c])
}
