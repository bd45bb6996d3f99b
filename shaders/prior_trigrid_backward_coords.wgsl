// Tri-grid backward to the coordinates: one thread per point, corner-weight derivatives through the index scaling
// (size / 2) and the plane projection.
@group(0) @binding(0) var<storage, read_write> planes: array<f32>;
@group(0) @binding(1) var<storage, read_write> coords: array<f32>;
@group(0) @binding(2) var<storage, read_write> grad: array<f32>;
@group(0) @binding(3) var<storage, read_write> gcoords: array<f32>;
@group(0) @binding(4) var<storage, read_write> info: TrigridInfo;

@compute @workgroup_size(256, 1, 1)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let n = info.n; let c = info.c; let d = info.d; let h = info.h; let w = info.w; let m = info.m;
    let pt = thread_index(gid, nwg);
    if (pt >= n * m) { return; }
    let b = pt / m;
    let p = vec3<f32>(coords[pt * 3u], coords[pt * 3u + 1u], coords[pt * 3u + 2u]);
    let sizes = vec3<u32>(w, h, d);
    let scale = vec3<f32>(f32(w), f32(h), f32(d)) * 0.5;
    let v = d * h * w;
    var gp = vec3<f32>(0.0);
    for (var k = 0u; k < 3u; k = k + 1u) {
        let g = trigrid_project(p, k);
        if (any(abs(g) > vec3<f32>(1.0e6))) { continue; }
        let idx = vec3<f32>(trigrid_index(g.x, w), trigrid_index(g.y, h), trigrid_index(g.z, d));
        let f = floor(idx);
        let t = idx - f;
        let base = vec3<i32>(f);
        var dg = vec3<f32>(0.0);
        for (var corner = 0u; corner < 8u; corner = corner + 1u) {
            let off = vec3<u32>(corner & 1u, (corner >> 1u) & 1u, (corner >> 2u) & 1u);
            let q = base + vec3<i32>(off);
            if (any(q < vec3<i32>(0)) || any(q >= vec3<i32>(sizes))) { continue; }
            let one = off == vec3<u32>(1u);
            let fw = select(vec3<f32>(1.0) - t, t, one);
            let dfw = select(vec3<f32>(-1.0), vec3<f32>(1.0), one);
            let uq = vec3<u32>(q);
            let voxel = (uq.z * h + uq.y) * w + uq.x;
            var dot = 0.0;
            for (var ch = 0u; ch < c; ch = ch + 1u) {
                dot = dot + planes[((b * 3u + k) * c + ch) * v + voxel] * grad[pt * c + ch];
            }
            dg = dg + vec3<f32>(dfw.x * fw.y * fw.z, fw.x * dfw.y * fw.z, fw.x * fw.y * dfw.z) * dot;
        }
        dg = dg * scale / 3.0;
        // Undo the projection: grid axis a of plane k is world axis PLANE_AXES[k][a].
        if (k == 0u) { gp = gp + dg; }
        else if (k == 1u) { gp = gp + vec3<f32>(dg.x, dg.z, dg.y); }
        else { gp = gp + vec3<f32>(dg.z, dg.x, dg.y); }
    }
    gcoords[pt * 3u] = gp.x;
    gcoords[pt * 3u + 1u] = gp.y;
    gcoords[pt * 3u + 2u] = gp.z;
}
