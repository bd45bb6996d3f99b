//! PanoHead's GAN losses for the dual discriminator (`training/loss.py` `StyleGAN2Loss`): the non-saturating
//! logistic loss of the generator and discriminator phases, the R1 gradient penalty with lazy regularisation, the
//! blur that fades out of D's image input, and the schedules of training.
//!
//! [`config`] holds the loss settings and the lazy-regularisation rule, [`schedule`] the blur / conditioning-swap /
//! density-noise / resolution schedules, [`blur`] the blur filter, [`r1`] the penalty (exact second-order
//! gradients on burn's first-order autodiff, through the discriminator's hand-written input gradient) and
//! [`phases`] the Gmain, Dmain and Dreg phases.

pub mod blur;
pub mod config;
pub mod phases;
pub mod r1;
pub mod schedule;

pub use config::{GanLossConfig, LazyRegularisation};
pub use phases::{d_main, d_reg, g_main, real_images, run_d, DMain, DReg, GMain};
pub use r1::{r1_penalty, R1};
pub use schedule::Schedule;
