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

/// What the super-resolution network returns.
pub struct SrOutput {
    /// The high-resolution image [N, 3, R, R].
    pub image: Tensor<4>,
    /// The raw image as PanoHead returns it when its in-place skip connection aliases it (see
    /// [`super::config::RenderSettings::sr_inplace_alias`]): the raw image plus block 0's ToRGB. `None` when no
    /// aliasing happens (the input was resized, or block 0 up-samples into a new tensor).
    pub aliased_raw: Option<Tensor<4>>,
}

/// The super-resolution network.
#[derive(Module, Debug)]
pub struct SuperResolution {
    /// The blocks `superresolution.block0`, `block1`, …, in order.
    pub blocks: Vec<SynthesisBlock>,
    /// Side the raw image and the features are resized to before block 0.
    pub input_resolution: usize,
    /// Whether that resize is antialiased.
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

    /// rgb [N, 3, h, w], features [N, C, h, w], ws [N, num_ws, w_dim] → image [N, 3, R, R], and the aliased raw
    /// image when `inplace_alias` is set and PanoHead's in-place skip connection would apply.
    pub fn forward(
        &self,
        rgb: Tensor<4>,
        features: Tensor<4>,
        ws: Tensor<3>,
        noise: NoiseMode,
        inplace_alias: bool,
    ) -> SrOutput {
        let [n, num_ws, wd] = ws.dims();
        let last = ws.narrow(1, num_ws - 1, 1).reshape([n, wd]);
        let rows = [last.clone(), last.clone(), last];
        let r = self.input_resolution;
        let unresized = rgb.dims()[3] == r && rgb.dims()[2] == r;
        let mut x = resize_bilinear(features, r, r, self.antialias);
        let mut img = resize_bilinear(rgb, r, r, self.antialias);
        let mut aliased_raw = None;
        for (k, block) in self.blocks.iter().enumerate() {
            let (nx, nimg) = block.forward(Some(x), Some(img), &rows, noise);
            x = nx;
            img = nimg;
            if k == 0 && inplace_alias && unresized && !block.up {
                aliased_raw = Some(img.clone());
            }
        }
        SrOutput { image: img, aliased_raw }
    }
}
