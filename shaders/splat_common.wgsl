// Shared maths of the splat kernels, prepended to each of them (the same equations as src/splat/math/).
//
// Every kernel declares `cam: CamParams` and `info: SplatInfo`, the structs of splat_params.wgsl (prepended
// before this file).

const PROJ_STRIDE: u32 = 12u;
const GRAD_STRIDE: u32 = 10u;
const ALPHA_THRESHOLD: f32 = 0.003921569;
const T_STOP: f32 = 0.0001;
const TILE: u32 = 16u;

const SH_C0: f32 = 0.2820948;
const SH_C1: f32 = 0.4886025;

fn sigmoid(x: f32) -> f32 {
    return 1.0 / (1.0 + exp(-x));
}

fn cam_rotation() -> mat3x3<f32> {
    // Columns of the row-major matrix stored in cam.r00..r22.
    return mat3x3<f32>(
        vec3<f32>(cam.r00, cam.r10, cam.r20),
        vec3<f32>(cam.r01, cam.r11, cam.r21),
        vec3<f32>(cam.r02, cam.r12, cam.r22),
    );
}

fn is_finite_f(v: f32) -> bool {
    // NaN fails both comparisons; ±Inf fails the bound.
    return abs(v) <= 3.0e38;
}

fn quat_to_rotmat(q: vec4<f32>) -> mat3x3<f32> {
    let w = q.x; let x = q.y; let y = q.z; let z = q.w;
    // Columns.
    return mat3x3<f32>(
        vec3<f32>(1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y + w * z), 2.0 * (x * z - w * y)),
        vec3<f32>(2.0 * (x * y - w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z + w * x)),
        vec3<f32>(2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y)),
    );
}

// Element (row i, column j) of m is m[j][i].
fn quat_to_rotmat_vjp(q: vec4<f32>, g: mat3x3<f32>) -> vec4<f32> {
    let w = q.x; let x = q.y; let y = q.z; let z = q.w;
    let g00 = g[0][0]; let g01 = g[1][0]; let g02 = g[2][0];
    let g10 = g[0][1]; let g11 = g[1][1]; let g12 = g[2][1];
    let g20 = g[0][2]; let g21 = g[1][2]; let g22 = g[2][2];
    let dw = 2.0 * (-z * g01 + y * g02 + z * g10 - x * g12 - y * g20 + x * g21);
    let dx = 2.0 * (y * g01 + z * g02 + y * g10 - 2.0 * x * g11 - w * g12 + z * g20 + w * g21 - 2.0 * x * g22);
    let dy = 2.0 * (-2.0 * y * g00 + x * g01 + w * g02 + x * g10 + z * g12 - w * g20 + z * g21 - 2.0 * y * g22);
    let dz = 2.0 * (-2.0 * z * g00 - w * g01 + x * g02 + w * g10 - 2.0 * z * g11 + y * g12 + x * g20 + y * g21);
    return vec4<f32>(dw, dx, dy, dz);
}

fn sh_basis(d: vec3<f32>, n: u32) -> array<f32, 16> {
    var b: array<f32, 16>;
    let x = d.x; let y = d.y; let z = d.z;
    b[0] = SH_C0;
    if (n > 1u) {
        b[1] = -SH_C1 * y;
        b[2] = SH_C1 * z;
        b[3] = -SH_C1 * x;
    }
    if (n > 4u) {
        let xx = x * x; let yy = y * y; let zz = z * z;
        b[4] = 1.0925485 * x * y;
        b[5] = -1.0925485 * y * z;
        b[6] = 0.31539157 * (2.0 * zz - xx - yy);
        b[7] = -1.0925485 * x * z;
        b[8] = 0.5462742 * (xx - yy);
        if (n > 9u) {
            b[9] = -0.5900436 * y * (3.0 * xx - yy);
            b[10] = 2.8906114 * x * y * z;
            b[11] = -0.4570458 * y * (4.0 * zz - xx - yy);
            b[12] = 0.37317634 * z * (2.0 * zz - 3.0 * xx - 3.0 * yy);
            b[13] = -0.4570458 * x * (4.0 * zz - xx - yy);
            b[14] = 1.4453057 * z * (xx - yy);
            b[15] = -0.5900436 * x * (xx - 3.0 * yy);
        }
    }
    return b;
}

