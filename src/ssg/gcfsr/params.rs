//! GCFSR's parameters by their `state_dict` names: one list built from the modules, used to export the weights,
//! to read gradients by name, to key an optimiser's moments by name and to count parameters.
//!
//! The modules keep some weights in a shape that suits the computation (a modulated convolution's
//! [1, out, in, k, k] as [out, in, k, k]); each entry records the PyTorch shape as well, so an exported file has
//! exactly the names and shapes GCFSR's `load_state_dict` expects.

use burn::module::{Param, ParamId};
use burn::prelude::*;
use burn::tensor::Gradients;

/// A borrowed parameter of one of the ranks GCFSR uses.
#[derive(Debug, Clone, Copy)]
pub enum ParamRef<'a> {
    /// Biases, noise strengths.
    R1(&'a Param<Tensor<1>>),
    /// Linear weights.
    R2(&'a Param<Tensor<2>>),
    /// Convolution weights and ToRGB biases.
    R4(&'a Param<Tensor<4>>),
}

impl ParamRef<'_> {
    /// The current values, row-major.
    pub fn values(&self) -> Vec<f32> {
        match self {
            ParamRef::R1(p) => to_host(p.val()),
            ParamRef::R2(p) => to_host(p.val()),
            ParamRef::R4(p) => to_host(p.val()),
        }
    }

    /// The gradient in `grads`, row-major, if the parameter took part in the graph.
    pub fn grad(&self, grads: &Gradients) -> Option<Vec<f32>> {
        match self {
            ParamRef::R1(p) => p.val().grad(grads).map(to_host),
            ParamRef::R2(p) => p.val().grad(grads).map(to_host),
            ParamRef::R4(p) => p.val().grad(grads).map(to_host),
        }
    }

    /// The parameter's id (new in every process; [`crate::prior::optim::Adam`] keys moments by name instead).
    pub fn id(&self) -> ParamId {
        match self {
            ParamRef::R1(p) => p.id,
            ParamRef::R2(p) => p.id,
            ParamRef::R4(p) => p.id,
        }
    }

    /// The tensor's own dimensions.
    pub fn dims(&self) -> Vec<usize> {
        match self {
            ParamRef::R1(p) => p.val().dims().to_vec(),
            ParamRef::R2(p) => p.val().dims().to_vec(),
            ParamRef::R4(p) => p.val().dims().to_vec(),
        }
    }
}

/// One parameter with its `state_dict` name and PyTorch shape.
#[derive(Debug, Clone)]
pub struct NamedParam<'a> {
    /// GCFSR's `state_dict` name.
    pub name: String,
    /// The shape GCFSR stores it with.
    pub torch_shape: Vec<usize>,
    /// The parameter.
    pub param: ParamRef<'a>,
}

/// Collects [`NamedParam`]s under a name prefix.
#[derive(Debug, Default)]
pub struct ParamList<'a> {
    /// The entries, in the order the modules added them.
    pub entries: Vec<NamedParam<'a>>,
}

impl<'a> ParamList<'a> {
    /// Adds `param` as `{prefix}.{leaf}`, stored in PyTorch with the tensor's own shape.
    pub fn add(&mut self, prefix: &str, leaf: &str, param: ParamRef<'a>) {
        let shape = param.dims();
        self.add_shaped(prefix, leaf, param, shape);
    }

    /// Adds `param` as `{prefix}.{leaf}` with the PyTorch shape `torch_shape` (same number of elements).
    pub fn add_shaped(&mut self, prefix: &str, leaf: &str, param: ParamRef<'a>, torch_shape: Vec<usize>) {
        self.entries.push(NamedParam { name: format!("{prefix}.{leaf}"), torch_shape, param });
    }
}

/// A tensor's values on the host (a failed read-back is a device fault, not an input problem).
pub fn to_host<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.try_into_vec_as::<f32>().expect("reading a tensor back from the device")
}
