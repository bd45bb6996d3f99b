// Surfel pass 7: per pixel, replay the composited surfels back to front from the final transmittance and
// accumulate each intersection's gradient (H rows, centre, opacity, colour, normal) into its surfel with
// compare-and-swap float atomics: the equations of src/splat/surfel/cpu/rasterize_backward.rs (linear features,
// the distortion through ∂D/∂w and ∂D/∂z, the median through its contributor's depth). Batches of 128 as in the
// forward.

@group(0) @binding(0) var<storage, read_write> projected: array<f32>;
@group(0) @binding(1) var<storage, read_write> isect_ids: array<u32>;
@group(0) @binding(2) var<storage, read_write> tile_offsets: array<u32>;
@group(0) @binding(3) var<storage, read_write> background: array<f32>;
@group(0) @binding(4) var<storage, read_write> cam: CamParams;
@group(0) @binding(5) var<storage, read_write> info: SplatInfo;
@group(0) @binding(6) var<storage, read_write> surfel: SurfelInfo;
@group(0) @binding(7) var<storage, read_write> grad_image: array<f32>;
@group(0) @binding(8) var<storage, read_write> final_t: array<f32>;
@group(0) @binding(9) var<storage, read_write> dist_sums: array<f32>;
@group(0) @binding(10) var<storage, read_write> last: array<u32>;
@group(0) @binding(11) var<storage, read_write> median: array<u32>;
@group(0) @binding(12) var<storage, read_write> grads: array<atomic<u32>>;

const BATCH: u32 = 128u;

var<workgroup> s_id: array<u32, 128>;
var<workgroup> s_hu: array<vec3<f32>, 128>;
var<workgroup> s_hv: array<vec3<f32>, 128>;
var<workgroup> s_hw: array<vec3<f32>, 128>;
var<workgroup> s_xy: array<vec2<f32>, 128>;
var<workgroup> s_opacity: array<f32, 128>;
var<workgroup> s_max_power: array<f32, 128>;
var<workgroup> s_color: array<vec3<f32>, 128>;
var<workgroup> s_normal: array<vec3<f32>, 128>;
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

fn add3(idx: u32, v: vec3<f32>) {
    add_f32(idx, v.x);
    add_f32(idx + 1u, v.y);
    add_f32(idx + 2u, v.z);
}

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
        atomicStore(&max_last, tile_offsets[tile]);
    }
    let start = workgroupUniformLoad(&w_start);
    var my_last = start;
    var t_final = 1.0;
    var g_color = vec3<f32>(0.0);
    var g_alpha = 0.0;
    var g_depth = 0.0;
    var g_normal = vec3<f32>(0.0);
    var g_median = 0.0;
    var g_dist = 0.0;
    var s1 = 0.0;
    var s2 = 0.0;
    var med = 0xffffffffu;
    if (inside) {
        let pix = py * width + px;
        let o = pix * SURFEL_CHANNELS;
        my_last = last[pix];
        t_final = final_t[pix];
        g_color = vec3<f32>(grad_image[o], grad_image[o + 1u], grad_image[o + 2u]);
        g_alpha = grad_image[o + 3u];
        g_depth = grad_image[o + 4u];
        g_normal = vec3<f32>(grad_image[o + 5u], grad_image[o + 6u], grad_image[o + 7u]);
        g_median = grad_image[o + 8u];
        g_dist = grad_image[o + 9u];
        s1 = dist_sums[2u * pix];
        s2 = dist_sums[2u * pix + 1u];
        med = median[pix];
        atomicMax(&max_last, my_last);
    }
    workgroupBarrier();
    if (li == 0u) { w_max_last = atomicLoad(&max_last); }
    let end = workgroupUniformLoad(&w_max_last);
    let bg_dot = background[0] * g_color.x + background[1] * g_color.y + background[2] * g_color.z;
    let a_total = 1.0 - t_final;
    let p = vec2<f32>(f32(px) + 0.5, f32(py) + 0.5);
    var t = t_final;
    var behind_color = vec3<f32>(0.0);
    var behind_depth = 0.0;
    var behind_normal = vec3<f32>(0.0);
    var behind_w = 0.0;
    var behind_e = 0.0;
    var b_end = end;
    while (b_end > start) {
        let b_start = max(start, b_end - min(b_end, BATCH));
        let count = b_end - b_start;
        workgroupBarrier();
        if (li < count) {
            let id = isect_ids[b_start + li];
            let base = id * SURFEL_STRIDE;
            s_id[li] = id;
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
        if (inside) {
            for (var jj = count; jj > 0u; jj--) {
                let j = jj - 1u;
                if (b_start + j >= my_last) { continue; }
                let hit = surfel_hit(s_hu[j], s_hv[j], s_hw[j], s_xy[j], s_opacity[j], s_max_power[j], p);
                if (!hit.ok) { continue; }
                let one_minus = 1.0 - hit.alpha;
                t = t / one_minus;
                let weight = hit.alpha * t;
                let z = hit.depth;
                let c = s_color[j];
                let n = s_normal[j];
                var d_alpha = dot(c * t - behind_color / one_minus, g_color);
                d_alpha += (z * t - behind_depth / one_minus) * g_depth;
                d_alpha += dot(n * t - behind_normal / one_minus, g_normal);
                var e = 0.0;
                var d_z_dist = 0.0;
                if (surfel.distortion == 0u) {
                    let md = mapped_depth(z, surfel.dist_near, surfel.dist_far);
                    e = md.x * md.x * a_total - 2.0 * md.x * s1 + s2;
                    d_z_dist = 2.0 * weight * (md.x * a_total - s1) * md.y;
                } else {
                    let a_front = 1.0 - t;
                    let z_front = s1 - behind_depth - weight * z;
                    e = 2.0 * (z * a_front - z_front + behind_depth - z * behind_w);
                    d_z_dist = 2.0 * weight * (a_front - behind_w);
                }
                d_alpha += (e * t - behind_e / one_minus) * g_dist;
                d_alpha += t_final / one_minus * (g_alpha - bg_dot);
                var d_z = weight * g_depth + g_dist * d_z_dist;
                if (b_start + j == med) { d_z += g_median; }
                let base = s_id[j] * SURFEL_GRAD_STRIDE;
                add3(base + 12u, weight * g_color);
                add3(base + 15u, weight * g_normal);
                let d_raw_alpha = d_alpha * hit.d_raw;
                let d_sigma = -s_opacity[j] * hit.gauss * d_raw_alpha;
                add_f32(base + 11u, hit.gauss * d_raw_alpha);
                if (d_sigma != 0.0 || d_z != 0.0) {
                    let hg = surfel_hit_backward(s_hw[j], hit, p, d_sigma, d_z);
                    add3(base, hg.d_hu);
                    add3(base + 3u, hg.d_hv);
                    add3(base + 6u, hg.d_hw);
                    add_f32(base + 9u, hg.d_xy.x);
                    add_f32(base + 10u, hg.d_xy.y);
                }
                behind_color += c * weight;
                behind_depth += z * weight;
                behind_normal += n * weight;
                behind_w += weight;
                behind_e += e * weight;
            }
        }
        b_end = b_start;
    }
}
