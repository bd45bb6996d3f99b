//! The bound avatar: 3D Gaussians (GaussianAvatars) or 2D surfels (SurFhead, [`surfhead`], [`jacobian`],
//! [`surface`]) bound to the triangles of the head mesh, and how they are trained; [`kind`] says which one a run
//! trains and [`posed`] renders either.
//!
//! [`binding`] computes per-face frames on the posed mesh and maps local Gaussians to world space (docs/avatar.md
//! §3); [`model`] holds the bound Gaussians and the per-timestep head parameters; [`train`] is the GaussianAvatars
//! recipe (§4: losses, learning rates, schedules, densification from [`densify`], per-timestep head fine-tuning)
//! over the hand-written Adam of [`optim`]; [`terms`] lets later stages add supervision; [`checkpoint`] saves and
//! restores the exact training state; [`subject`] adapts the dataset, [`evaluate`], [`export`] and [`plot`] produce
//! metrics, files and figures. The stages that use all this live in [`crate::pipeline`].

pub mod binding;
pub mod checkpoint;
pub mod config;
pub mod densify;
pub mod evaluate;
pub mod export;
pub mod hull;
pub mod import;
pub mod jacobian;
pub mod kind;
pub mod model;
pub mod opacity_term;
pub mod optim;
pub mod plot;
pub mod posed;
pub mod schedule;
pub mod seed_points;
pub mod subject;
pub mod surface;
pub mod surfhead;
pub mod terms;
pub mod train;

pub use config::FitConfig;
pub use kind::AvatarKind;
pub use model::Avatar;
pub use posed::Posed;
pub use train::{Trainer, View};
