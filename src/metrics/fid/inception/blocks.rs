//! The mixed blocks of the FID Inception-v3, by their pytorch-fid / torchvision class names.
//!
//! `FIDInceptionA` (Mixed_5b–5d), torchvision's `InceptionB` (Mixed_6a), `FIDInceptionC` (Mixed_6b–6e),
//! torchvision's `InceptionD` (Mixed_7a) and `FIDInceptionE_1` / `_2` (Mixed_7b / 7c). The FID variants differ from
//! torchvision's only in the pool branch: an average that does not count the padding, and for Mixed_7c a max-pool.
//! Layer names, channel counts, kernels, strides and paddings are torchvision's; branches are concatenated in
//! definition order.

use burn::prelude::*;

use super::conv::{avg_pool_3x3_same, max_pool_3x3_s2, max_pool_3x3_same, BasicConv2d, ConvSpec};
use super::weights::WeightTaker;
use crate::metrics::fid::error::FidError;

/// Loads the `BasicConv2d` `{prefix}.{name}`.
fn conv(w: &WeightTaker, prefix: &str, name: &str, spec: ConvSpec, d: &Device) -> Result<BasicConv2d, FidError> {
    BasicConv2d::load(w, &format!("{prefix}.{name}"), spec, d)
}

/// Applies the layers in order.
fn chain(layers: &[BasicConv2d], x: Tensor<4>) -> Tensor<4> {
    layers.iter().fold(x, |x, l| l.forward(x))
}

/// `FIDInceptionA`: 1×1, 5×5, double 3×3 and average-pool branches → 224 + pool_features channels, same size.
#[derive(Debug, Clone)]
pub struct FidInceptionA {
    b1x1: BasicConv2d,
    b5x5: [BasicConv2d; 2],
    b3x3dbl: [BasicConv2d; 3],
    pool: BasicConv2d,
}

impl FidInceptionA {
    /// Loads the block stored under `prefix` taking `cin` channels.
    pub fn load(w: &WeightTaker, prefix: &str, cin: usize, pool_features: usize, d: &Device) -> Result<Self, FidError> {
        let c = |name, spec| conv(w, prefix, name, spec, d);
        Ok(Self {
            b1x1: c("branch1x1", ConvSpec::new(cin, 64, 1))?,
            b5x5: [c("branch5x5_1", ConvSpec::new(cin, 48, 1))?, c("branch5x5_2", ConvSpec::same(48, 64, 5, 5))?],
            b3x3dbl: [
                c("branch3x3dbl_1", ConvSpec::new(cin, 64, 1))?,
                c("branch3x3dbl_2", ConvSpec::same(64, 96, 3, 3))?,
                c("branch3x3dbl_3", ConvSpec::same(96, 96, 3, 3))?,
            ],
            pool: c("branch_pool", ConvSpec::new(cin, pool_features, 1))?,
        })
    }

    /// x [N, cin, H, W] → [N, 224 + pool_features, H, W].
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let branches = vec![
            self.b1x1.forward(x.clone()),
            chain(&self.b5x5, x.clone()),
            chain(&self.b3x3dbl, x.clone()),
            self.pool.forward(avg_pool_3x3_same(x)),
        ];
        Tensor::cat(branches, 1)
    }
}

/// torchvision's `InceptionB` (Mixed_6a): stride-2 3×3, double 3×3 and max-pool branches → 480 + cin channels.
#[derive(Debug, Clone)]
pub struct InceptionB {
    b3x3: BasicConv2d,
    b3x3dbl: [BasicConv2d; 3],
}

impl InceptionB {
    /// Loads the block stored under `prefix` taking `cin` channels.
    pub fn load(w: &WeightTaker, prefix: &str, cin: usize, d: &Device) -> Result<Self, FidError> {
        let c = |name, spec| conv(w, prefix, name, spec, d);
        Ok(Self {
            b3x3: c("branch3x3", ConvSpec::new(cin, 384, 3).stride(2))?,
            b3x3dbl: [
                c("branch3x3dbl_1", ConvSpec::new(cin, 64, 1))?,
                c("branch3x3dbl_2", ConvSpec::same(64, 96, 3, 3))?,
                c("branch3x3dbl_3", ConvSpec::new(96, 96, 3).stride(2))?,
            ],
        })
    }

    /// x [N, cin, H, W] → [N, 480 + cin, (H − 3)/2 + 1, (W − 3)/2 + 1].
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let branches = vec![self.b3x3.forward(x.clone()), chain(&self.b3x3dbl, x.clone()), max_pool_3x3_s2(x)];
        Tensor::cat(branches, 1)
    }
}

/// `FIDInceptionC`: 1×1, factorised 7×7, double factorised 7×7 and average-pool branches → 768 channels.
#[derive(Debug, Clone)]
pub struct FidInceptionC {
    b1x1: BasicConv2d,
    b7x7: [BasicConv2d; 3],
    b7x7dbl: [BasicConv2d; 5],
    pool: BasicConv2d,
}

