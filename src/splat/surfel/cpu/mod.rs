//! The CPU surfel renderer (burn-flex and burn-ndarray): a tiled rasteriser in plain Rust, parallel over tiles
//! with rayon, on the 3D renderer's infrastructure (tile keys, sort, tile ranges, per-splat reduction, tensor
//! helpers in [`crate::splat::cpu`]).
//!
//! Pipeline: project every surfel → one (tile, depth) key per tile its cut-off region reaches → shared sort →
//! composite each tile front to back. The backward replays every pixel back to front from its saved state and
//! reduces per-intersection gradients per surfel in intersection order, so outputs and gradients are bitwise
//! identical whatever the number of threads.
//!
//! Modules in data-flow order: `host` (buffers), `forward` (project, keys, driver), `tile` (a tile's surfels),
//! `rasterize` (compositing), `rasterize_backward` (the per-tile replay), `backward` (reduction and projection
//! backward) and `backend` (tensors of a burn CPU backend in and out).

mod backend;
mod backward;
mod forward;
mod host;
mod rasterize;
mod rasterize_backward;
mod tile;

pub use backend::{backward, forward, read_surfel_inputs};
pub use backward::surfel_backward_host;
pub use forward::{project_surfels, surfel_forward_host};
pub use host::{HostSurfelForward, HostSurfelGrads, HostSurfels};
