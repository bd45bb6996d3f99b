//! Tensor helpers that every backend computes the same way.
//!
//! [`select_rows`] is `Tensor::select(0, indices)` in pieces of at most [`SELECT_CHUNK`] indices. burn-wgpu 0.22's
//! backward of `select` (a scatter-add) launches one workgroup row per index and loses every index past 65 535,
//! so gradients through a large gather — the face frames of an avatar with more than 65 535 Gaussians, the
//! depth-sorting gather of the generator's ray marcher — came out wrong on wgpu while the forward was right.
//! Selecting in pieces keeps each backward launch under the limit; on the CPU backends it only regroups the
//! gradient's sums (rounding-level differences, still deterministic).

use burn::prelude::*;

/// Most indices one `select` call receives.
pub const SELECT_CHUNK: usize = 32_768;

/// `x.select(0, indices)`, in pieces of at most [`SELECT_CHUNK`] indices.
pub fn select_rows<const D: usize>(x: Tensor<D>, indices: Tensor<1, Int>) -> Tensor<D> {
    let n = indices.dims()[0];
    if n <= SELECT_CHUNK {
        return x.select(0, indices);
    }
    let parts = (0..n)
        .step_by(SELECT_CHUNK)
        .map(|start| x.clone().select(0, indices.clone().narrow(0, start, SELECT_CHUNK.min(n - start))))
        .collect();
    Tensor::cat(parts, 0)
}
