//! The head-model regulariser of AvatarBack's refinement: `‖φ − φ_orig‖²` summed over the head parameters being
//! fine-tuned (expression, poses, translation of every timestep), weighted by λ (the paper: 0.5), so the pseudo
//! views cannot drag the tracked head away from what the real views support.

use burn::prelude::*;

use crate::avatar::terms::{LossTerm, StepContext};

/// The regulariser.
pub struct HeadRegulariser {
    weight: f64,
    original: Vec<Tensor<2>>,
}

impl HeadRegulariser {
    /// λ and the original head groups φ_orig (the avatar's values when refinement starts).
    pub fn new(weight: f64, original: Vec<Tensor<2>>) -> Self {
        Self { weight, original }
    }
}

impl LossTerm for HeadRegulariser {
    fn name(&self) -> &str {
        "head_regulariser"
    }

    fn weight(&self) -> f64 {
        self.weight
    }

    fn loss(&mut self, ctx: &StepContext, _params: &[Tensor<2>]) -> Option<Tensor<1>> {
        if !ctx.head.iter().any(Tensor::is_require_grad) {
            return None; // the head is not fine-tuned: nothing to hold
        }
        let terms = ctx
            .head
            .iter()
            .zip(&self.original)
            .map(|(phi, orig)| (phi.clone() - orig.clone().autodiff()).square().sum());
        terms.reduce(|a, b| a + b)
    }
}
