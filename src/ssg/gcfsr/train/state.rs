//! A refiner run's checkpoint: the network under GCFSR's `state_dict` names, Adam's moments by the same names, and
//! the loss curve, in the checksummed checkpoint format of `fit` (so a resumed run continues bit for bit where the
//! checkpoint was taken).

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::Context;
use burn::prelude::*;

use super::step::StepLosses;
use crate::avatar::checkpoint::{Checkpoint, HostTensor};
use crate::prior::optim::{Adam, AdamState};
use crate::prior::weights::{self, WeightMap};
use crate::ssg::gcfsr::{Gcfsr, GcfsrKind};

/// What a run carries from step to step besides the network and Adam.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RunHistory {
    /// Losses of every step, in order.
    pub curve: Vec<(u64, StepLosses)>,
    /// Wall-clock seconds spent training, summed over sessions.
    pub seconds: f64,
}

const REFINER: &str = "refiner.";
const ADAM_M: &str = "adam.m.";
const ADAM_V: &str = "adam.v.";

fn f32_tensor(shape: Vec<usize>, data: Vec<f32>) -> HostTensor {
    HostTensor::F32 { shape, data }
}

/// The checkpoint after `step`.
pub fn to_checkpoint(step: u64, g: &Gcfsr, adam: &Adam, history: &RunHistory) -> Checkpoint {
    let mut tensors = BTreeMap::new();
    for (name, t) in g.state_dict().tensors {
        tensors.insert(format!("{REFINER}{name}"), f32_tensor(t.shape, t.data));
    }
    let state = adam.export();
    for (key, (m, v)) in state.moments {
        tensors.insert(format!("{ADAM_M}{key}"), f32_tensor(vec![m.len()], m));
        tensors.insert(format!("{ADAM_V}{key}"), f32_tensor(vec![v.len()], v));
    }
    let state = serde_json::json!({ "adam_step": state.step, "history": history });
    Checkpoint { step, tensors, state }
}

/// An Adam over `g`'s parameters, its moments keyed by GCFSR's names.
pub fn named_adam(g: &Gcfsr, betas: [f32; 2]) -> Adam {
    let mut adam = Adam::with_betas(betas[0], betas[1]);
    adam.name_parameters(g.parameter_names());
    adam
}

/// Rebuilds the network, Adam and the history from a checkpoint.
pub fn from_checkpoint(
    ckpt: &Checkpoint,
    betas: [f32; 2],
    device: &Device,
) -> anyhow::Result<(Gcfsr, Adam, RunHistory)> {
    let mut weights = WeightMap::default();
    let mut adam_state = AdamState { step: 0, moments: BTreeMap::new() };
    let floats = |name: &str, t: &HostTensor| match t {
        HostTensor::F32 { shape, data } => Ok((shape.clone(), data.clone())),
        HostTensor::I32 { .. } => Err(anyhow::anyhow!("checkpoint tensor {name} is not f32")),
    };
    for (name, t) in &ckpt.tensors {
        if let Some(key) = name.strip_prefix(REFINER) {
            let (shape, data) = floats(name, t)?;
            weights.tensors.insert(key.to_string(), weights::HostTensor { shape, data });
        } else if let Some(key) = name.strip_prefix(ADAM_M) {
            adam_state.moments.entry(key.to_string()).or_default().0 = floats(name, t)?.1;
        } else if let Some(key) = name.strip_prefix(ADAM_V) {
            adam_state.moments.entry(key.to_string()).or_default().1 = floats(name, t)?.1;
        }
    }
    let g = Gcfsr::from_weights(&weights, GcfsrKind::Controllable, Path::new("checkpoint"), device)?;
    adam_state.step = ckpt.state["adam_step"].as_i64().context("checkpoint without adam_step")? as i32;
    let mut adam = named_adam(&g, betas);
    adam.import(&adam_state, device);
    let history: RunHistory = serde_json::from_value(ckpt.state["history"].clone()).context("bad history")?;
    Ok((g, adam, history))
}
