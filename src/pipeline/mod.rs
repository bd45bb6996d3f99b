//! The `fit` pipeline: a run folder, the subject, and the named stages of the config run in order over it.
//!
//! [`stage`] is the contract (context, outcome, registry); [`training`] is the resumable loop every training stage
//! shares; [`reconstruct`] is the GaussianAvatars baseline; [`resources`] and [`artifacts`] are what stages hand to
//! each other, in memory and on disk, and [`terms`] builds the extra loss terms from both; [`run`] drives a whole
//! fit and [`outputs`] writes the final files ([`comparison`] the back-view figure of an AvatarBack run);
//! [`run_avatar`] opens a finished run for the commands after `fit`. The AvatarBack stages ([`avatarback`]:
//! generator inversion on the hybrid set, pseudo back views, refinement with the alignment) plug in here, on top of
//! the avatar module rather than inside it.

pub mod artifacts;
pub mod avatarback;
pub mod comparison;
pub mod outputs;
pub mod reconstruct;
pub mod resources;
pub mod run;
pub mod run_avatar;
pub mod stage;
pub mod terms;
pub mod training;

pub use outputs::Metrics;
pub use run::{fit, FitOptions, FitSummary};
