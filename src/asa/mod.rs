//! Adaptive Spatial Alignment: a learnable similarity between the avatar's head-model frame and the generator's,
//! trained jointly with the avatar on the pseudo views.
//!
//! The pseudo views come from the generator, whose frame the fixed head-model → generator similarity only
//! approximately matches; ASA moves the avatar's head-model vertices by `T = [R·diag(s) | t]` before rendering a
//! pseudo view (the Gaussians follow their triangles), so a misregistration is absorbed by T instead of blurring the
//! avatar. [`similarity`] is the differentiable T with Rodrigues' formula safe at θ → 0, [`term`] the pseudo-view
//! loss that owns s, r and t (Adam, lr 0.005, cosine annealing by default), and [`regulariser`] the FLAME term
//! `λ‖φ − φ_orig‖²` that keeps the fine-tuned head parameters near the tracked ones.

pub mod regulariser;
pub mod similarity;
pub mod term;

pub use regulariser::HeadRegulariser;
pub use similarity::{apply_similarity, rotation_matrix};
pub use term::AlignedPseudoViewLoss;
