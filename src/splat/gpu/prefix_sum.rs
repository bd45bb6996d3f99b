//! Pass 2 of the forward: the exclusive prefix sum of the per-splat tile counts on the GPU, which gives each splat
//! the offset of its first intersection key and, as the total, the number of intersections M — the one value the
//! host reads back during a forward.
//!
//! One workgroup of 256 threads: each scans a contiguous chunk, the chunk totals are scanned in workgroup memory,
//! then each chunk is written with its offset (`splat_prefix_sum.wgsl`). It reads N from the `SplatInfo` block.

use burn::prelude::Device;
use bytemuck::Zeroable;
use cubecl::server::Handle;
use cubecl::CubeCount;

use super::prelude::{one_d, PARAMS};
use super::uniforms::SplatInfo;
use crate::wgsl::{self, launch, scratch, upload, upload_uniform, Client, WgslError, WgslPass};

const PREFIX_SUM: &str = include_str!("../../../shaders/splat_prefix_sum.wgsl");

/// Scans the `n` counts of `counts` (`info` holds the same N): returns the offsets (N + 1 entries, the last one the
/// total) and a one-element buffer holding the total.
pub fn exclusive_scan(client: &Client, counts: Handle, n: usize, info: Handle) -> (Handle, Handle) {
    let offsets = scratch(client, n + 1);
    let total = scratch(client, 1);
    let prefix = WgslPass::new("splat_prefix_sum", PREFIX_SUM, &[PARAMS], one_d());
    launch(client, prefix, CubeCount::Static(1, 1, 1), vec![counts, offsets.clone(), info, total.clone()]);
    (offsets, total)
}

/// The number of intersections, read back from the prefix sum's total.
pub fn read_total(client: &Client, total: Handle) -> usize {
    let bytes = client.read_one(total).expect("read the intersection count");
    u32::from_le_bytes([bytes[0], bytes[1], bytes[2], bytes[3]]) as usize
}

/// The exclusive prefix sum of `counts` computed by the GPU pass on `device` (a wgpu device), with the total: the
/// pass alone on host data, for tests. The sum must fit in a u32.
pub fn prefix_sum_on(device: &Device, counts: &[u32]) -> Result<(Vec<u32>, u32), WgslError> {
    let client = wgsl::client_of(device)?;
    let n = counts.len();
    let info = upload_uniform(&client, &SplatInfo { n: n as u32, ..SplatInfo::zeroed() });
    let (offsets, total) = exclusive_scan(&client, upload(&client, counts), n, info);
    let offsets = wgsl::read_u32s(&client, offsets, n + 1)?;
    let total = wgsl::read_u32s(&client, total, 1)?[0];
    Ok((offsets, total))
}
