//! Access to the generator's tensors by their PanoHead `state_dict` names: gradients (conformance tests), values
//! (export to a weights file) and parameter ids (optimiser state keyed by name, so a checkpoint outlives a process).
//!
//! One routing function walks a name such as `backbone.synthesis.b32.conv0.affine.weight` down to the field that
//! holds it and hands that field to a [`NamedVisitor`]; each use is a small visitor, so the name → field mapping
//! exists once.

use burn::module::{Param, ParamId};
use burn::prelude::*;
use burn::tensor::Gradients;

use super::generator::Generator;
use super::layers::{EqLinear, SynthesisLayer, ToRgb};
use super::mapping::Mapping;
use super::synthesis::{SynthesisBlock, SynthesisNetwork};
use super::weights::{HostTensor, WeightMap};

/// What to do with the tensor a name resolves to.
pub trait NamedVisitor {
    /// The result of a visit.
    type Out;
    /// A learnable parameter.
    fn param<const D: usize>(&mut self, p: &Param<Tensor<D>>) -> Self::Out;
    /// A buffer (filter, noise constant, tracked average).
    fn buffer<const D: usize>(&mut self, t: &Tensor<D>) -> Self::Out;
}

fn host<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.try_into_vec_as::<f32>().expect("f32 tensor data")
}

/// Gradient of a parameter; `None` for buffers and parameters without a gradient.
struct GradOf<'a>(&'a Gradients);

impl NamedVisitor for GradOf<'_> {
    type Out = Option<Vec<f32>>;
    fn param<const D: usize>(&mut self, p: &Param<Tensor<D>>) -> Self::Out {
        p.val().grad(self.0).map(host)
    }
    fn buffer<const D: usize>(&mut self, _: &Tensor<D>) -> Self::Out {
        None
    }
}

/// The stored value of any tensor.
struct ValueOf;

impl NamedVisitor for ValueOf {
    type Out = Vec<f32>;
    fn param<const D: usize>(&mut self, p: &Param<Tensor<D>>) -> Self::Out {
        host(p.val())
    }
    fn buffer<const D: usize>(&mut self, t: &Tensor<D>) -> Self::Out {
        host(t.clone())
    }
}

/// The id of a parameter; `None` for buffers.
struct IdOf;

impl NamedVisitor for IdOf {
    type Out = Option<ParamId>;
    fn param<const D: usize>(&mut self, p: &Param<Tensor<D>>) -> Self::Out {
        Some(p.id)
    }
    fn buffer<const D: usize>(&mut self, _: &Tensor<D>) -> Self::Out {
        None
    }
}

fn linear<V: NamedVisitor>(l: &EqLinear, leaf: &[&str], v: &mut V) -> Option<V::Out> {
    match leaf {
        ["weight"] => Some(v.param(&l.weight)),
        ["bias"] => Some(v.param(&l.bias)),
        _ => None,
    }
}

fn layer<V: NamedVisitor>(l: &SynthesisLayer, leaf: &[&str], v: &mut V) -> Option<V::Out> {
    match leaf {
        ["weight"] => Some(v.param(&l.weight)),
        ["bias"] => Some(v.param(&l.bias)),
        ["noise_strength"] => Some(v.param(&l.noise_strength)),
        ["noise_const"] => Some(v.buffer(&l.noise_const)),
        ["resample_filter"] => Some(v.buffer(&l.resample_filter)),
        ["affine", rest @ ..] => linear(&l.affine, rest, v),
        _ => None,
    }
}

fn torgb<V: NamedVisitor>(t: &ToRgb, leaf: &[&str], v: &mut V) -> Option<V::Out> {
    match leaf {
        ["weight"] => Some(v.param(&t.weight)),
        ["bias"] => Some(v.param(&t.bias)),
        ["affine", rest @ ..] => linear(&t.affine, rest, v),
        _ => None,
    }
}

