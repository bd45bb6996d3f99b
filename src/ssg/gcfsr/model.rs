//! The GCFSR network as one burn [`Module`], with one field per top-level entry of GCFSR's `state_dict`.
//!
//! [`Gcfsr::build`] assembles the modules from a [`WeightMap`] that has already been checked against the
//! configuration (see [`super::io`] for files and [`super::init`] for random weights); [`Gcfsr::named_params`] lists
//! every parameter under its `state_dict` name, which exporting and gradient look-up share. The forward pass lives
//! in the `encoder` and `decoder` files and [`super::forward`].

use anyhow::Result;
use burn::module::ParamId;
use burn::prelude::*;
use burn::tensor::Gradients;

use super::config::GcfsrConfig;
use super::conv::{ConvLayer, ConvLayerForm};
use super::modulated::{StyleConv, ToRgb};
use super::params::{to_host, NamedParam, ParamList, ParamRef};
use crate::prior::layers::{EqLinear, Loader};
use crate::prior::weights::{resample_filter_4x4, HostTensor, WeightMap};

/// GCFSR or GCFSR_blind.
#[derive(Module, Debug)]
pub struct Gcfsr {
    /// ConvLayer(3, C\[S\]) on the input image.
    pub conv_body_first: ConvLayer,
    /// Down-sampling ConvLayers S → S/2 → … → 16.
    pub conv_body_down: Vec<ConvLayer>,
    /// EqualLinear(1, C\[r\]) on in_size, one per encoder resolution (S first).
    pub condition_scale1: Vec<EqLinear>,
    /// The second scale of each encoder resolution.
    pub condition_scale2: Vec<EqLinear>,
    /// ConvLayer(C\[r\], C\[r\]) without activation on each encoder feature (the shift).
    pub condition_shift: Vec<ConvLayer>,
    /// Down-sampling ConvLayer 16 → 8 on the style path.
    pub final_down1: ConvLayer,
    /// Down-sampling ConvLayer 8 → 4 on the style path.
    pub final_down2: ConvLayer,
    /// EqualLinear with leaky ReLU: the flattened 4×4 map → all style codes.
    pub final_linear: EqLinear,
    /// ConvLayer(C\[16\], C\[16\]) that starts the decoder.
    pub final_conv: ConvLayer,
    /// The conditioned StyleConv at 16².
    pub style_conv1: StyleConv,
    /// ToRGB at 16² (no skip).
    pub to_rgb1: ToRgb,
    /// Two StyleConvs per decoder resolution 32 … S: up-sampling, then conditioned.
    pub style_convs: Vec<StyleConv>,
    /// ToRGB per decoder resolution 32 … S.
    pub to_rgbs: Vec<ToRgb>,
    /// GCFSR's unused `noises.noise{n}` buffers, kept so an export loads strictly in GCFSR again.
    pub noise_buffers: Vec<Tensor<4>>,
    /// The configuration the modules were built for.
    #[module(skip)]
    pub config: GcfsrConfig,
}

impl Gcfsr {
    /// Builds the network for `config` from `weights`, which must hold [`GcfsrConfig::keys`] (checked by the
    /// callers; a missing tensor is still an error here).
    pub fn build(config: &GcfsrConfig, weights: &WeightMap, device: &Device) -> Result<Self> {
        let l = Loader { weights, device };
        let kernel = Tensor::<1>::from_floats(resample_filter_4x4(), device).reshape([4, 4]);
        let k = &kernel;
        let levels = config.encoder_resolutions().len();
        let list = |f: &dyn Fn(usize) -> Result<ConvLayer>, n: usize| (0..n).map(f).collect::<Result<Vec<_>>>();
        let linears = |which: &str| {
            (0..levels).map(|j| EqLinear::load(&l, &format!("{which}.{j}"), 1.0, false)).collect::<Result<Vec<_>>>()
        };
        let decoder_blocks = config.decoder_resolutions().len();
        Ok(Self {
            conv_body_first: ConvLayer::load(&l, "conv_body_first", ConvLayerForm::Plain, k)?,
            conv_body_down: list(
                &|i| ConvLayer::load(&l, &format!("conv_body_down.{i}"), ConvLayerForm::Down, k),
                levels - 1,
            )?,
            condition_scale1: linears("condition_scale1")?,
            condition_scale2: linears("condition_scale2")?,
            condition_shift: list(
                &|j| ConvLayer::load(&l, &format!("condition_shift.{j}"), ConvLayerForm::Linear, k),
                levels,
            )?,
            final_down1: ConvLayer::load(&l, "final_down1", ConvLayerForm::Down, k)?,
            final_down2: ConvLayer::load(&l, "final_down2", ConvLayerForm::Down, k)?,
            final_linear: EqLinear::load(&l, "final_linear", 1.0, true)?,
            final_conv: ConvLayer::load(&l, "final_conv", ConvLayerForm::Plain, k)?,
            style_conv1: StyleConv::load(&l, "style_conv1", false, k)?,
            to_rgb1: ToRgb::load(&l, "to_rgb1", k)?,
            style_convs: (0..2 * decoder_blocks)
                .map(|n| StyleConv::load(&l, &format!("style_convs.{n}"), n % 2 == 0, k))
                .collect::<Result<Vec<_>>>()?,
            to_rgbs: (0..decoder_blocks).map(|b| ToRgb::load(&l, &format!("to_rgbs.{b}"), k)).collect::<Result<_>>()?,
            noise_buffers: (0..config.num_layers())
                .map(|n| l.tensor::<4>(&format!("noises.noise{n}")))
                .collect::<Result<Vec<_>>>()?,
            config: config.clone(),
        })
    }

