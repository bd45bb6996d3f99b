// Pass 3, shared by the 3D and the surfel renderer: every splat writes one (tile, depth, splat) key per tile of its
// rectangle that it can reach above the alpha cut-off, rows outer and columns inner, at its prefix-sum offset.
// Slots from M to the power-of-two sort size P are filled with the largest key. The primitive's prelude
// (splat_bin.wgsl or surfel_bin.wgsl) supplies `splat_depth_bits`, `splat_opacity` and `reaches_tile`, the test
// its projection pass counted with.

@group(0) @binding(0) var<storage, read_write> projected: array<f32>;
@group(0) @binding(1) var<storage, read_write> rects: array<u32>;
@group(0) @binding(2) var<storage, read_write> offsets: array<u32>;
@group(0) @binding(3) var<storage, read_write> info: SplatInfo;
@group(0) @binding(7) var<storage, read_write> cam: CamParams;
@group(0) @binding(4) var<storage, read_write> key_tile: array<u32>;
@group(0) @binding(5) var<storage, read_write> key_depth: array<u32>;
@group(0) @binding(6) var<storage, read_write> key_id: array<u32>;

@compute @workgroup_size(256, 1, 1)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * 256u;
    let n = info.n;
    let m = info.intersections;
    let p = info.sort_size;
    if (i < n) {
        var at = offsets[i];
        let end = offsets[i + 1u];
        let depth = splat_depth_bits(i);
        let limit = max_power(splat_opacity(i));
        let gw = info.tiles_x;
        for (var ty = rects[4u * i + 2u]; ty < rects[4u * i + 3u]; ty++) {
            for (var tx = rects[4u * i + 0u]; tx < rects[4u * i + 1u]; tx++) {
                if (at >= end || !reaches_tile(i, tx, ty, limit)) { continue; }
                key_tile[at] = ty * gw + tx;
                key_depth[at] = depth;
                key_id[at] = i;
                at++;
            }
        }
        // Never write past the counted slots; should the two passes round differently, the rest are sentinels
        // (sorted past every tile, so no tile range contains them).
        for (; at < end; at++) {
            key_tile[at] = 0xffffffffu;
            key_depth[at] = 0xffffffffu;
            key_id[at] = 0xffffffffu;
        }
    }
    let pad = m + i;
    if (pad < p) {
        key_tile[pad] = 0xffffffffu;
        key_depth[pad] = 0xffffffffu;
        key_id[pad] = 0xffffffffu;
    }
}
