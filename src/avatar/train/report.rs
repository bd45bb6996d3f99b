//! What training reports: one iteration's numbers and the points of the training and validation curves.

use burn::prelude::*;

use crate::metrics::{psnr, PsnrMode};

/// A point of the training curve.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CurvePoint {
    /// Iteration.
    pub step: u64,
    /// Total loss of the iteration.
    pub loss: f64,
    /// PSNR of the iteration's render against its target.
    pub psnr: f64,
    /// Number of Gaussians.
    pub gaussians: usize,
}

/// A validation point of the curve.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EvalPoint {
    /// Iteration.
    pub step: u64,
    /// Mean PSNR over the validation views.
    pub psnr: f64,
}

/// What one iteration reports.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepReport {
    /// Iteration just completed.
    pub step: u64,
    /// Total loss, when measured this iteration (every `log_interval`).
    pub loss: Option<f64>,
    /// Training-view PSNR, when measured.
    pub psnr: Option<f64>,
    /// Densification counts when it ran: (cloned, split, pruned).
    pub densified: Option<(usize, usize, usize)>,
}

/// PSNR (mean of channels) of a render against its target.
pub fn image_psnr(render: Tensor<3>, target: Tensor<3>) -> f64 {
    let a = render.try_into_vec_as::<f32>().expect("f32");
    let b = target.try_into_vec_as::<f32>().expect("f32");
    psnr(&a, &b, 3, PsnrMode::MeanOfChannels)
}
