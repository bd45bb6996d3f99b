// Surfel pass 6: composite each 16×16 tile front to back (one workgroup per tile, one thread per pixel), with the
// ray–surfel intersection at each pixel. Surfels are loaded in batches of 128 into workgroup memory (the 16 KiB
// WebGPU minimum holds 128 surfels); the tile stops early once every pixel is done. Writes the ten channels (rgb,
// alpha, Σ w z, normal, median depth, distortion), the final transmittance, the distortion's running sums, one
// past the last composited intersection and the median contributor.

@group(0) @binding(0) var<storage, read_write> projected: array<f32>;
@group(0) @binding(1) var<storage, read_write> isect_ids: array<u32>;
@group(0) @binding(2) var<storage, read_write> tile_offsets: array<u32>;
@group(0) @binding(3) var<storage, read_write> background: array<f32>;
@group(0) @binding(4) var<storage, read_write> cam: CamParams;
@group(0) @binding(5) var<storage, read_write> info: SplatInfo;
@group(0) @binding(6) var<storage, read_write> surfel: SurfelInfo;
@group(0) @binding(7) var<storage, read_write> image: array<f32>;
@group(0) @binding(8) var<storage, read_write> final_t: array<f32>;
@group(0) @binding(9) var<storage, read_write> dist_sums: array<f32>;
@group(0) @binding(10) var<storage, read_write> last: array<u32>;
@group(0) @binding(11) var<storage, read_write> median: array<u32>;

const BATCH: u32 = 128u;

var<workgroup> s_hu: array<vec3<f32>, 128>;
var<workgroup> s_hv: array<vec3<f32>, 128>;
var<workgroup> s_hw: array<vec3<f32>, 128>;
var<workgroup> s_xy: array<vec2<f32>, 128>;
var<workgroup> s_opacity: array<f32, 128>;
var<workgroup> s_max_power: array<f32, 128>;
var<workgroup> s_color: array<vec3<f32>, 128>;
var<workgroup> s_normal: array<vec3<f32>, 128>;
var<workgroup> w_start: u32;
var<workgroup> w_end: u32;
var<workgroup> done_count: atomic<u32>;
var<workgroup> w_all_done: u32;

fn lane3(base: u32) -> vec3<f32> {
    return vec3<f32>(projected[base], projected[base + 1u], projected[base + 2u]);
}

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
    var t = 1.0;
    var acc_color = vec3<f32>(0.0);
    var acc_depth = 0.0;
    var acc_normal = vec3<f32>(0.0);
    var distortion = 0.0;
    var s1 = 0.0;
    var s2 = 0.0;
    var median_depth = 0.0;
    var median_idx = 0xffffffffu;
    var last_idx = start;
    var done = !inside;
    if (done) { atomicAdd(&done_count, 1u); }
    for (var b = start; b < end; b += BATCH) {
        workgroupBarrier();
        let idx = b + li;
        if (li < BATCH && idx < end) {
            let base = isect_ids[idx] * SURFEL_STRIDE;
            s_hu[li] = lane3(base);
            s_hv[li] = lane3(base + 3u);
            s_hw[li] = lane3(base + 6u);
            s_xy[li] = vec2<f32>(projected[base + 9u], projected[base + 10u]);
            s_opacity[li] = projected[base + 11u];
            s_max_power[li] = max_power(projected[base + 11u]);
            s_color[li] = lane3(base + 12u);
            s_normal[li] = lane3(base + 15u);
        }
        workgroupBarrier();
        let count = min(BATCH, end - b);
        for (var j = 0u; j < count && !done; j++) {
            let hit = surfel_hit(s_hu[j], s_hv[j], s_hw[j], s_xy[j], s_opacity[j], s_max_power[j], p);
            if (!hit.ok) { continue; }
            let t_next = t * (1.0 - hit.alpha);
            if (stops(t_next)) {
                done = true;
                atomicAdd(&done_count, 1u);
                break;
            }
            let w = hit.alpha * t;
            let front = 1.0 - t;
            let z = hit.depth;
            if (surfel.distortion == 0u) {
                let m = mapped_depth(z, surfel.dist_near, surfel.dist_far).x;
                distortion += (m * m * front + s2 - 2.0 * m * s1) * w;
                s1 += m * w;
                s2 += m * m * w;
            } else {
                distortion += 2.0 * (w * z * front - w * s1);
                s1 += w * z;
            }
            acc_color += s_color[j] * w;
            acc_depth += z * w;
            acc_normal += s_normal[j] * w;
            if (t > 0.5) {
                median_depth = z;
                median_idx = b + j;
            }
            t = t_next;
            last_idx = b + j + 1u;
        }
        workgroupBarrier();
        if (li == 0u) { w_all_done = atomicLoad(&done_count); }
        if (workgroupUniformLoad(&w_all_done) >= 256u) { break; }
    }
    if (inside) {
        let pix = py * width + px;
        let o = pix * SURFEL_CHANNELS;
        image[o + 0u] = acc_color.x + t * background[0];
        image[o + 1u] = acc_color.y + t * background[1];
        image[o + 2u] = acc_color.z + t * background[2];
        image[o + 3u] = 1.0 - t;
        image[o + 4u] = acc_depth;
        image[o + 5u] = acc_normal.x;
        image[o + 6u] = acc_normal.y;
        image[o + 7u] = acc_normal.z;
        image[o + 8u] = median_depth;
        image[o + 9u] = distortion;
        final_t[pix] = t;
        dist_sums[2u * pix] = s1;
        dist_sums[2u * pix + 1u] = s2;
        last[pix] = last_idx;
        median[pix] = median_idx;
    }
}
