//! The GaussianAvatars training loop (docs/avatar.md §4), one iteration at a time, with exact checkpoint state.
//!
//! An iteration, in GA's order: set the position learning rate and the active SH degree; pop a random training
//! view; pose the avatar at the view's timestep (head model → face frames → world Gaussians, all autodiff leaves);
//! render; loss = (1 − λ)·L1 + λ·D-SSIM + position and scale regularisers + extra terms; backward; accumulate the
//! densification statistics; densify and prune or reset opacity when due; Adam step on every group that still has
//! its gradient (GA replaces the Gaussian tensors when it densifies, so they skip that step; the last iteration takes
//! no step). All randomness comes from one seeded ChaCha8 stream that is saved in checkpoints, so a resumed run
//! replays the uninterrupted one bit for bit on a deterministic backend.
//!
//! The loop is split along its data flow: \[`step`\] is one iteration (losses, backward, Adam), \[`refine`\] is
//! adaptive density control and the opacity reset, \[`state`\] is the checkpoint round trip and [`report`] holds
//! what an iteration reports and the curve points.

mod refine;
pub mod report;
mod state;
mod step;

use burn::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::config::{RenderSection, TrainConfig};
use super::model::Avatar;
use super::schedule::sh_degree_at;
use super::terms::LossTerm;
use crate::splat::{Camera, RenderOptions};
use refine::Stats;

pub use report::{image_psnr, CurvePoint, EvalPoint, StepReport};

/// The recipe a trainer follows: the training section and the renderer settings of a config. A stage passes its
/// own (a refinement stage can train with another recipe than the reconstruction).
#[derive(Debug, Clone, Copy)]
pub struct Recipe<'a> {
    /// Iterations, learning rates, losses, densification.
    pub train: &'a TrainConfig,
    /// Near and far planes.
    pub render: &'a RenderSection,
}

/// Why a trainer cannot be built or restored.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrainError {
    /// The training split is empty.
    #[error("no training views")]
    NoViews,
    /// The cameras do not span a scene (GA's extent E must be positive).
    #[error("scene extent {0}: training needs cameras at two or more positions")]
    DegenerateExtent(f32),
    /// A view refers to a timestep the avatar does not have.
    #[error("view {view} has timestep {timestep} but only {timesteps} exist")]
    UnknownTimestep {
        /// The view's name.
        view: String,
        /// Its timestep.
        timestep: usize,
        /// The avatar's timesteps.
        timesteps: usize,
    },
    /// A checkpoint does not fit this trainer.
    #[error("{0}")]
    Checkpoint(String),
}

/// One training or evaluation image with its camera and timestep.
#[derive(Debug, Clone)]
pub struct View {
    /// Camera (OpenCV axes, pixel intrinsics).
    pub camera: Camera,
    /// Timestep index into the avatar's head parameters.
    pub timestep: usize,
    /// Ground truth \[H,W,3\] in \[0,1\], composited over the run's background, on the training device.
    pub image: Tensor<3>,
    /// Name for logs (the image path).
    pub name: String,
}

/// The trainer: an avatar, its training views, the optimiser state and the RNG.
pub struct Trainer {
    /// The avatar being trained.
    pub avatar: Avatar,
    cfg: TrainConfig,
    options: RenderOptions,
    views: Vec<View>,
    extent: f32,
    background: Tensor<1>,
    stats: Stats,
    rng: ChaCha8Rng,
    queue: Vec<usize>,
    step: u64,
    curve: Vec<CurvePoint>,
    evals: Vec<EvalPoint>,
    ema_loss: Option<f64>,
    terms: Vec<Box<dyn LossTerm>>,
}

/// The background colour of a run.
pub fn background_color(white: bool) -> [f32; 3] {
    if white {
        [1.0; 3]
    } else {
        [0.0; 3]
    }
}

