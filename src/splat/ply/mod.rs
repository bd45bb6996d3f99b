//! INRIA 3DGS PLY files: reading (binary little/big endian and ascii) and writing (binary little endian).
//!
//! One `vertex` element with float properties in the order 3DGS and GaussianAvatars write them: `x y z`,
//! `nx ny nz` (zeros), `f_dc_0..2`, `f_rest_*` (channel-major: index = channel·(K−1) + k−1), `opacity` (logit),
//! `scale_0..2` (log), `rot_0..3` (w x y z, unnormalised) and, for GaussianAvatars, `binding_0` (face index). The SH
//! degree follows from the number of `f_rest_*` properties. Values are checked to be finite, and every defect of a
//! file (missing property, truncated body, bad header) is reported with the file name.
//!
//! Modules along the data flow: `header` (property names, the header parser and the scalar types), `read` (the
//! vertex body to a [`GaussianCloud`]), `write` (a cloud to a binary file) and `cloud` (the host-memory cloud and
//! its conversion to renderer tensors).

mod cloud;
mod header;
mod read;
mod write;

#[cfg(test)]
mod tests;

pub use cloud::GaussianCloud;
pub use header::property_names;
pub use read::read_ply;
pub use write::write_ply;
