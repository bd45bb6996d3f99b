//! What stages hand to each other in memory: the avatar, its training history, and the typed artifacts of the
//! AvatarBack stages. Every resource a stage puts here also exists on disk under its stage folder, so a resumed
//! run rebuilds the same resources by reloading instead of recomputing.

use super::artifacts::{Alignment, InvertedGenerator, PseudoViews};
use crate::avatar::train::{CurvePoint, EvalPoint};
use crate::avatar::Avatar;

/// The training history of the last training stage, for the curve figure.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainingHistory {
    /// Training-view points.
    pub curve: Vec<CurvePoint>,
    /// Validation points.
    pub evals: Vec<EvalPoint>,
    /// Iterations of the stage.
    pub iterations: u64,
}

/// Resources built so far in a run.
#[derive(Default)]
pub struct Resources {
    /// The current avatar (each training stage replaces it with its own result).
    pub avatar: Option<Avatar>,
    /// The `reconstruct` stage's avatar (the GaussianAvatars baseline), kept for the comparison outputs.
    pub baseline: Option<Avatar>,
    /// History of the last training stage.
    pub history: Option<TrainingHistory>,
    /// The subject-specific generator.
    pub generator: Option<InvertedGenerator>,
    /// Pseudo views with their cameras and masks.
    pub pseudo_views: Option<PseudoViews>,
    /// The learnt alignment between the avatar's and the generator's frames.
    pub alignment: Option<Alignment>,
}
