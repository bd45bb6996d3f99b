//! Per-surfel and per-pixel maths of the surfel renderer, shared by the CPU rasteriser and mirrored line by line in
//! `shaders/surfel_*.wgsl`: the projection (`project`: homography, normal, AABB, radius, cut-off box), its backward
//! (`project_backward`), and the ray–surfel intersection at a pixel with its backward (`intersect`). SH, the
//! rotation, the alpha cut-off and the stop rule are the 3D renderer's ([`crate::splat::math`]).

mod intersect;
mod project;
mod project_backward;

pub use intersect::{surfel_hit, surfel_hit_backward, Hit, LocalSurfel};
pub use project::{cutoff_bbox, project_surfel, reaches_tile, ProjectedSurfel, SurfelParams, SURFEL_STRIDE, UNBOUNDED};
pub use project_backward::{project_surfel_backward, SurfelParamGrads, SurfelProjectedGrad, SURFEL_GRAD_STRIDE};
