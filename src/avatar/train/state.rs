//! The trainer's exact state in a checkpoint: every parameter group with its Adam moments and step count (the
//! avatar's and the loss terms'), the binding, the densification statistics, the RNG, the camera queue and the
//! curves. Restoring it into a fresh trainer of the same run continues bit for bit.

use std::collections::BTreeMap;

use rand_chacha::ChaCha8Rng;

use super::refine::Stats;
use super::report::{CurvePoint, EvalPoint};
use super::{TrainError, Trainer};
use crate::avatar::checkpoint::{Checkpoint, HostTensor};
use crate::avatar::optim::ParamGroup;
use burn::prelude::*;

/// The non-tensor state that goes into checkpoints. Floats are stored as their bit patterns, so the history
/// survives the JSON round trip exactly.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
struct TrainerState {
    step: u64,
    rng: ChaCha8Rng,
    queue: Vec<usize>,
    steps: BTreeMap<String, u64>,
    /// (step, loss bits, PSNR bits, Gaussians) per curve point.
    curve: Vec<(u64, u64, u64, usize)>,
    /// (step, PSNR bits) per validation point.
    evals: Vec<(u64, u64)>,
    ema_loss: Option<u64>,
}

impl Trainer {
    /// Everything needed to continue exactly: tensors and trainer state.
    pub fn to_checkpoint(&self) -> Checkpoint {
        let mut tensors = BTreeMap::new();
        let mut steps = BTreeMap::new();
        let term_groups: Vec<(String, &ParamGroup)> = self
            .terms
            .iter()
            .flat_map(|t| t.parameters().iter().map(move |p| (format!("terms/{}", t.name()), &p.group)))
            .collect();
        let groups = self
            .avatar
            .gaussians
            .iter()
            .map(|g| ("gaussians".to_string(), g))
            .chain(self.avatar.head_params.iter().map(|g| ("head".to_string(), g)))
            .chain(term_groups);
        for (prefix, g) in groups {
            let key = format!("{prefix}/{}", g.name);
            tensors.insert(format!("{key}/value"), HostTensor::from_float(&g.value));
            tensors.insert(format!("{key}/m"), HostTensor::from_float(&g.m));
            tensors.insert(format!("{key}/v"), HostTensor::from_float(&g.v));
            steps.insert(key, g.step);
        }
        let binding: Vec<i32> = self.avatar.binding().iter().map(|&b| b as i32).collect();
        tensors.insert("binding".into(), HostTensor::I32 { shape: vec![binding.len()], data: binding });
        tensors.insert("stats/grad_accum".into(), HostTensor::from_float(&self.stats.grad_accum));
        tensors.insert("stats/denom".into(), HostTensor::from_float(&self.stats.denom));
        tensors.insert("stats/max_radii".into(), HostTensor::from_float(&self.stats.max_radii));
        let state = TrainerState {
            step: self.step,
            rng: self.rng.clone(),
            queue: self.queue.clone(),
            steps,
            curve: self.curve.iter().map(|p| (p.step, p.loss.to_bits(), p.psnr.to_bits(), p.gaussians)).collect(),
            evals: self.evals.iter().map(|e| (e.step, e.psnr.to_bits())).collect(),
            ema_loss: self.ema_loss.map(f64::to_bits),
        };
        Checkpoint { step: self.step, tensors, state: serde_json::to_value(state).expect("state serialises") }
    }

    /// Restores a checkpoint written by [`Trainer::to_checkpoint`] for the same subject and config.
    pub fn restore(&mut self, ckpt: &Checkpoint) -> Result<(), TrainError> {
        self.restore_state(ckpt).map_err(TrainError::Checkpoint)
    }

    fn restore_state(&mut self, ckpt: &Checkpoint) -> Result<(), String> {
        let device = self.avatar.head.device().clone();
        let state: TrainerState = serde_json::from_value(ckpt.state.clone()).map_err(|e| format!("state: {e}"))?;
        let binding = match ckpt.tensors.get("binding") {
            Some(HostTensor::I32 { data, .. }) => data.clone(),
            _ => return Err("missing binding".into()),
        };
        let faces = self.avatar.head.num_faces() as i32;
        if binding.iter().any(|&b| b < 0 || b >= faces) {
            return Err("binding refers to faces the head model does not have".into());
        }
        let n = binding.len();
        let get = |name: &str, rows: usize, cols: usize| -> Result<Tensor<2>, String> {
            let t = ckpt.tensors.get(name).ok_or_else(|| format!("missing tensor {name}"))?;
            if t.shape() != [rows, cols] {
                return Err(format!("{name} has shape {:?}, expected [{rows}, {cols}]", t.shape()));
            }
            t.to_float::<2>(&device).ok_or_else(|| format!("{name} is not f32"))
        };
        let restore_group = |prefix: &str, g: &mut ParamGroup, rows: usize| -> Result<(), String> {
            let key = format!("{prefix}/{}", g.name);
            let cols = g.cols();
            g.value = get(&format!("{key}/value"), rows, cols)?;
            g.m = get(&format!("{key}/m"), rows, cols)?;
            g.v = get(&format!("{key}/v"), rows, cols)?;
            g.step = *state.steps.get(&key).ok_or_else(|| format!("missing step count of {key}"))?;
            Ok(())
        };
        for g in &mut self.avatar.gaussians {
            restore_group("gaussians", g, n)?;
        }
        let t = self.avatar.num_timesteps();
        for g in &mut self.avatar.head_params {
            restore_group("head", g, t)?;
        }
        for term in &mut self.terms {
            let prefix = format!("terms/{}", term.name());
            for p in term.parameters_mut() {
                let rows = p.group.rows();
                restore_group(&prefix, &mut p.group, rows)?;
            }
        }
        let stat = |name: &str| -> Result<Tensor<1>, String> {
            let t = ckpt.tensors.get(name).ok_or_else(|| format!("missing tensor {name}"))?;
            if t.shape() != [n] {
                return Err(format!("{name} has shape {:?}, expected [{n}]", t.shape()));
            }
            t.to_float::<1>(&device).ok_or_else(|| format!("{name} is not f32"))
        };
        self.stats = Stats {
            grad_accum: stat("stats/grad_accum")?,
            denom: stat("stats/denom")?,
            max_radii: stat("stats/max_radii")?,
        };
        if state.queue.iter().any(|&i| i >= self.views.len()) {
            return Err("camera queue refers to views the dataset does not have".into());
        }
        self.avatar.set_binding(binding.into_iter().map(|b| b as u32).collect());
        self.step = state.step;
        self.rng = state.rng;
        self.queue = state.queue;
        self.curve = state
            .curve
            .iter()
            .map(|&(step, l, p, gaussians)| CurvePoint {
                step,
                loss: f64::from_bits(l),
                psnr: f64::from_bits(p),
                gaussians,
            })
            .collect();
        self.evals = state.evals.iter().map(|&(step, p)| EvalPoint { step, psnr: f64::from_bits(p) }).collect();
        self.ema_loss = state.ema_loss.map(f64::from_bits);
        Ok(())
    }
}
