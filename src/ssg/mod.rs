//! The Subject-specific Generator: the generator prior turned into a generator of this subject, and the refiner
//! that sharpens its views.
//!
//! [`invert`] is the multi-view PTI engine (latent, then weights) on any set of views with cameras; [`heldout`]
//! measures a prior by inverting held-out population subjects from their frontal rig, [`fitted_views`] renders
//! `fit`'s avatars of the same subjects from the same cameras; [`gcfsr`] is a port of
//! GCFSR, the generative face super-resolution network used as the refiner of the pseudo back views; [`frame_fit`]
//! places a head model on a generator's mean head when their frame is not known.

pub mod fitted_views;
pub mod frame_fit;
pub mod gcfsr;
pub mod heldout;
pub mod invert;
