// Pass 6: composite each 16×16 tile front to back (one workgroup per tile, one thread per pixel). Splats are
// loaded in batches of 256 into workgroup memory; the tile stops early once every pixel is done. Writes rgb,
// alpha and accumulated depth, the final transmittance and one past the last composited intersection.

@group(0) @binding(0) var<storage, read_write> projected: array<f32>;
@group(0) @binding(1) var<storage, read_write> isect_ids: array<u32>;
@group(0) @binding(2) var<storage, read_write> tile_offsets: array<u32>;
@group(0) @binding(3) var<storage, read_write> background: array<f32>;
@group(0) @binding(4) var<storage, read_write> cam: CamParams;
@group(0) @binding(5) var<storage, read_write> info: SplatInfo;
@group(0) @binding(6) var<storage, read_write> image: array<f32>;
@group(0) @binding(7) var<storage, read_write> final_t: array<f32>;
@group(0) @binding(8) var<storage, read_write> last: array<u32>;

var<workgroup> s_xy: array<vec2<f32>, 256>;
var<workgroup> s_conic: array<vec3<f32>, 256>;
var<workgroup> s_opacity: array<f32, 256>;
var<workgroup> s_color: array<vec4<f32>, 256>;
var<workgroup> w_start: u32;
var<workgroup> w_end: u32;
var<workgroup> done_count: atomic<u32>;
var<workgroup> w_all_done: u32;

@compute @workgroup_size(16, 16, 1)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
        @builtin(local_invocation_index) li: u32) {
    let width = info.width;
    let height = info.height;
    let tile = wid.y * info.tiles_x + wid.x;
    let px = wid.x * TILE + lid.x;
    let py = wid.y * TILE + lid.y;
    let inside = px < width && py < height;
    if (li == 0u) {
        w_start = tile_offsets[tile];
        w_end = tile_offsets[tile + 1u];
        atomicStore(&done_count, 0u);
    }
    let start = workgroupUniformLoad(&w_start);
    let end = workgroupUniformLoad(&w_end);
    let p = vec2<f32>(f32(px) + 0.5, f32(py) + 0.5);
    let max_alpha = cam.max_alpha;
    var t = 1.0;
    var acc = vec4<f32>(0.0);
    var last_idx = start;
    var done = !inside;
    if (done) { atomicAdd(&done_count, 1u); }
    for (var b = start; b < end; b += 256u) {
        workgroupBarrier();
        let idx = b + li;
        if (idx < end) {
            let id = isect_ids[idx];
            let base = id * PROJ_STRIDE;
            s_xy[li] = vec2<f32>(projected[base], projected[base + 1u]);
            s_conic[li] = vec3<f32>(projected[base + 2u], projected[base + 3u], projected[base + 4u]);
            s_opacity[li] = projected[base + 5u];
            s_color[li] = vec4<f32>(projected[base + 6u], projected[base + 7u], projected[base + 8u], projected[base + 9u]);
        }
        workgroupBarrier();
        let count = min(256u, end - b);
        for (var j = 0u; j < count && !done; j++) {
            let d = s_xy[j] - p;
            let q = s_conic[j];
            let sigma = 0.5 * (q.x * d.x * d.x + q.z * d.y * d.y) + q.y * d.x * d.y;
            if (!(sigma >= 0.0)) { continue; }
            let alpha = min(max_alpha, s_opacity[j] * exp(-sigma));
            let cut = cutoff(alpha);
            if (cut.x < 0.0) { continue; }
            let a = cut.x;
            let t_next = t * (1.0 - a);
            if (stops(t_next)) {
                done = true;
                atomicAdd(&done_count, 1u);
                break;
            }
            acc += s_color[j] * (a * t);
            t = t_next;
            last_idx = b + j + 1u;
        }
        workgroupBarrier();
        if (li == 0u) { w_all_done = atomicLoad(&done_count); }
        if (workgroupUniformLoad(&w_all_done) >= 256u) { break; }
    }
    if (inside) {
        let pix = py * width + px;
        image[pix * 5u + 0u] = acc.x + t * background[0];
        image[pix * 5u + 1u] = acc.y + t * background[1];
        image[pix * 5u + 2u] = acc.z + t * background[2];
        image[pix * 5u + 3u] = 1.0 - t;
        image[pix * 5u + 4u] = acc.w;
        final_t[pix] = t;
        last[pix] = last_idx;
    }
}
