// Pass 5: for every tile t (and t = tiles, the end), the first sorted intersection whose tile is ≥ t, by binary
// search over the sorted tile keys.

@group(0) @binding(0) var<storage, read_write> key_tile: array<u32>;
@group(0) @binding(1) var<storage, read_write> info: SplatInfo;
@group(0) @binding(2) var<storage, read_write> tile_offsets: array<u32>;

@compute @workgroup_size(256, 1, 1)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let t = gid.x + gid.y * nwg.x * 256u;
    let tiles = info.tiles_x * info.tiles_y;
    if (t > tiles) { return; }
    var lo = 0u;
    var hi = info.intersections;
    while (lo < hi) {
        let mid = (lo + hi) / 2u;
        if (key_tile[mid] < t) { lo = mid + 1u; } else { hi = mid; }
    }
    tile_offsets[t] = lo;
}