    /// Every parameter with its `state_dict` name and PyTorch shape.
    pub fn named_params(&self) -> Vec<NamedParam<'_>> {
        let mut out = ParamList::default();
        self.conv_body_first.params("conv_body_first", &mut out);
        for (i, c) in self.conv_body_down.iter().enumerate() {
            c.params(&format!("conv_body_down.{i}"), &mut out);
        }
        for (which, list) in
            [("condition_scale1", &self.condition_scale1), ("condition_scale2", &self.condition_scale2)]
        {
            for (j, lin) in list.iter().enumerate() {
                linear_params(lin, &format!("{which}.{j}"), &mut out);
            }
        }
        for (j, c) in self.condition_shift.iter().enumerate() {
            c.params(&format!("condition_shift.{j}"), &mut out);
        }
        self.final_down1.params("final_down1", &mut out);
        self.final_down2.params("final_down2", &mut out);
        linear_params(&self.final_linear, "final_linear", &mut out);
        self.final_conv.params("final_conv", &mut out);
        self.style_conv1.params("style_conv1", &mut out);
        self.to_rgb1.params("to_rgb1", &mut out);
        for (n, s) in self.style_convs.iter().enumerate() {
            s.params(&format!("style_convs.{n}"), &mut out);
        }
        for (b, t) in self.to_rgbs.iter().enumerate() {
            t.params(&format!("to_rgbs.{b}"), &mut out);
        }
        out.entries
    }

    /// The gradient of the parameter named `name` (GCFSR's `state_dict` name), row-major, if it has one.
    pub fn param_grad(&self, name: &str, grads: &Gradients) -> Option<Vec<f32>> {
        self.named_params().into_iter().find(|p| p.name == name).and_then(|p| p.param.grad(grads))
    }

    /// Every parameter's id with its `state_dict` name (for [`crate::prior::optim::Adam::name_parameters`]).
    pub fn parameter_names(&self) -> Vec<(ParamId, String)> {
        self.named_params().into_iter().map(|p| (p.param.id(), p.name)).collect()
    }

    /// The device the weights live on.
    pub fn device(&self) -> Device {
        self.final_linear.weight.val().device()
    }

    /// Number of learnable values.
    pub fn num_params(&self) -> usize {
        self.named_params().iter().map(|p| p.torch_shape.iter().product::<usize>()).sum()
    }

    /// Every tensor of the `state_dict` (parameters and the noise buffers) on the host, by name.
    pub fn state_dict(&self) -> WeightMap {
        let mut map = WeightMap::default();
        for p in self.named_params() {
            map.tensors.insert(p.name, HostTensor { shape: p.torch_shape, data: p.param.values() });
        }
        for (n, b) in self.noise_buffers.iter().enumerate() {
            let shape = b.dims().to_vec();
            map.tensors.insert(format!("noises.noise{n}"), HostTensor { shape, data: to_host(b.clone()) });
        }
        map
    }
}

fn linear_params<'a>(lin: &'a EqLinear, prefix: &str, out: &mut ParamList<'a>) {
    out.add(prefix, "weight", ParamRef::R2(&lin.weight));
    out.add(prefix, "bias", ParamRef::R1(&lin.bias));
}
