// Pass 7: per tile, replay every pixel back to front from its final transmittance and last composited
// intersection, and add each splat's gradient (screen mean, conic, opacity, colour, depth) into `grads` with a
// compare-and-swap float add (portable where native float atomics are missing).

@group(0) @binding(0) var<storage, read_write> projected: array<f32>;
@group(0) @binding(1) var<storage, read_write> isect_ids: array<u32>;
@group(0) @binding(2) var<storage, read_write> tile_offsets: array<u32>;
@group(0) @binding(3) var<storage, read_write> background: array<f32>;
@group(0) @binding(4) var<storage, read_write> cam: CamParams;
@group(0) @binding(5) var<storage, read_write> info: SplatInfo;
@group(0) @binding(6) var<storage, read_write> grad_image: array<f32>;
@group(0) @binding(7) var<storage, read_write> final_t: array<f32>;
@group(0) @binding(8) var<storage, read_write> last: array<u32>;
@group(0) @binding(9) var<storage, read_write> grads: array<atomic<u32>>;

var<workgroup> s_id: array<u32, 256>;
var<workgroup> s_xy: array<vec2<f32>, 256>;
var<workgroup> s_conic: array<vec3<f32>, 256>;
var<workgroup> s_opacity: array<f32, 256>;
var<workgroup> s_color: array<vec4<f32>, 256>;
var<workgroup> w_start: u32;
var<workgroup> max_last: atomic<u32>;
var<workgroup> w_max_last: u32;

fn add_f32(idx: u32, v: f32) {
    if (v == 0.0) { return; }
    var old = atomicLoad(&grads[idx]);
    loop {
        let updated = bitcast<u32>(bitcast<f32>(old) + v);
        let r = atomicCompareExchangeWeak(&grads[idx], old, updated);
        if (r.exchanged) { break; }
        old = r.old_value;
    }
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
        atomicStore(&max_last, tile_offsets[tile]);
    }
    let start = workgroupUniformLoad(&w_start);
    var pix = 0u;
    var my_last = start;
    var t_final = 1.0;
    var g_color = vec4<f32>(0.0);
    var g_alpha = 0.0;
    if (inside) {
        pix = py * width + px;
        my_last = last[pix];
        t_final = final_t[pix];
        g_color = vec4<f32>(grad_image[pix * 5u], grad_image[pix * 5u + 1u], grad_image[pix * 5u + 2u], grad_image[pix * 5u + 4u]);
        g_alpha = grad_image[pix * 5u + 3u];
        atomicMax(&max_last, my_last);
    }
    workgroupBarrier();
    if (li == 0u) { w_max_last = atomicLoad(&max_last); }
    let end = workgroupUniformLoad(&w_max_last);
    let bg_dot = background[0] * g_color.x + background[1] * g_color.y + background[2] * g_color.z;
    let p = vec2<f32>(f32(px) + 0.5, f32(py) + 0.5);
    let max_alpha = cam.max_alpha;
    var t = t_final;
    var behind = vec4<f32>(0.0);
    var b_end = end;
    while (b_end > start) {
        let b_start = max(start, b_end - min(b_end, 256u));
        let count = b_end - b_start;
        workgroupBarrier();
        if (li < count) {
            let id = isect_ids[b_start + li];
            let base = id * PROJ_STRIDE;
            s_id[li] = id;
            s_xy[li] = vec2<f32>(projected[base], projected[base + 1u]);
            s_conic[li] = vec3<f32>(projected[base + 2u], projected[base + 3u], projected[base + 4u]);
            s_opacity[li] = projected[base + 5u];
            s_color[li] = vec4<f32>(projected[base + 6u], projected[base + 7u], projected[base + 8u], projected[base + 9u]);
        }
        workgroupBarrier();
        if (inside) {
            for (var jj = count; jj > 0u; jj--) {
                let j = jj - 1u;
                if (b_start + j >= my_last) { continue; }
                let d = s_xy[j] - p;
                let q = s_conic[j];
                let sigma = 0.5 * (q.x * d.x * d.x + q.z * d.y * d.y) + q.y * d.x * d.y;
                if (!(sigma >= 0.0)) { continue; }
                let gauss = exp(-sigma);
                let raw = s_opacity[j] * gauss;
                let alpha = min(max_alpha, raw);
                let cut = cutoff(alpha);
                if (cut.x < 0.0) { continue; }
                let a = cut.x;
                var d_raw = cut.y;
                if (raw > max_alpha) { d_raw = 0.0; }
                let one_minus = 1.0 - a;
                t = t / one_minus;
                let weight = a * t;
                let c = s_color[j];
                var d_alpha = dot(c * t - behind / one_minus, g_color);
                d_alpha += t_final / one_minus * (g_alpha - bg_dot);
                let base = s_id[j] * GRAD_STRIDE;
                add_f32(base + 6u, weight * g_color.x);
                add_f32(base + 7u, weight * g_color.y);
                add_f32(base + 8u, weight * g_color.z);
                add_f32(base + 9u, weight * g_color.w);
                let dra = d_alpha * d_raw;
                if (dra != 0.0) {
                    let d_sigma = -s_opacity[j] * gauss * dra;
                    add_f32(base + 5u, gauss * dra);
                    add_f32(base + 2u, 0.5 * d.x * d.x * d_sigma);
                    add_f32(base + 3u, d.x * d.y * d_sigma);
                    add_f32(base + 4u, 0.5 * d.y * d.y * d_sigma);
                    add_f32(base + 0u, d_sigma * (q.x * d.x + q.y * d.y));
                    add_f32(base + 1u, d_sigma * (q.y * d.x + q.z * d.y));
                }
                behind += c * weight;
            }
        }
        b_end = b_start;
    }
}
