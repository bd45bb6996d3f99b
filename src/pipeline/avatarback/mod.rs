//! The AvatarBack stages of `fit` after `reconstruct`: [`ssg`] inverts the generator prior on the hybrid set of real
//! views and avatar renders, [`synthesize`] makes the pseudo back views (optionally refined), [`refine`] continues
//! the avatar's training with them through the adaptive spatial alignment — from the cached views, or in the
//! [`joint`] mode with the views generated live in the same autodiff graph ([`module_params`] lets the trainer
//! train the generator's and refiner's weights). `avatarback.rounds` repeats the three as a closed loop.
//! [`config`] is the `[avatarback]` section, [`frames`] ties the generator frame to the head's pose at a timestep.

pub mod config;
pub mod frames;
pub mod joint;
pub mod module_params;
pub mod refine;
pub mod ssg;
pub mod synthesize;

pub use config::AvatarBackConfig;
