//! Subject-specific generator: inversion engine and the GCFSR refiner.
//!
//! [`gcfsr`] is a port of GCFSR, the generative face super-resolution network that sharpens the generator's
//! renderings of the subject.

pub mod gcfsr;
