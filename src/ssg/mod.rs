//! The Subject-specific Generator: the multi-view inversion engine that turns the generator prior into a generator
//! of this subject ([`invert`]).

pub mod heldout;
pub mod invert;
