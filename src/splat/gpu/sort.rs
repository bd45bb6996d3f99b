//! Pass 4 of the forward: the bitonic sort of the intersection keys (tile, depth, splat id) on the GPU.
//!
//! The keys are three u32 buffers of a power-of-two length P, compared lexicographically (the emit pass pads them
//! past the M real keys with the largest key). The host drives the network: log₂P·(log₂P + 1)/2 compare-and-swap
//! steps, one launch of `splat_sort_step.wgsl` each, with the step's (k, j) in a [`SortStep`] block. The network
//! does not depend on the data, so equal inputs always sort the same way.

use burn::prelude::Device;
use cubecl::server::Handle;

use super::prelude::one_d;
use crate::wgsl::{self, groups_1d, launch, upload, upload_uniform, wgsl_uniform, Client, WgslError, WgslPass};

const SORT_STEP: &str = include_str!("../../../shaders/splat_sort_step.wgsl");

/// The key that sorts after every real key (also the emit pass's padding).
pub const LARGEST_KEY: [u32; 3] = [u32::MAX; 3];

wgsl_uniform! {
    /// One step (k, j) of the bitonic network over `size` keys (`struct SortStep` in splat_sort_step.wgsl).
    pub struct SortStep {
        /// Size of the bitonic sequences being merged in this stage.
        pub k: u32,
        /// Distance between the compared elements in this step.
        pub j: u32,
        /// Number of keys (the network is padded to the next power of two).
        pub size: u32,
        /// Padding to a 16-byte uniform.
        pub pad: u32,
    }
}

/// The three key buffers of the intersections, sorted together.
#[derive(Debug, Clone)]
pub struct SortKeys {
    /// Tile index per key (u32, row-major over the tile grid): the primary sort key.
    pub tile: Handle,
    /// Camera-space depth per key as its f32 bit pattern (u32; orders like the float for positive depths).
    pub depth: Handle,
    /// Splat index per key (u32): the final tie-break.
    pub id: Handle,
}

/// Sorts the first `size` keys (a power of two) of `keys` in place, by (tile, depth, id).
pub fn bitonic_sort(client: &Client, keys: &SortKeys, size: usize) {
    let mut k = 2usize;
    while k <= size {
        let mut j = k / 2;
        while j > 0 {
            let step = upload_uniform(client, &SortStep { k: k as u32, j: j as u32, size: size as u32, pad: 0 });
            let pass = WgslPass::new("splat_sort_step", SORT_STEP, &[], one_d());
            launch(client, pass, groups_1d(size), vec![keys.tile.clone(), keys.depth.clone(), keys.id.clone(), step]);
            j /= 2;
        }
        k *= 2;
    }
}

/// Sorts `keys` with the GPU pass on `device` (a wgpu device) and reads them back: the pass alone on host data, for
/// tests. Any length works: the keys are padded with [`LARGEST_KEY`] up to a power of two.
pub fn sort_keys_on(device: &Device, keys: &[[u32; 3]]) -> Result<Vec<[u32; 3]>, WgslError> {
    let client = wgsl::client_of(device)?;
    let size = keys.len().next_power_of_two().max(1);
    let lane = |i: usize| -> Vec<u32> { (0..size).map(|r| keys.get(r).unwrap_or(&LARGEST_KEY)[i]).collect() };
    let sort_keys =
        SortKeys { tile: upload(&client, &lane(0)), depth: upload(&client, &lane(1)), id: upload(&client, &lane(2)) };
    bitonic_sort(&client, &sort_keys, size);
    let tile = wgsl::read_u32s(&client, sort_keys.tile, keys.len())?;
    let depth = wgsl::read_u32s(&client, sort_keys.depth, keys.len())?;
    let id = wgsl::read_u32s(&client, sort_keys.id, keys.len())?;
    Ok((0..keys.len()).map(|r| [tile[r], depth[r], id[r]]).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sort_step_mirrors_the_wgsl_struct() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/shaders/splat_sort_step.wgsl");
        crate::wgsl::layout::assert_mirrors_wgsl::<SortStep>(path);
    }
}
