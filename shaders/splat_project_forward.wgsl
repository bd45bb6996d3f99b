// Pass 1: project every splat (one thread each): culling, EWA covariance, conic, SH colour, radius, tile
// rectangle and the number of tiles it touches.

@group(0) @binding(0) var<storage, read_write> means: array<f32>;
@group(0) @binding(1) var<storage, read_write> quats: array<f32>;
@group(0) @binding(2) var<storage, read_write> log_scales: array<f32>;
@group(0) @binding(3) var<storage, read_write> opacities: array<f32>;
@group(0) @binding(4) var<storage, read_write> sh: array<f32>;
@group(0) @binding(5) var<storage, read_write> cam: CamParams;
@group(0) @binding(6) var<storage, read_write> info: SplatInfo;
@group(0) @binding(7) var<storage, read_write> projected: array<f32>;
@group(0) @binding(8) var<storage, read_write> radii: array<f32>;
@group(0) @binding(9) var<storage, read_write> rects: array<u32>;
@group(0) @binding(10) var<storage, read_write> counts: array<u32>;

fn cull(i: u32) {
    for (var c = 0u; c < PROJ_STRIDE; c++) { projected[i * PROJ_STRIDE + c] = 0.0; }
    radii[i] = 0.0;
    for (var c = 0u; c < 4u; c++) { rects[4u * i + c] = 0u; }
    counts[i] = 0u;
}

@compute @workgroup_size(256, 1, 1)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * 256u;
    if (i >= info.n) { return; }
    let tr = trace_projection(i);
    if (!tr.ok) { cull(i); return; }
    let fx = cam.fx; let fy = cam.fy;
    let xy = vec2<f32>(fx * tr.t.x / tr.t.z + cam.cx, fy * tr.t.y / tr.t.z + cam.cy);
    if (!(is_finite_f(xy.x) && is_finite_f(xy.y))) { cull(i); return; }
    let a = tr.cov2.x; let b = tr.cov2.y; let c = tr.cov2.z;
    var rx = 0.0; var ry = 0.0; var radius = 0.0;
    if (info.radius_rule == 0u) {
        let mid = 0.5 * (a + c);
        let lambda = mid + sqrt(max(mid * mid - tr.det, 0.1));
        radius = ceil(3.0 * sqrt(lambda));
        rx = radius; ry = radius;
    } else {
        if (!(tr.opacity >= ALPHA_THRESHOLD)) { cull(i); return; }
        let k = min(sqrt(2.0 * log(tr.opacity / ALPHA_THRESHOLD)), 3.33);
        rx = ceil(k * sqrt(a));
        ry = ceil(k * sqrt(c));
        radius = max(rx, ry);
    }
    if (!(radius > 0.0)) { cull(i); return; }
    let gw = f32(info.tiles_x); let gh = f32(info.tiles_y);
    let tile = f32(TILE);
    let x0 = u32(clamp(floor((xy.x - rx) / tile), 0.0, gw));
    let x1 = u32(clamp(ceil((xy.x + rx) / tile), 0.0, gw));
    let y0 = u32(clamp(floor((xy.y - ry) / tile), 0.0, gh));
    let y1 = u32(clamp(ceil((xy.y + ry) / tile), 0.0, gh));
    if (x1 <= x0 || y1 <= y0) { cull(i); return; }
    let color = max(tr.color_raw, vec3<f32>(0.0));
    let base = i * PROJ_STRIDE;
    projected[base + 0u] = xy.x;
    projected[base + 1u] = xy.y;
    projected[base + 2u] = c / tr.det;
    projected[base + 3u] = -b / tr.det;
    projected[base + 4u] = a / tr.det;
    projected[base + 5u] = tr.opacity;
    projected[base + 6u] = color.x;
    projected[base + 7u] = color.y;
    projected[base + 8u] = color.z;
    projected[base + 9u] = tr.t.z;
    projected[base + 10u] = radius;
    projected[base + 11u] = 0.0;
    radii[i] = radius;
    rects[4u * i + 0u] = x0;
    rects[4u * i + 1u] = x1;
    rects[4u * i + 2u] = y0;
    rects[4u * i + 3u] = y1;
    // Count only the tiles the splat can reach above the alpha cut-off (the emit pass applies the same test).
    let conic = vec3<f32>(c / tr.det, -b / tr.det, a / tr.det);
    let limit = max_power(tr.opacity);
    var count = 0u;
    for (var ty = y0; ty < y1; ty++) {
        for (var tx = x0; tx < x1; tx++) {
            if (min_power_over_tile(xy, conic, tx, ty) <= limit) { count++; }
        }
    }
    counts[i] = count;
}
