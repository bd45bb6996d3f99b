//! A minimal Adam optimiser over every parameter of a burn module (and free tensors such as w), for PTI steps.
//!
//! burn's `optim` feature is not enabled in this crate, so Adam is implemented here with a [`ModuleMapper`]: for each
//! parameter with a gradient, m ← β₁m + (1 − β₁)g, v ← β₂v + (1 − β₂)g², x ← x − lr·m̂/(√v̂ + ε) on the inner
//! (non-autodiff) tensors, then the parameter is lifted back with gradients required, as burn's own optimisers do.
//! Moments are keyed by the parameter's PanoHead name when [`Adam::name_parameters`] was given them (ids are new in
//! every process, names are not), so [`Adam::export`] / [`Adam::import`] carry the state through a checkpoint.

use std::collections::HashMap;

use burn::module::{Module, ModuleMapper, Param, ParamId};
use burn::prelude::*;
use burn::tensor::Gradients;

use super::adam_step::{adam_step, AdamHyper};
use super::im2col::host_ops_apply;

/// Adam state for a set of parameters (keyed by parameter id) and free tensors (keyed by a name).
#[derive(Debug)]
pub struct Adam {
    /// Decay of the first-moment estimate m.
    pub beta1: f32,
    /// Decay of the second-moment estimate v.
    pub beta2: f32,
    /// Added to √v̂ in the denominator.
    pub eps: f32,
    step: i32,
    moments: HashMap<String, (Tensor<1>, Tensor<1>)>,
    names: HashMap<ParamId, String>,
}

/// Adam's state on the host: the step count and each moment pair by key.
#[derive(Debug, Clone, PartialEq)]
pub struct AdamState {
    /// Steps taken.
    pub step: i32,
    /// Key → (m, v), flattened.
    pub moments: std::collections::BTreeMap<String, (Vec<f32>, Vec<f32>)>,
}

impl Default for Adam {
    fn default() -> Self {
        Self::new()
    }
}

impl Adam {
    /// Adam with PanoHead's PTI betas (0.9, 0.999) and ε = 1e−8.
    pub fn new() -> Self {
        Self { beta1: 0.9, beta2: 0.999, eps: 1e-8, step: 0, moments: HashMap::new(), names: HashMap::new() }
    }

    /// Adam with the given betas.
    pub fn with_betas(beta1: f32, beta2: f32) -> Self {
        Self { beta1, beta2, ..Self::new() }
    }

    /// Keys the moments of these parameters by name (see [`crate::prior::Generator::parameter_names`]).
    pub fn name_parameters(&mut self, names: impl IntoIterator<Item = (ParamId, String)>) {
        self.names.extend(names);
    }

    /// Steps taken so far.
    pub fn steps(&self) -> i32 {
        self.step
    }

    /// The state on the host (moments sorted by key).
    pub fn export(&self) -> AdamState {
        let host = |t: &Tensor<1>| t.clone().try_into_vec_as::<f32>().expect("f32 moments");
        let moments = self.moments.iter().map(|(k, (m, v))| (k.clone(), (host(m), host(v)))).collect();
        AdamState { step: self.step, moments }
    }

    /// Restores a state written by [`Adam::export`] onto `device`.
    pub fn import(&mut self, state: &AdamState, device: &Device) {
        self.step = state.step;
        self.moments = state
            .moments
            .iter()
            .map(|(k, (m, v))| {
                let t = |x: &Vec<f32>| Tensor::<1>::from_data(TensorData::new(x.clone(), [x.len()]), device).inner();
                (k.clone(), (t(m), t(v)))
            })
            .collect();
    }

    /// Counts one optimisation step (call once per step, before the updates of that step).
    pub fn begin_step(&mut self) {
        self.step += 1;
    }

    /// Updates every parameter of `module` that has a gradient in `grads`.
    pub fn step_module<M: Module>(&mut self, module: M, grads: &Gradients, lr: f32) -> M {
        let mut mapper = AdamMapper { adam: self, grads, lr };
        module.map(&mut mapper)
    }

    /// Updates a free tensor (e.g. w) registered under `name`; returns it detached with gradients required.
    pub fn step_tensor<const D: usize>(&mut self, name: &str, x: Tensor<D>, grads: &Gradients, lr: f32) -> Tensor<D> {
        match x.grad(grads) {
            Some(g) => {
                let updated = self.update(name.to_string(), x.inner(), g, lr);
                Tensor::from_inner(updated).require_grad()
            }
            None => x,
        }
    }

    fn update<const D: usize>(&mut self, key: String, x: Tensor<D>, g: Tensor<D>, lr: f32) -> Tensor<D> {
        let shape = x.dims();
        let n: usize = shape.iter().product();
        let g1: Tensor<1> = g.reshape([n]);
        let (m, v) = match self.moments.remove(&key) {
            Some((m, v)) => (m, v),
            None => (g1.zeros_like(), g1.zeros_like()),
        };
        let t = self.step.max(1);
        let bc1 = 1.0 - self.beta1.powi(t);
        let bc2 = 1.0 - self.beta2.powi(t);
        if host_ops_apply(&x.device()) {
            let h = AdamHyper {
                beta1: self.beta1,
                beta2: self.beta2,
                eps: self.eps,
                lr,
                correction1: bc1,
                correction2: bc2,
            };
            let [x, m, v] = adam_step(x.reshape([n]), g1, m, v, h);
            self.moments.insert(key, (m, v));
            return x.reshape(shape);
        }
        let m = m.mul_scalar(self.beta1) + g1.clone().mul_scalar(1.0 - self.beta1);
        let v = v.mul_scalar(self.beta2) + g1.square().mul_scalar(1.0 - self.beta2);
        let update = m.clone().div_scalar(bc1) / v.clone().div_scalar(bc2).sqrt().add_scalar(self.eps);
        self.moments.insert(key, (m, v));
        x - update.mul_scalar(lr).reshape(shape)
    }
}

struct AdamMapper<'a> {
    adam: &'a mut Adam,
    grads: &'a Gradients,
    lr: f32,
}

impl ModuleMapper for AdamMapper<'_> {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let id: ParamId = param.id;
        let Some(g) = param.val().grad(self.grads) else { return param };
        let (adam, lr) = (&mut *self.adam, self.lr);
        let key = adam.names.get(&id).cloned().unwrap_or_else(|| format!("param:{}", id.val()));
        param.map(|x| {
            let updated = adam.update(key, x.inner(), g, lr);
            Tensor::from_inner(updated).require_grad()
        })
    }
}
