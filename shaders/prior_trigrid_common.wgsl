// Shared helpers of the tri-grid sampling kernels (prepended to each pass).

// Sizes of one call, bound as `info` (mirrored by `TrigridInfo` in src/prior/trigrid_gpu.rs): planes
// [n*3, c, d, h, w] (channel-first), coords [n, m, 3] in [-1, 1].
struct TrigridInfo {
    n: u32,
    c: u32,
    d: u32,
    h: u32,
    w: u32,
    m: u32,
    pad0: u32,
    pad1: u32,
}

fn trigrid_project(p: vec3<f32>, k: u32) -> vec3<f32> {
    // Grid order (W, H, D): plane 0 -> (x, y, z), plane 1 -> (x, z, y), plane 2 -> (y, z, x).
    if (k == 0u) { return p; }
    if (k == 1u) { return vec3<f32>(p.x, p.z, p.y); }
    return vec3<f32>(p.y, p.z, p.x);
}

// align_corners = false: i = ((g + 1) * size - 1) / 2.
fn trigrid_index(g: f32, size: u32) -> f32 {
    return ((g + 1.0) * f32(size) - 1.0) * 0.5;
}

fn thread_index(gid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return gid.x + gid.y * nwg.x * 256u;
}
