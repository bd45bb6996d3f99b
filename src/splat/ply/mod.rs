//! Splat PLY files: INRIA 3DGS Gaussians and 2DGS surfels. Reading (binary little/big endian and ascii) and
//! writing (binary little endian).
//!
//! One `vertex` element with float properties in the order 3DGS, 2DGS and GaussianAvatars write them: `x y z`,
//! `nx ny nz` (zeros), `f_dc_0..2`, `f_rest_*` (channel-major: index = channel·(K−1) + k−1), `opacity` (logit),
//! `scale_0..2` (log; 2DGS surfels have only `scale_0 scale_1`), `rot_0..3` (w x y z, unnormalised) and, for
//! GaussianAvatars, `binding_0` (face index). The SH degree follows from the number of `f_rest_*` properties, the
//! kind of splat from the number of `scale_*` properties ([`ply_scale_count`]). Values are checked to be finite,
//! and every defect of a file (missing property, truncated body, bad header) is reported with the file name.
//!
//! Modules along the data flow: `header` (property names, the header parser and the scalar types), `body` (the
//! vertex element's values), `read` (those values to the columns of a [`GaussianCloud`] or a surfel cloud),
//! `columns` (the arrays shared by both kinds of cloud), `write` (a cloud to a binary file) and `cloud` (the
//! host-memory cloud and its conversion to renderer tensors). The surfel side is `crate::splat::surfel::ply`.

mod body;
mod cloud;
mod columns;
mod header;
mod read;
mod write;

#[cfg(test)]
mod tests;

pub use cloud::GaussianCloud;
pub(crate) use columns::{SplatArrays, SplatColumns};
pub use header::property_names;
pub(crate) use read::read_splats;
pub use read::{ply_scale_count, read_ply};
pub use write::write_ply;
pub(crate) use write::write_splats;
