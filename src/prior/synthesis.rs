//! StyleGAN2's synthesis network in the "skip" architecture: the backbone that writes the tri-grid, the background
//! network, and (with [`SynthesisBlock`]s fed an input) the super-resolution stage.
//!
//! Block 4 starts from a learned constant and has one convolution; every later block up-samples with its first
//! convolution and adds its ToRGB output to the up-sampled image of the previous blocks. Block `i` reads
//! `num_conv + 1` consecutive w rows and advances by `num_conv`, so neighbouring blocks share one w (the ToRGB of one
//! and the first convolution of the next).

use burn::module::Param;
use burn::prelude::*;

use super::config::NoiseMode;
use super::layers::{upsample2d, Loader, SynthesisLayer, ToRgb};
use super::weights::SynthesisArch;
use anyhow::Result;

/// One synthesis block: optional constant input, conv0 (absent in block 4), conv1, ToRGB.
#[derive(Module, Debug)]
pub struct SynthesisBlock {
    /// Learned input [C, 4, 4] of the constant block 4 (`const`); `None` in every other block.
    pub constant: Option<Param<Tensor<3>>>,
    /// First convolution, up-sampling ×2 when `up`; absent in the constant block.
    pub conv0: Option<SynthesisLayer>,
    /// Second convolution, at the block's resolution.
    pub conv1: SynthesisLayer,
    /// Features → the block's contribution to the running image.
    pub torgb: ToRgb,
    /// 4×4 FIR filter that up-samples the running image (buffer).
    pub resample_filter: Tensor<2>,
    /// Whether the block doubles the resolution (conv0 and the image path).
    pub up: bool,
}

impl SynthesisBlock {
    /// Loads a block; `first` = starts from the constant (no conv0).
    pub fn load(l: &Loader, prefix: &str, first: bool, up: bool, conv_clamp: Option<f32>) -> Result<Self> {
        let constant = if first { Some(l.param(&format!("{prefix}.const"))?) } else { None };
        let conv0 =
            if first { None } else { Some(SynthesisLayer::load(l, &format!("{prefix}.conv0"), up, conv_clamp)?) };
        Ok(Self {
            constant,
            conv0,
            conv1: SynthesisLayer::load(l, &format!("{prefix}.conv1"), false, conv_clamp)?,
            torgb: ToRgb::load(l, &format!("{prefix}.torgb"), conv_clamp)?,
            resample_filter: l.tensor(&format!("{prefix}.resample_filter"))?,
            up: up && !first,
        })
    }

    /// Number of convolution layers (w rows it advances by).
    pub fn num_conv(&self) -> usize {
        if self.conv0.is_some() {
            2
        } else {
            1
        }
    }

    /// Runs the block on features `x` (None for the constant block) and the running image `img`, with the
    /// `num_conv + 1` w rows `ws` [N, w_dim] each.
    pub fn forward(
        &self,
        x: Option<Tensor<4>>,
        img: Option<Tensor<4>>,
        ws: &[Tensor<2>],
        noise: NoiseMode,
    ) -> (Tensor<4>, Tensor<4>) {
        let n = ws[0].dims()[0];
        let mut wi = ws.iter().cloned();
        let x = match (&self.constant, &self.conv0, x) {
            (Some(c), _, _) => {
                let [ch, h, w] = c.val().dims();
                let x = c.val().unsqueeze_dim::<4>(0).expand([n, ch, h, w]);
                self.conv1.forward(x, wi.next().expect("w row"), noise)
            }
            (None, Some(conv0), Some(x)) => {
                let x = conv0.forward(x, wi.next().expect("w row"), noise);
                self.conv1.forward(x, wi.next().expect("w row"), noise)
            }
            _ => panic!("synthesis block without input"),
        };
        let y = self.torgb.forward(x.clone(), wi.next().expect("w row"));
        let img = match img {
            Some(img) if self.up => upsample2d(img, &self.resample_filter) + y,
            Some(img) => img + y,
            None => y,
        };
        (x, img)
    }
}

/// A full synthesis network (blocks 4 … resolution).
#[derive(Module, Debug)]
pub struct SynthesisNetwork {
    /// Blocks from 4² up to the output resolution, in order.
    pub blocks: Vec<SynthesisBlock>,
}

impl SynthesisNetwork {
    /// Loads `{prefix}.b4 …` for `arch`.
    pub fn load(l: &Loader, prefix: &str, arch: &SynthesisArch) -> Result<Self> {
        let blocks = arch
            .resolutions
            .iter()
            .enumerate()
            .map(|(i, res)| SynthesisBlock::load(l, &format!("{prefix}.b{res}"), i == 0, true, None))
            .collect::<Result<Vec<_>>>()?;
        Ok(Self { blocks })
    }

    /// Number of w rows consumed.
    pub fn num_ws(&self) -> usize {
        self.blocks.iter().map(SynthesisBlock::num_conv).sum::<usize>() + 1
    }

    /// ws [N, ≥num_ws, w_dim] → image [N, img_channels, res, res].
    pub fn forward(&self, ws: Tensor<3>, noise: NoiseMode) -> Tensor<4> {
        let [n, _, wd] = ws.dims();
        let rows: Vec<Tensor<2>> = (0..self.num_ws()).map(|i| ws.clone().narrow(1, i, 1).reshape([n, wd])).collect();
        let mut x = None;
        let mut img = None;
        let mut w_idx = 0;
        for block in &self.blocks {
            let k = block.num_conv();
            let (nx, nimg) = block.forward(x, img, &rows[w_idx..w_idx + k + 1], noise);
            x = Some(nx);
            img = Some(nimg);
            w_idx += k;
        }
        img.expect("at least one block")
    }
}