fn sh_basis_grad(d: vec3<f32>, n: u32) -> array<vec3<f32>, 16> {
    var g: array<vec3<f32>, 16>;
    let x = d.x; let y = d.y; let z = d.z;
    if (n > 1u) {
        g[1] = vec3<f32>(0.0, -SH_C1, 0.0);
        g[2] = vec3<f32>(0.0, 0.0, SH_C1);
        g[3] = vec3<f32>(-SH_C1, 0.0, 0.0);
    }
    if (n > 4u) {
        let c0 = 1.0925485; let c1 = -1.0925485; let c2 = 0.31539157; let c3 = -1.0925485; let c4 = 0.5462742;
        g[4] = vec3<f32>(c0 * y, c0 * x, 0.0);
        g[5] = vec3<f32>(0.0, c1 * z, c1 * y);
        g[6] = vec3<f32>(-2.0 * c2 * x, -2.0 * c2 * y, 4.0 * c2 * z);
        g[7] = vec3<f32>(c3 * z, 0.0, c3 * x);
        g[8] = vec3<f32>(2.0 * c4 * x, -2.0 * c4 * y, 0.0);
        if (n > 9u) {
            let e0 = -0.5900436; let e1 = 2.8906114; let e2 = -0.4570458; let e3 = 0.37317634;
            let e4 = -0.4570458; let e5 = 1.4453057; let e6 = -0.5900436;
            let xx = x * x; let yy = y * y; let zz = z * z;
            g[9] = vec3<f32>(6.0 * e0 * x * y, e0 * (3.0 * xx - 3.0 * yy), 0.0);
            g[10] = vec3<f32>(e1 * y * z, e1 * x * z, e1 * x * y);
            g[11] = vec3<f32>(-2.0 * e2 * x * y, e2 * (4.0 * zz - xx - 3.0 * yy), 8.0 * e2 * y * z);
            g[12] = vec3<f32>(-6.0 * e3 * x * z, -6.0 * e3 * y * z, e3 * (6.0 * zz - 3.0 * xx - 3.0 * yy));
            g[13] = vec3<f32>(e4 * (4.0 * zz - 3.0 * xx - yy), -2.0 * e4 * x * y, 8.0 * e4 * x * z);
            g[14] = vec3<f32>(2.0 * e5 * x * z, -2.0 * e5 * y * z, e5 * (xx - yy));
            g[15] = vec3<f32>(e6 * (3.0 * xx - 3.0 * yy), -6.0 * e6 * x * y, 0.0);
        }
    }
    return g;
}

// Alpha after the cut-off; x = alpha used, y = d(alpha used)/d(alpha); x < 0 means skipped.
fn cutoff(alpha: f32) -> vec2<f32> {
    let band = cam.smooth_cutoff;
    if (band <= 0.0) {
        if (alpha >= ALPHA_THRESHOLD) { return vec2<f32>(alpha, 1.0); }
        return vec2<f32>(-1.0, 0.0);
    }
    let lo = ALPHA_THRESHOLD - band;
    if (!(alpha > lo)) { return vec2<f32>(-1.0, 0.0); }
    let s = min((alpha - lo) / (2.0 * band), 1.0);
    let h = s * s * (3.0 - 2.0 * s);
    var dh = 0.0;
    if (s < 1.0) { dh = 6.0 * s * (1.0 - s) / (2.0 * band); }
    return vec2<f32>(alpha * h, h + alpha * dh);
}

fn stops(t_next: f32) -> bool {
    if (info.stop_rule == 0u) { return t_next < T_STOP; }
    return t_next <= T_STOP;
}

fn power(conic: vec3<f32>, dx: f32, dy: f32) -> f32 {
    return 0.5 * (conic.x * dx * dx + conic.z * dy * dy) + conic.y * dx * dy;
}

// The largest σ at which a splat of this opacity can still pass the alpha cut-off (with a margin so that the
// pre-test never disagrees with the exact one); negative when it never passes. Same as `max_power` in
// src/splat/cpu/intersections.rs.
fn max_power(opacity: f32) -> f32 {
    let band = cam.smooth_cutoff;
    var lowest = ALPHA_THRESHOLD;
    if (band > 0.0) { lowest = ALPHA_THRESHOLD - band; }
    if (opacity > lowest) { return log(opacity / lowest) + 1e-3; }
    return -1.0;
}

// Minimum of σ(μ₂ − p) over the pixel centres of tile (tx, ty): the exact ellipse–tile test of
// src/splat/cpu/intersections.rs.
fn min_power_over_tile(xy: vec2<f32>, conic: vec3<f32>, tx: u32, ty: u32) -> f32 {
    let x0 = f32(tx * TILE); let y0 = f32(ty * TILE);
    let x1 = x0 + f32(TILE); let y1 = y0 + f32(TILE);
    let dx_lo = xy.x - (x1 - 0.5); let dx_hi = xy.x - (x0 + 0.5);
    let dy_lo = xy.y - (y1 - 0.5); let dy_hi = xy.y - (y0 + 0.5);
    if (dx_lo <= 0.0 && dx_hi >= 0.0 && dy_lo <= 0.0 && dy_hi >= 0.0) { return 0.0; }
    var best = 3.0e38;
    best = min(best, power(conic, dx_lo, clamp(-conic.y * dx_lo / conic.z, dy_lo, dy_hi)));
    best = min(best, power(conic, dx_hi, clamp(-conic.y * dx_hi / conic.z, dy_lo, dy_hi)));
    best = min(best, power(conic, clamp(-conic.y * dy_lo / conic.x, dx_lo, dx_hi), dy_lo));
    best = min(best, power(conic, clamp(-conic.y * dy_hi / conic.x, dx_lo, dx_hi), dy_hi));
    return best;
}