impl Trainer {
    /// A trainer at iteration 0. `extent` is GA's scene extent E of the training cameras (the dataset's
    /// `cameras_extent`); `rng` must be the stream that initialised `avatar` (it continues from there).
    pub fn new(
        avatar: Avatar,
        recipe: Recipe,
        views: Vec<View>,
        extent: f32,
        terms: Vec<Box<dyn LossTerm>>,
        rng: ChaCha8Rng,
    ) -> Result<Self, TrainError> {
        if views.is_empty() {
            return Err(TrainError::NoViews);
        }
        if !(extent.is_finite() && extent > 1e-6) {
            return Err(TrainError::DegenerateExtent(extent));
        }
        if let Some(v) = views.iter().find(|v| v.timestep >= avatar.num_timesteps()) {
            return Err(TrainError::UnknownTimestep {
                view: v.name.clone(),
                timestep: v.timestep,
                timesteps: avatar.num_timesteps(),
            });
        }
        let device = avatar.head.device().clone();
        let bg = background_color(recipe.train.white_background);
        let render = recipe.render;
        let options = RenderOptions { near: render.near, far: render.far, sh_degree: 0, ..RenderOptions::default() };
        let n = avatar.len();
        Ok(Self {
            cfg: recipe.train.clone(),
            options,
            background: Tensor::from_floats(bg, &device),
            stats: Stats::zeros(n, &device),
            views,
            extent,
            avatar,
            rng,
            queue: Vec::new(),
            step: 0,
            curve: Vec::new(),
            evals: Vec::new(),
            ema_loss: None,
            terms,
        })
    }

    /// Iterations completed.
    pub fn step_count(&self) -> u64 {
        self.step
    }

    /// The configured number of iterations.
    pub fn iterations(&self) -> u64 {
        self.cfg.iterations
    }

    /// The loss terms (with their trainable parameters).
    pub fn terms(&self) -> &[Box<dyn LossTerm>] {
        &self.terms
    }

    /// Whether all configured iterations are done.
    pub fn finished(&self) -> bool {
        self.step >= self.cfg.iterations
    }

    /// The scene extent E.
    pub fn extent(&self) -> f32 {
        self.extent
    }

    /// The training curve so far.
    pub fn curve(&self) -> &[CurvePoint] {
        &self.curve
    }

    /// Validation points so far.
    pub fn evals(&self) -> &[EvalPoint] {
        &self.evals
    }

    /// Records a validation PSNR for the curve (kept in checkpoints).
    pub fn record_eval(&mut self, psnr: f64) {
        self.evals.push(EvalPoint { step: self.step, psnr });
    }

    /// Renderer options with the SH degree active at the current iteration.
    pub fn render_options(&self) -> RenderOptions {
        RenderOptions {
            sh_degree: sh_degree_at(self.step.max(1), self.cfg.sh_increase_interval, self.cfg.sh_degree),
            ..self.options
        }
    }

    /// The background colour tensor.
    pub fn background(&self) -> Tensor<1> {
        self.background.clone()
    }

    /// GA's camera order: pop a random entry of a queue refilled with every view when empty.
    fn next_view(&mut self) -> usize {
        if self.queue.is_empty() {
            self.queue = (0..self.views.len()).collect();
        }
        let i = self.rng.random_range(0..self.queue.len());
        self.queue.remove(i)
    }

    /// The smoothed loss shown by the progress bar.
    pub fn ema_loss(&self) -> Option<f64> {
        self.ema_loss
    }

    /// A fresh seeded stream for `seed` (the one that initialises the avatar, then drives training).
    pub fn seeded_rng(seed: u64) -> ChaCha8Rng {
        ChaCha8Rng::seed_from_u64(seed)
    }

    /// Renders the current avatar (no autodiff) for `view`.
    pub fn render_view(&self, view: &View) -> Tensor<3> {
        let posed = self.avatar.pose_current(view.timestep);
        posed.render(&view.camera, self.background.clone(), &self.render_options(), None).rgb
    }
}
