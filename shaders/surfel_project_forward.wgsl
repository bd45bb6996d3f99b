// Surfel pass 1: project every surfel (one thread each): culling, the homography H, the camera-facing normal, the
// AABB centre and radius, the cut-off box, SH colour, the tile rectangle and the number of tiles it reaches
// (the test surfel_bin.wgsl applies when emitting).

@group(0) @binding(0) var<storage, read_write> means: array<f32>;
@group(0) @binding(1) var<storage, read_write> quats: array<f32>;
@group(0) @binding(2) var<storage, read_write> log_scales: array<f32>;
@group(0) @binding(3) var<storage, read_write> opacities: array<f32>;
@group(0) @binding(4) var<storage, read_write> sh: array<f32>;
@group(0) @binding(5) var<storage, read_write> jacobians: array<f32>;
@group(0) @binding(6) var<storage, read_write> cam: CamParams;
@group(0) @binding(7) var<storage, read_write> info: SplatInfo;
@group(0) @binding(8) var<storage, read_write> surfel: SurfelInfo;
@group(0) @binding(9) var<storage, read_write> projected: array<f32>;
@group(0) @binding(10) var<storage, read_write> radii: array<f32>;
@group(0) @binding(11) var<storage, read_write> rects: array<u32>;
@group(0) @binding(12) var<storage, read_write> counts: array<u32>;

fn cull(i: u32) {
    for (var c = 0u; c < SURFEL_STRIDE; c++) { projected[i * SURFEL_STRIDE + c] = 0.0; }
    radii[i] = 0.0;
    for (var c = 0u; c < 4u; c++) { rects[4u * i + c] = 0u; }
    counts[i] = 0u;
}

@compute @workgroup_size(256, 1, 1)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * 256u;
    if (i >= info.n) { return; }
    let tr = trace_surfel(i);
    if (!tr.ok) { cull(i); return; }
    let xy = tr.xy;
    if (!(is_finite_f(xy.x) && is_finite_f(xy.y))) { cull(i); return; }
    let e = max(tr.extent.x, tr.extent.y);
    var radius = 3.0 * ceil(e);
    if (surfel.radius_rule != 0u) { radius = ceil(3.33 * e); }
    if (!(radius > 0.0)) { cull(i); return; }
    let gw = f32(info.tiles_x); let gh = f32(info.tiles_y);
    let tile = f32(TILE);
    let x0 = u32(clamp(floor((xy.x - radius) / tile), 0.0, gw));
    let x1 = u32(clamp(ceil((xy.x + radius) / tile), 0.0, gw));
    let y0 = u32(clamp(floor((xy.y - radius) / tile), 0.0, gh));
    let y1 = u32(clamp(ceil((xy.y + radius) / tile), 0.0, gh));
    if (x1 <= x0 || y1 <= y0) { cull(i); return; }
    let color = max(tr.color_raw, vec3<f32>(0.0));
    let normal = tr.cross_c * (tr.flip / tr.cross_len);
    let limit = max_power(tr.opacity);
    let bbox = cutoff_bbox(tr.hu, tr.hv, tr.hw, 2.0 * limit);
    let base = i * SURFEL_STRIDE;
    for (var c = 0u; c < 3u; c++) {
        projected[base + c] = tr.hu[c];
        projected[base + 3u + c] = tr.hv[c];
        projected[base + 6u + c] = tr.hw[c];
        projected[base + 12u + c] = color[c];
        projected[base + 15u + c] = normal[c];
    }
    projected[base + 9u] = xy.x;
    projected[base + 10u] = xy.y;
    projected[base + 11u] = tr.opacity;
    for (var c = 0u; c < 4u; c++) { projected[base + 18u + c] = bbox[c]; }
    projected[base + 22u] = radius;
    projected[base + 23u] = 0.0;
    radii[i] = radius;
    rects[4u * i + 0u] = x0;
    rects[4u * i + 1u] = x1;
    rects[4u * i + 2u] = y0;
    rects[4u * i + 3u] = y1;
    var count = 0u;
    for (var ty = y0; ty < y1; ty++) {
        for (var tx = x0; tx < x1; tx++) {
            if (surfel_reaches_tile(xy, bbox, limit, tx, ty)) { count++; }
        }
    }
    counts[i] = count;
}
