//! The super-resolution stage on the last w: PanoHead's `SuperresolutionHybrid8XDC` (input resized to 128², two
//! up-sampling blocks to 512²) and the smaller layouts of EG3D's 2X/4X classes and the reference fixture (input
//! resized to the first block's resolution, first block without up-sampling).
//!
//! Every block is a StyleGAN2 synthesis block in the skip architecture that takes the feature image as `x` and the
//! raw RGB as the running image; all layers read the last w row, noise is PanoHead's `superresolution_noise_mode`
//! ('none'), and every layer output is clamped at ±256 (PanoHead's fp16 `conv_clamp`, which it also applies in fp32).
//! Which blocks up-sample follows from the block resolutions and the input resolution (see
//! [`super::weights::Architecture::sr_input_resolution`]).

use burn::prelude::*;

use super::config::NoiseMode;
use super::layers::Loader;
use super::resize::resize_bilinear;
use super::synthesis::SynthesisBlock;
use super::weights::SrBlockArch;
use anyhow::Result;

/// The super-resolution network.
#[derive(Module, Debug)]
pub struct SuperResolution {
    pub blocks: Vec<SynthesisBlock>,
    pub input_resolution: usize,
    pub antialias: bool,
}

impl SuperResolution {
    /// Loads `superresolution.block*` for the given layout.
    pub fn load(
        l: &Loader,
        blocks: &[SrBlockArch],
        input_resolution: usize,
        conv_clamp: Option<f32>,
        antialias: bool,
    ) -> Result<Self> {
        let mut res = input_resolution;
        let mut out = Vec::new();
        for (k, b) in blocks.iter().enumerate() {
            let up = b.resolution > res;
            let block = SynthesisBlock::load(l, &format!("superresolution.block{k}"), false, up, conv_clamp)?;
            out.push(block);
            res = b.resolution;
        }
        Ok(Self { blocks: out, input_resolution, antialias })
    }

    /// rgb [N, 3, h, w], features [N, C, h, w], ws [N, num_ws, w_dim] → image [N, 3, R, R].
    pub fn forward(&self, rgb: Tensor<4>, features: Tensor<4>, ws: Tensor<3>, noise: NoiseMode) -> Tensor<4> {
        let [n, num_ws, wd] = ws.dims();
        let last = ws.narrow(1, num_ws - 1, 1).reshape([n, wd]);
        let rows = [last.clone(), last.clone(), last];
        let r = self.input_resolution;
        let mut x = resize_bilinear(features, r, r, self.antialias);
        let mut img = resize_bilinear(rgb, r, r, self.antialias);
        for block in &self.blocks {
            let (nx, nimg) = block.forward(Some(x), Some(img), &rows, noise);
            x = nx;
            img = nimg;
        }
        img
    }
}
