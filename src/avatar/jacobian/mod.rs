//! SurFhead's deformation geometry (docs/avatar.md §10 items 2-3), as batched, differentiable burn tensor ops.
//!
//! Data flow: [`transfer`] turns the canonical and the posed mesh into one deformation-transfer Jacobian per face;
//! [`polar`] splits each into rotation and stretch (built on the 3×3 algebra of [`matrix3`]); [`rotvec`] maps the
//! rotations to rotation vectors and back; [`adjacency`] finds each face's three edge neighbours on the host, once;
//! [`blend`] mixes the four faces' rotations and stretches per Gaussian with learned weights (Jacobian blend
//! skinning). Matrices are \[N,3,3\] row-major, `m[n][i][j]` = row i, column j. No host round trip happens inside
//! the differentiable functions.

pub mod adjacency;
pub mod blend;
pub mod matrix3;
pub mod polar;
pub mod rotvec;
pub mod transfer;

#[cfg(test)]
mod polar_tests;
#[cfg(test)]
mod test_support;

pub use adjacency::{edge_neighbours, skin_faces};
pub use blend::{blend_face_polar, blend_jacobians, blend_weights, face_polar, Blended, FacePolar};
pub use matrix3::{adjugate3, det3, inverse3};
pub use polar::polar_decompose;
pub use rotvec::{rotation_exp, rotation_log};
pub use transfer::{deformation_gradients, edge_frame_inverses, edge_frames};
