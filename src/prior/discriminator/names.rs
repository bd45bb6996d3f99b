//! The discriminator's tensors under PanoHead's `state_dict` names: one list of (name, parameter or buffer) that
//! drives the export of weights and the look-up of a parameter's gradient by name.

use burn::module::Param;
use burn::prelude::*;
use burn::tensor::Gradients;

use super::conv::DiscConv;
use super::model::DualDiscriminator;
use crate::prior::layers::EqLinear;

/// A parameter or buffer of the discriminator, by rank.
#[derive(Debug, Clone, Copy)]
pub enum NamedTensor<'a> {
    /// A rank-1 parameter (biases).
    Param1(&'a Param<Tensor<1>>),
    /// A rank-2 parameter (FC weights).
    Param2(&'a Param<Tensor<2>>),
    /// A rank-4 parameter (convolution weights).
    Param4(&'a Param<Tensor<4>>),
    /// A buffer (the resampling filters).
    Buffer(&'a Tensor<2>),
}

impl NamedTensor<'_> {
    /// Shape and row-major values on the host.
    pub fn host(&self) -> (Vec<usize>, Vec<f32>) {
        match self {
            Self::Param1(p) => to_host(p.val()),
            Self::Param2(p) => to_host(p.val()),
            Self::Param4(p) => to_host(p.val()),
            Self::Buffer(t) => to_host((*t).clone()),
        }
    }

    /// The parameter's gradient in `grads`, flattened; `None` for buffers and for parameters without one.
    pub fn grad(&self, grads: &Gradients) -> Option<Vec<f32>> {
        match self {
            Self::Param1(p) => p.val().grad(grads).map(|g| to_host(g).1),
            Self::Param2(p) => p.val().grad(grads).map(|g| to_host(g).1),
            Self::Param4(p) => p.val().grad(grads).map(|g| to_host(g).1),
            Self::Buffer(_) => None,
        }
    }

    /// Whether this is a learnable parameter.
    pub fn is_param(&self) -> bool {
        !matches!(self, Self::Buffer(_))
    }
}

impl DualDiscriminator {
    /// Every parameter and buffer under its PanoHead name, in the order of [`super::DiscArchitecture::keys`].
    pub fn named_tensors(&self) -> Vec<(String, NamedTensor<'_>)> {
        let mut out = vec![("resample_filter".to_string(), NamedTensor::Buffer(&self.resample_filter))];
        for (block, res) in self.blocks.iter().zip(&self.arch.block_resolutions) {
            let p = format!("b{res}");
            if let Some(f) = &block.fromrgb {
                conv_tensors(&mut out, &format!("{p}.fromrgb"), f);
            }
            conv_tensors(&mut out, &format!("{p}.conv0"), &block.conv0);
            conv_tensors(&mut out, &format!("{p}.conv1"), &block.conv1);
            conv_tensors(&mut out, &format!("{p}.skip"), &block.skip);
            out.push((format!("{p}.resample_filter"), NamedTensor::Buffer(&block.resample_filter)));
        }
        linear_tensors(&mut out, "mapping.embed", &self.mapping.embed);
        for (i, fc) in self.mapping.fcs.iter().enumerate() {
            linear_tensors(&mut out, &format!("mapping.fc{i}"), fc);
        }
        conv_tensors(&mut out, "b4.conv", &self.epilogue.conv);
        linear_tensors(&mut out, "b4.fc", &self.epilogue.fc);
        linear_tensors(&mut out, "b4.out", &self.epilogue.out);
        out
    }

    /// The gradient of the parameter PanoHead calls `name`, flattened; `None` when the name is unknown, names a
    /// buffer, or the parameter got no gradient.
    pub fn param_grad(&self, name: &str, grads: &Gradients) -> Option<Vec<f32>> {
        self.named_tensors().into_iter().find(|(n, _)| n == name).and_then(|(_, t)| t.grad(grads))
    }
}

fn conv_tensors<'a>(out: &mut Vec<(String, NamedTensor<'a>)>, p: &str, l: &'a DiscConv) {
    out.push((format!("{p}.weight"), NamedTensor::Param4(&l.weight)));
    if let Some(b) = &l.bias {
        out.push((format!("{p}.bias"), NamedTensor::Param1(b)));
    }
    out.push((format!("{p}.resample_filter"), NamedTensor::Buffer(&l.resample_filter)));
}

fn linear_tensors<'a>(out: &mut Vec<(String, NamedTensor<'a>)>, p: &str, l: &'a EqLinear) {
    out.push((format!("{p}.weight"), NamedTensor::Param2(&l.weight)));
    out.push((format!("{p}.bias"), NamedTensor::Param1(&l.bias)));
}

fn to_host<const D: usize>(t: Tensor<D>) -> (Vec<usize>, Vec<f32>) {
    let shape = t.dims().to_vec();
    let data = t.into_data().convert::<f32>().try_into_vec::<f32>().expect("float tensors convert to f32");
    (shape, data)
}
