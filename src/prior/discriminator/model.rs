//! PanoHead's dual discriminator as one burn [`Module`]: loading from a weights file, the forward pass on
//! {image, image_raw, image_mask} with camera labels, and the exact input gradient of the summed logits written
//! out as burn operations (the first half of the R1 penalty's double backward).
//!
//! burn 0.22's autodiff is first-order only (its backward steps run on the inner backend, and the dispatch layer
//! refuses to nest autodiff), so d logits / d input cannot be differentiated again through `backward()`. Instead
//! [`DualDiscriminator::input_gradient`] computes that gradient with ordinary differentiable operations —
//! transposed convolutions with the layers' own weights, the activations' slopes, the minibatch-stddev derivative
//! and the transposed resizes — from a traced forward pass. A single first-order `backward()` of a penalty built
//! from it then yields exact R1 parameter gradients.

use std::path::Path;

use anyhow::Result;
use burn::prelude::*;

use super::arch::DiscArchitecture;
use super::block::{BlockTrace, DiscBlock};
use super::conditioning::CameraMapping;
use super::epilogue::{Epilogue, EpilogueTrace};
use super::input::DiscInput;
use crate::prior::layers::Loader;
use crate::prior::weights::WeightMap;

/// PanoHead's `MaskDualDiscriminatorV2`.
#[derive(Module, Debug)]
pub struct DualDiscriminator {
    /// The residual blocks `b{res}`, highest resolution first.
    pub blocks: Vec<DiscBlock>,
    /// The epilogue `b4`.
    pub epilogue: Epilogue,
    /// The camera conditioning `mapping`.
    pub mapping: CameraMapping,
    /// The top-level FIR filter buffer (`resample_filter`, kept for the state dict).
    pub resample_filter: Tensor<2>,
    /// The sizes read from the weights file.
    #[module(skip)]
    pub arch: DiscArchitecture,
}

/// A traced forward pass: the logits, PanoHead's intermediates and what the input gradient needs.
#[derive(Debug, Clone)]
pub struct DiscTrace {
    /// The images the pass saw.
    pub input: DiscInput,
    /// The assembled 7-channel input [N, 7, R, R].
    pub d_input: Tensor<4>,
    /// Output of each block, in block order.
    pub block_outputs: Vec<Tensor<4>>,
    /// Traces of the blocks.
    pub blocks: Vec<BlockTrace>,
    /// The epilogue's intermediates and trace.
    pub epilogue: EpilogueTrace,
    /// Logits [N, 1].
    pub logits: Tensor<2>,
}

impl DualDiscriminator {
    /// Loads a discriminator from a safetensors file (PanoHead key names, optional `param.` prefix).
    pub fn load(path: &Path, device: &Device) -> Result<Self> {
        Self::from_weights(&WeightMap::load(path)?, path, device)
    }

    /// Builds the discriminator from parsed weights after checking them strictly; `path` names the file in errors.
    pub fn from_weights(weights: &WeightMap, path: &Path, device: &Device) -> Result<Self> {
        let arch = DiscArchitecture::from_weights(weights, path)?;
        arch.validate(weights, path)?;
        Self::build(weights, arch, device)
    }

    /// Builds the modules of `arch` from weights already validated against it.
    pub fn build(weights: &WeightMap, arch: DiscArchitecture, device: &Device) -> Result<Self> {
        let l = Loader { weights, device };
        let blocks = arch
            .block_resolutions
            .iter()
            .enumerate()
            .map(|(i, &res)| DiscBlock::load(&l, res, i == 0, arch.conv_clamp))
            .collect::<Result<Vec<_>>>()?;
        Ok(Self {
            blocks,
            epilogue: Epilogue::load(&l, arch.conv_clamp, arch.mbstd_group_size, arch.mbstd_channels)?,
            mapping: CameraMapping::load(&l, arch.mapping_layers, arch.mapping_lr_mul)?,
            resample_filter: l.tensor("resample_filter")?,
            arch,
        })
    }

    /// Logits [N, 1] of the images under camera labels c [N, c_dim] (PanoHead's `D(img, c)`; any blur is the
    /// loss's business, see [`crate::prior::gan_loss`]).
    ///
    /// # Panics
    /// When N is not a multiple of the minibatch-stddev group min(4, N), as in PanoHead.
    pub fn forward(&self, input: &DiscInput, c: Tensor<2>) -> Tensor<2> {
        let x = self.blocks.iter().fold(input.assemble(), |x, b| b.forward(x));
        self.epilogue.forward(x, self.mapping.forward(c))
    }

    /// [`DualDiscriminator::forward`] keeping every intermediate and the layers' traces.
    pub fn forward_traced(&self, input: &DiscInput, c: Tensor<2>) -> DiscTrace {
        let d_input = input.assemble();
        let mut x = d_input.clone();
        let (mut block_outputs, mut blocks) = (Vec::new(), Vec::new());
        for block in &self.blocks {
            let (y, trace) = block.forward_traced(x);
            block_outputs.push(y.clone());
            blocks.push(trace);
            x = y;
        }
        let (logits, epilogue) = self.epilogue.forward_traced(x, self.mapping.forward(c));
        DiscTrace { input: input.clone(), d_input, block_outputs, blocks, epilogue, logits }
    }

    /// d(Σ logits)/d(image, image_raw, image_mask) of a traced pass, as a differentiable expression in the
    /// parameters and the inputs (so that a penalty on it can be back-propagated once more).
    pub fn input_gradient(&self, trace: &DiscTrace) -> DiscInput {
        let g = self.epilogue.backward_input(&trace.epilogue);
        let g = self.blocks.iter().zip(&trace.blocks).rev().fold(g, |g, (b, t)| b.backward_input(g, t));
        trace.input.split_gradient(g)
    }
}