fn block<V: NamedVisitor>(b: &SynthesisBlock, rest: &[&str], v: &mut V) -> Option<V::Out> {
    match rest {
        ["const"] => b.constant.as_ref().map(|c| v.param(c)),
        ["resample_filter"] => Some(v.buffer(&b.resample_filter)),
        ["conv0", leaf @ ..] => b.conv0.as_ref().and_then(|l| layer(l, leaf, v)),
        ["conv1", leaf @ ..] => layer(&b.conv1, leaf, v),
        ["torgb", leaf @ ..] => torgb(&b.torgb, leaf, v),
        _ => None,
    }
}

fn mapping<V: NamedVisitor>(m: &Mapping, rest: &[&str], v: &mut V) -> Option<V::Out> {
    match rest {
        ["w_avg"] => Some(v.buffer(&m.w_avg)),
        ["embed", leaf @ ..] => m.embed.as_ref().and_then(|e| linear(e, leaf, v)),
        [fc, leaf @ ..] if fc.starts_with("fc") => {
            let i: usize = fc[2..].parse().ok()?;
            m.fcs.get(i).and_then(|l| linear(l, leaf, v))
        }
        _ => None,
    }
}

fn synthesis<V: NamedVisitor>(s: &SynthesisNetwork, res: &[usize], rest: &[&str], v: &mut V) -> Option<V::Out> {
    let [blk, tail @ ..] = rest else { return None };
    let r: usize = blk.strip_prefix('b')?.parse().ok()?;
    let i = res.iter().position(|&x| x == r)?;
    block(&s.blocks[i], tail, v)
}

impl Generator {
    /// Visits the tensor PanoHead calls `name`; `None` when the name is unknown.
    pub fn visit_named<V: NamedVisitor>(&self, name: &str, v: &mut V) -> Option<V::Out> {
        let parts: Vec<&str> = name.split('.').collect();
        match parts.as_slice() {
            ["decoder", "net", "0", leaf @ ..] => linear(&self.decoder.fc0, leaf, v),
            ["decoder", "net", "2", leaf @ ..] => linear(&self.decoder.fc1, leaf, v),
            ["torgb", leaf @ ..] => self.torgb.as_ref().and_then(|t| torgb(t, leaf, v)),
            ["backbone", "mapping", rest @ ..] => mapping(&self.mapping, rest, v),
            ["t_mapping", rest @ ..] => self.t_mapping.as_ref().and_then(|m| mapping(m, rest, v)),
            ["backbone", "synthesis", rest @ ..] => synthesis(&self.backbone, &self.arch.backbone.resolutions, rest, v),
            ["bcg_synthesis", rest @ ..] => {
                let (net, arch) = (self.background.as_ref()?, self.arch.background.as_ref()?);
                synthesis(net, &arch.resolutions, rest, v)
            }
            ["superresolution", blk, rest @ ..] => {
                let k: usize = blk.strip_prefix("block")?.parse().ok()?;
                self.superres.blocks.get(k).and_then(|b| block(b, rest, v))
            }
            _ => None,
        }
    }

    /// The gradient of the parameter PanoHead calls `name` (its `state_dict` key), flattened; `None` when the name is
    /// unknown, names a buffer, or has no gradient in `grads`.
    pub fn param_grad(&self, name: &str, grads: &Gradients) -> Option<Vec<f32>> {
        self.visit_named(name, &mut GradOf(grads)).flatten()
    }

    /// Every learnable parameter's id with its PanoHead name.
    pub fn parameter_names(&self) -> Vec<(ParamId, String)> {
        self.arch
            .keys()
            .into_iter()
            .filter_map(|(name, _)| Some((self.visit_named(&name, &mut IdOf)??, name)))
            .collect()
    }

    /// Every tensor (parameters and buffers) under PanoHead's names, with the file metadata that rebuilds this
    /// generator's settings: a weights file [`Generator::load`] reads back to the same generator.
    pub fn export_weights(&self) -> WeightMap {
        let mut out = WeightMap::default();
        for (name, shape) in self.arch.keys() {
            let data = self.visit_named(&name, &mut ValueOf).expect("every architecture key resolves");
            out.tensors.insert(name, HostTensor { shape, data });
        }
        out.metadata = self.settings.to_metadata(&self.arch);
        out
    }
}
