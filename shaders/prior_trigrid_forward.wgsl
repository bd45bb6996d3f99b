// Tri-grid forward: one thread per (point, channel); out[pt, ch] = mean over planes of the trilinear sample.
@group(0) @binding(0) var<storage, read_write> planes: array<f32>;
@group(0) @binding(1) var<storage, read_write> coords: array<f32>;
@group(0) @binding(2) var<storage, read_write> out: array<f32>;
@group(0) @binding(3) var<storage, read_write> info: TrigridInfo;

@compute @workgroup_size(256, 1, 1)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let n = info.n; let c = info.c; let d = info.d; let h = info.h; let w = info.w; let m = info.m;
    let i = thread_index(gid, nwg);
    let points = n * m;
    if (i >= points * c) { return; }
    let pt = i % points;
    let ch = i / points;
    let b = pt / m;
    let p = vec3<f32>(coords[pt * 3u], coords[pt * 3u + 1u], coords[pt * 3u + 2u]);
    let sizes = vec3<u32>(w, h, d);
    let v = d * h * w;
    var acc = 0.0;
    for (var k = 0u; k < 3u; k = k + 1u) {
        let g = trigrid_project(p, k);
        if (any(abs(g) > vec3<f32>(1.0e6))) { continue; }
        let idx = vec3<f32>(trigrid_index(g.x, w), trigrid_index(g.y, h), trigrid_index(g.z, d));
        let f = floor(idx);
        let t = idx - f;
        let base = vec3<i32>(f);
        let plane = ((b * 3u + k) * c + ch) * v;
        for (var corner = 0u; corner < 8u; corner = corner + 1u) {
            let off = vec3<u32>(corner & 1u, (corner >> 1u) & 1u, (corner >> 2u) & 1u);
            let q = base + vec3<i32>(off);
            if (any(q < vec3<i32>(0)) || any(q >= vec3<i32>(sizes))) { continue; }
            let fw = select(vec3<f32>(1.0) - t, t, off == vec3<u32>(1u));
            let uq = vec3<u32>(q);
            acc = acc + fw.x * fw.y * fw.z * planes[plane + (uq.z * h + uq.y) * w + uq.x];
        }
    }
    out[pt * c + ch] = acc / 3.0;
}
