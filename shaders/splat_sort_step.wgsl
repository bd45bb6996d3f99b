// Pass 4: one compare-and-swap step (k, j) of a bitonic sort over P = 2^p keys (tile, depth, splat id), compared
// lexicographically. Keys are unique, so the order is fully determined.

// One step of the network (mirrored by `SortStep` in src/splat/gpu/sort.rs).
struct SortStep {
    k: u32,
    j: u32,
    size: u32,   // P
    pad: u32,
}

@group(0) @binding(0) var<storage, read_write> key_tile: array<u32>;
@group(0) @binding(1) var<storage, read_write> key_depth: array<u32>;
@group(0) @binding(2) var<storage, read_write> key_id: array<u32>;
@group(0) @binding(3) var<storage, read_write> step: SortStep;

fn less(a: u32, b: u32) -> bool {
    if (key_tile[a] != key_tile[b]) { return key_tile[a] < key_tile[b]; }
    if (key_depth[a] != key_depth[b]) { return key_depth[a] < key_depth[b]; }
    return key_id[a] < key_id[b];
}

@compute @workgroup_size(256, 1, 1)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * 256u;
    let k = step.k;
    let j = step.j;
    let p = step.size;
    if (i >= p) { return; }
    let l = i ^ j;
    if (l <= i) { return; }
    let ascending = (i & k) == 0u;
    let swap = select(less(i, l), less(l, i), ascending);
    if (swap) {
        let t = key_tile[i]; key_tile[i] = key_tile[l]; key_tile[l] = t;
        let d = key_depth[i]; key_depth[i] = key_depth[l]; key_depth[l] = d;
        let s = key_id[i]; key_id[i] = key_id[l]; key_id[l] = s;
    }
}
