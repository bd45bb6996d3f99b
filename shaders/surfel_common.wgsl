// Shared maths of the surfel kernels, the same equations as src/splat/surfel/math/: the dual-conic bounding box,
// the tile test, the ray–surfel intersection at a pixel and its backward, the mapped depth. Prepended after
// splat_params.wgsl, splat_common.wgsl and surfel_params.wgsl; it reads the `cam` block only.

const SURFEL_STRIDE: u32 = 24u;
const SURFEL_GRAD_STRIDE: u32 = 18u;
const SURFEL_CHANNELS: u32 = 10u;
const UNBOUNDED: f32 = 1e30;

// a·diag(1, 1, −w)·b, the bilinear form of the dual conic of the disk u² + v² = 1/w.
fn dual(a: vec3<f32>, b: vec3<f32>, w: f32) -> f32 {
    return a.x * b.x + a.y * b.y - w * a.z * b.z;
}

// Bounding box (x0, x1, y0, y1) of the pixels whose ray hits the disk at u² + v² ≤ r2 (`cutoff_bbox`).
fn cutoff_bbox(hu: vec3<f32>, hv: vec3<f32>, hw: vec3<f32>, r2: f32) -> vec4<f32> {
    let inv = 1.0 / r2;
    let dist = dual(hw, hw, inv);
    if (!(r2 > 0.0)) { return vec4<f32>(UNBOUNDED, -UNBOUNDED, UNBOUNDED, -UNBOUNDED); }
    if (!(dist < 0.0)) { return vec4<f32>(-UNBOUNDED, UNBOUNDED, -UNBOUNDED, UNBOUNDED); }
    let c = vec2<f32>(dual(hu, hw, inv) / dist, dual(hv, hw, inv) / dist);
    let spread = vec2<f32>(dual(hu, hu, inv) / dist, dual(hv, hv, inv) / dist);
    let e = sqrt(max(c * c - spread, vec2<f32>(0.0)));
    return vec4<f32>(c.x - e.x, c.x + e.x, c.y - e.y, c.y + e.y);
}

// Whether a surfel can reach a pixel centre of tile (tx, ty) above the cut-off (`reaches_tile`).
fn surfel_reaches_tile(xy: vec2<f32>, bbox: vec4<f32>, limit: f32, tx: u32, ty: u32) -> bool {
    let lo = vec2<f32>(f32(tx) * f32(TILE) + 0.5, f32(ty) * f32(TILE) + 0.5);
    let hi = lo + vec2<f32>(f32(TILE) - 1.0);
    let ray = bbox.x <= hi.x && bbox.y >= lo.x && bbox.z <= hi.y && bbox.w >= lo.y;
    let d = xy - clamp(xy, lo, hi);
    return ray || d.x * d.x + d.y * d.y <= limit;
}

// The mapped depth m(z) = f/(f−n)·(1 − n/z) and dm/dz.
fn mapped_depth(z: f32, n: f32, f: f32) -> vec2<f32> {
    let scale = f / (f - n);
    return vec2<f32>(scale * (1.0 - n / z), scale * n / (z * z));
}

struct SurfelHit {
    ok: bool,
    alpha: f32,
    d_raw: f32,
    gauss: f32,
    depth: f32,
    ray: bool,
    u: f32,
    v: f32,
    hu: vec3<f32>,
    hv: vec3<f32>,
    zeta: vec3<f32>,
    d: vec2<f32>,
}

// One surfel at pixel centre p (`surfel_hit`); ok = false when skipped.
fn surfel_hit(h_u: vec3<f32>, h_v: vec3<f32>, h_w: vec3<f32>, xy: vec2<f32>, opacity: f32, max_pow: f32,
              p: vec2<f32>) -> SurfelHit {
    var r: SurfelHit;
    r.ok = false;
    let hu = p.x * h_w - h_u;
    let hv = p.y * h_w - h_v;
    let zeta = cross(hu, hv);
    if (zeta.z == 0.0) { return r; }
    let u = zeta.x / zeta.z;
    let v = zeta.y / zeta.z;
    let rho3 = u * u + v * v;
    let d = xy - p;
    let rho2 = 2.0 * (d.x * d.x + d.y * d.y);
    let ray = rho3 <= rho2;
    var sigma = 0.5 * rho2;
    var depth = h_w.z;
    if (ray) {
        sigma = 0.5 * rho3;
        depth = u * h_w.x + v * h_w.y + h_w.z;
    }
    if (!(depth >= cam.near && sigma <= max_pow)) { return r; }
    let gauss = exp(-sigma);
    let raw = opacity * gauss;
    let cut = cutoff(min(raw, cam.max_alpha));
    if (cut.x < 0.0) { return r; }
    r.ok = true;
    r.alpha = cut.x;
    r.d_raw = cut.y;
    if (raw > cam.max_alpha) { r.d_raw = 0.0; }
    r.gauss = gauss;
    r.depth = depth;
    r.ray = ray;
    r.u = u;
    r.v = v;
    r.hu = hu;
    r.hv = hv;
    r.zeta = zeta;
    r.d = d;
    return r;
}

struct HitGrad {
    d_hu: vec3<f32>,
    d_hv: vec3<f32>,
    d_hw: vec3<f32>,
    d_xy: vec2<f32>,
}

// Backward of the hit's σ and depth (`surfel_hit_backward`): gradients of H's rows and of the centre.
fn surfel_hit_backward(h_w: vec3<f32>, hit: SurfelHit, p: vec2<f32>, d_sigma: f32, d_depth: f32) -> HitGrad {
    var g: HitGrad;
    if (hit.ray) {
        let du = d_sigma * hit.u + d_depth * h_w.x;
        let dv = d_sigma * hit.v + d_depth * h_w.y;
        let iz = 1.0 / hit.zeta.z;
        let d_zeta = vec3<f32>(du * iz, dv * iz, -(du * hit.u + dv * hit.v) * iz);
        let d_hu = cross(hit.hv, d_zeta);
        let d_hv = cross(d_zeta, hit.hu);
        g.d_hu = -d_hu;
        g.d_hv = -d_hv;
        g.d_hw = d_depth * vec3<f32>(hit.u, hit.v, 1.0) + p.x * d_hu + p.y * d_hv;
    } else {
        g.d_xy = 2.0 * hit.d * d_sigma;
        g.d_hw = vec3<f32>(0.0, 0.0, d_depth);
    }
    return g;
}
