//! The CPU renderer (burn-flex and burn-ndarray): a tiled rasteriser in plain Rust, parallel over tiles with rayon.
//!
//! Pipeline: project every splat ([`math::project`]) → emit one (tile, depth) key per tile a splat touches →
//! sort → per-tile ranges → composite each tile front to back. Memory is proportional to the number of tile
//! intersections, never N × pixels. The backward replays every pixel back to front from its saved final
//! transmittance and last contributor, accumulates per-intersection gradients tile by tile, then reduces them per
//! splat in intersection order — a fixed order, so outputs and gradients are bitwise identical whatever the
//! number of threads.
//!
//! One module per stage, in data-flow order: `host` (the host-memory buffers), `forward` (project and the forward
//! driver), `intersections` (tile binning and sort), `tile` (a tile's splats and their alpha at a pixel),
//! `rasterize` (front-to-back compositing), `rasterize_backward` (the per-tile replay), `backward` (reduction and
//! projection backward) and `backend` (tensors of a burn CPU backend in and out).
//!
//! [`math::project`]: super::math::project

pub(crate) mod backend;
pub(crate) mod backward;
mod forward;
mod host;
pub(crate) mod intersections;
mod rasterize;
mod rasterize_backward;
pub(crate) mod tile;

pub use backend::{backward, forward, read_inputs};
pub use backward::backward_host;
pub use forward::{forward_host, project_all};
pub use host::{HostForward, HostGrads, HostSplats};
pub use intersections::sort_intersections;
pub use rasterize::rasterize_forward;

/// Prints the time since `start` under `label` when `AVATARBACK_PROFILE` is set, and restarts the clock.
pub(crate) fn stage(label: &str, start: &mut std::time::Instant) {
    if std::env::var_os("AVATARBACK_PROFILE").is_some() {
        eprintln!("splat cpu {label}: {:.1} ms", start.elapsed().as_secs_f64() * 1e3);
    }
    *start = std::time::Instant::now();
}