impl FidInceptionC {
    /// Loads the block stored under `prefix` taking `cin` channels with `c7` inner channels.
    pub fn load(w: &WeightTaker, prefix: &str, cin: usize, c7: usize, d: &Device) -> Result<Self, FidError> {
        let c = |name, spec| conv(w, prefix, name, spec, d);
        Ok(Self {
            b1x1: c("branch1x1", ConvSpec::new(cin, 192, 1))?,
            b7x7: [
                c("branch7x7_1", ConvSpec::new(cin, c7, 1))?,
                c("branch7x7_2", ConvSpec::same(c7, c7, 1, 7))?,
                c("branch7x7_3", ConvSpec::same(c7, 192, 7, 1))?,
            ],
            b7x7dbl: [
                c("branch7x7dbl_1", ConvSpec::new(cin, c7, 1))?,
                c("branch7x7dbl_2", ConvSpec::same(c7, c7, 7, 1))?,
                c("branch7x7dbl_3", ConvSpec::same(c7, c7, 1, 7))?,
                c("branch7x7dbl_4", ConvSpec::same(c7, c7, 7, 1))?,
                c("branch7x7dbl_5", ConvSpec::same(c7, 192, 1, 7))?,
            ],
            pool: c("branch_pool", ConvSpec::new(cin, 192, 1))?,
        })
    }

    /// x [N, cin, H, W] → [N, 768, H, W].
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let branches = vec![
            self.b1x1.forward(x.clone()),
            chain(&self.b7x7, x.clone()),
            chain(&self.b7x7dbl, x.clone()),
            self.pool.forward(avg_pool_3x3_same(x)),
        ];
        Tensor::cat(branches, 1)
    }
}

/// torchvision's `InceptionD` (Mixed_7a): stride-2 3×3, 7×7 then stride-2 3×3, and max-pool branches → 512 + cin.
#[derive(Debug, Clone)]
pub struct InceptionD {
    b3x3: [BasicConv2d; 2],
    b7x7x3: [BasicConv2d; 4],
}

impl InceptionD {
    /// Loads the block stored under `prefix` taking `cin` channels.
    pub fn load(w: &WeightTaker, prefix: &str, cin: usize, d: &Device) -> Result<Self, FidError> {
        let c = |name, spec| conv(w, prefix, name, spec, d);
        Ok(Self {
            b3x3: [
                c("branch3x3_1", ConvSpec::new(cin, 192, 1))?,
                c("branch3x3_2", ConvSpec::new(192, 320, 3).stride(2))?,
            ],
            b7x7x3: [
                c("branch7x7x3_1", ConvSpec::new(cin, 192, 1))?,
                c("branch7x7x3_2", ConvSpec::same(192, 192, 1, 7))?,
                c("branch7x7x3_3", ConvSpec::same(192, 192, 7, 1))?,
                c("branch7x7x3_4", ConvSpec::new(192, 192, 3).stride(2))?,
            ],
        })
    }

    /// x [N, cin, H, W] → [N, 512 + cin, (H − 3)/2 + 1, (W − 3)/2 + 1].
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let branches = vec![chain(&self.b3x3, x.clone()), chain(&self.b7x7x3, x.clone()), max_pool_3x3_s2(x)];
        Tensor::cat(branches, 1)
    }
}

/// The pool branch of an E block.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EPool {
    /// `FIDInceptionE_1` (Mixed_7b): average without counting the padding.
    Average,
    /// `FIDInceptionE_2` (Mixed_7c): max-pool 3×3, stride 1, padding 1.
    Max,
}

/// `FIDInceptionE_1` / `FIDInceptionE_2`: 1×1, split 3×3, double split 3×3 and pool branches → 2048 channels.
#[derive(Debug, Clone)]
pub struct FidInceptionE {
    b1x1: BasicConv2d,
    b3x3_1: BasicConv2d,
    b3x3_2: [BasicConv2d; 2],
    b3x3dbl: [BasicConv2d; 2],
    b3x3dbl_3: [BasicConv2d; 2],
    pool: BasicConv2d,
    pool_kind: EPool,
}

impl FidInceptionE {
    /// Loads the block stored under `prefix` taking `cin` channels, with the given pool branch.
    pub fn load(w: &WeightTaker, prefix: &str, cin: usize, pool_kind: EPool, d: &Device) -> Result<Self, FidError> {
        let c = |name, spec| conv(w, prefix, name, spec, d);
        Ok(Self {
            b1x1: c("branch1x1", ConvSpec::new(cin, 320, 1))?,
            b3x3_1: c("branch3x3_1", ConvSpec::new(cin, 384, 1))?,
            b3x3_2: [
                c("branch3x3_2a", ConvSpec::same(384, 384, 1, 3))?,
                c("branch3x3_2b", ConvSpec::same(384, 384, 3, 1))?,
            ],
            b3x3dbl: [
                c("branch3x3dbl_1", ConvSpec::new(cin, 448, 1))?,
                c("branch3x3dbl_2", ConvSpec::same(448, 384, 3, 3))?,
            ],
            b3x3dbl_3: [
                c("branch3x3dbl_3a", ConvSpec::same(384, 384, 1, 3))?,
                c("branch3x3dbl_3b", ConvSpec::same(384, 384, 3, 1))?,
            ],
            pool: c("branch_pool", ConvSpec::new(cin, 192, 1))?,
            pool_kind,
        })
    }

    /// x [N, cin, H, W] → [N, 2048, H, W].
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let split = |pair: &[BasicConv2d; 2], y: Tensor<4>| {
            Tensor::cat(vec![pair[0].forward(y.clone()), pair[1].forward(y)], 1)
        };
        let pooled = match self.pool_kind {
            EPool::Average => avg_pool_3x3_same(x.clone()),
            EPool::Max => max_pool_3x3_same(x.clone()),
        };
        let branches = vec![
            self.b1x1.forward(x.clone()),
            split(&self.b3x3_2, self.b3x3_1.forward(x.clone())),
            split(&self.b3x3dbl_3, chain(&self.b3x3dbl, x)),
            self.pool.forward(pooled),
        ];
        Tensor::cat(branches, 1)
    }
}
