//! Per-splat and per-pixel maths shared by the CPU rasteriser (and mirrored line by line in `shaders/`).
//!
//! Forward: quaternion → rotation, Σ = R S Sᵀ Rᵀ, EWA projection with the Jacobian clamp, 0.3 dilation, optional
//! antialias compensation, conic, INRIA radius and tile rectangle, SH colour. Backward: the exact vector–Jacobian
//! products of all of that (docs/renderer.md §7.2), including the view-direction path of SH and the quaternion
//! normalisation. Everything is f32 and written so that a NaN fails every guard.
//!
//! One module per stage: `sh` (SH colour and its backward), `project` (projection forward), `project_backward`,
//! `raster` (per-pixel compositing). Their WGSL mirrors are `shaders/splat_common.wgsl` (SH, rotation, cut-off,
//! stop rule) and `shaders/splat_trace.wgsl` (the projection trace); keep both sides in step.

mod project;
mod project_backward;
mod raster;
mod sh;

pub(crate) use project::sigmoid;
pub use project::{project, quat_to_rotmat, Projected, SplatParams, PROJ_STRIDE};
pub use project_backward::{project_backward, quat_to_rotmat_vjp, ParamGrads, ProjectedGrad, RASTER_GRAD_STRIDE};
pub use raster::{cutoff, gaussian_power, stops, ALPHA_THRESHOLD, T_STOP};
pub use sh::{sh_basis, sh_basis_grad, SH_C0, SH_C1, SH_C2, SH_C3};
pub(crate) use sh::{sh_color_backward, sh_color_raw};
