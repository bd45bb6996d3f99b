//! Multi-view PTI inversion, the engine of the Subject-specific Generator: a set of views (image, optional mask,
//! camera label in the generator frame) → a latent and a generator tuned to them.
//!
//! [`config`] holds the counts, rates and weights (PanoHead's projector by default), [`views`] brings any view into
//! the generator's framing, [`loss`] is the image loss, [`engine`] runs the two stages, [`outputs`] writes the
//! results (latent, tuned generator, novel-view sheet, per-view losses).

pub mod config;
pub mod engine;
pub mod loss;
pub mod outputs;
pub mod views;

pub use config::{InvertConfig, LatentSpace};
pub use engine::{invert, Inversion, InversionStep};
pub use views::InversionView;
