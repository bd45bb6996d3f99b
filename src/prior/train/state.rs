//! A prior training run's checkpoint: the generator's weights under PanoHead's names, Adam's moments by the same
//! names, the codes with their per-row moments, and the loss curve, in the checksummed checkpoint format of `fit`
//! (so a resumed run continues bit for bit where the checkpoint was taken).

use std::collections::BTreeMap;

use anyhow::Context;
use burn::prelude::*;

use super::codes::CodeBook;
use super::step::{Optimisers, StepLosses};
use crate::avatar::checkpoint::{Checkpoint, HostTensor};
use crate::prior::generator::Generator;
use crate::prior::optim::{Adam, AdamState};
use crate::prior::weights::{self, WeightMap};
use crate::prior::RenderSettings;

/// What a run carries from step to step besides the generator and the optimisers.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RunHistory {
    /// Losses of every step, in order.
    pub curve: Vec<(u64, StepLosses)>,
    /// Wall-clock seconds spent training, summed over sessions.
    pub seconds: f64,
}

const GENERATOR: &str = "generator.";
const ADAM_M: &str = "adam.m.";
const ADAM_V: &str = "adam.v.";

fn f32_tensor(shape: Vec<usize>, data: Vec<f32>) -> HostTensor {
    HostTensor::F32 { shape, data }
}

/// The checkpoint after `step`.
pub fn to_checkpoint(step: u64, g: &Generator, opt: &Optimisers, history: &RunHistory) -> Checkpoint {
    let mut tensors = BTreeMap::new();
    for (name, t) in g.export_weights().tensors {
        tensors.insert(format!("{GENERATOR}{name}"), f32_tensor(t.shape, t.data));
    }
    let adam = opt.generator.export();
    for (key, (m, v)) in adam.moments {
        tensors.insert(format!("{ADAM_M}{key}"), f32_tensor(vec![m.len()], m));
        tensors.insert(format!("{ADAM_V}{key}"), f32_tensor(vec![v.len()], v));
    }
    let c = &opt.codes;
    let rows = c.len();
    tensors.insert("codes.values".into(), f32_tensor(vec![rows, c.dim], c.values.clone()));
    tensors.insert("codes.m".into(), f32_tensor(vec![rows, c.dim], c.m.clone()));
    tensors.insert("codes.v".into(), f32_tensor(vec![rows, c.dim], c.v.clone()));
    let steps = c.steps.iter().map(|&s| s as i32).collect();
    tensors.insert("codes.steps".into(), HostTensor::I32 { shape: vec![rows], data: steps });
    let state = serde_json::json!({ "adam_step": adam.step, "history": history });
    Checkpoint { step, tensors, state }
}

/// Rebuilds the generator (with `settings`), the optimisers and the history from a checkpoint.
pub fn from_checkpoint(
    ckpt: &Checkpoint,
    settings: RenderSettings,
    betas: [f32; 2],
    device: &Device,
) -> anyhow::Result<(Generator, Optimisers, RunHistory)> {
    let mut weights = WeightMap::default();
    let mut adam_state = AdamState { step: 0, moments: BTreeMap::new() };
    let floats = |t: &HostTensor| match t {
        HostTensor::F32 { shape, data } => Ok((shape.clone(), data.clone())),
        HostTensor::I32 { .. } => Err(anyhow::anyhow!("expected f32")),
    };
    for (name, t) in &ckpt.tensors {
        if let Some(key) = name.strip_prefix(GENERATOR) {
            let (shape, data) = floats(t)?;
            weights.tensors.insert(key.to_string(), weights::HostTensor { shape, data });
        } else if let Some(key) = name.strip_prefix(ADAM_M) {
            adam_state.moments.entry(key.to_string()).or_default().0 = floats(t)?.1;
        } else if let Some(key) = name.strip_prefix(ADAM_V) {
            adam_state.moments.entry(key.to_string()).or_default().1 = floats(t)?.1;
        }
    }
    let path = std::path::Path::new("checkpoint");
    let arch = weights::Architecture::from_shapes(&weights, path)?;
    let g = Generator::build(&weights, arch, settings, device)?;
    adam_state.step = ckpt.state["adam_step"].as_i64().context("checkpoint without adam_step")? as i32;
    let mut generator = Adam::with_betas(betas[0], betas[1]);
    generator.name_parameters(g.parameter_names());
    generator.import(&adam_state, device);
    let get = |name: &str| ckpt.tensors.get(name).with_context(|| format!("checkpoint without {name}"));
    let (shape, values) = floats(get("codes.values")?)?;
    let steps = match get("codes.steps")? {
        HostTensor::I32 { data, .. } => data.iter().map(|&s| s as u32).collect(),
        HostTensor::F32 { .. } => anyhow::bail!("codes.steps is not i32"),
    };
    let codes = CodeBook { dim: shape[1], values, m: floats(get("codes.m")?)?.1, v: floats(get("codes.v")?)?.1, steps };
    let history: RunHistory = serde_json::from_value(ckpt.state["history"].clone()).context("bad history")?;
    Ok((g, Optimisers { generator, codes }, history))
}
