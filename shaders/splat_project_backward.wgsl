// Pass 8: per splat, turn the rasteriser's gradient (screen mean, conic, opacity, colour, depth) into gradients of
// the stored parameters: means (incl. the SH view-direction path), quaternions (through the normalisation),
// log-scales, logit opacities and SH coefficients; and the densification statistic ‖∂L/∂μ₂‖ in NDC units.

@group(0) @binding(0) var<storage, read_write> means: array<f32>;
@group(0) @binding(1) var<storage, read_write> quats: array<f32>;
@group(0) @binding(2) var<storage, read_write> log_scales: array<f32>;
@group(0) @binding(3) var<storage, read_write> opacities: array<f32>;
@group(0) @binding(4) var<storage, read_write> sh: array<f32>;
@group(0) @binding(5) var<storage, read_write> cam: CamParams;
@group(0) @binding(6) var<storage, read_write> info: SplatInfo;
@group(0) @binding(7) var<storage, read_write> radii: array<f32>;
@group(0) @binding(8) var<storage, read_write> grads: array<f32>;
@group(0) @binding(9) var<storage, read_write> d_means: array<f32>;
@group(0) @binding(10) var<storage, read_write> d_quats: array<f32>;
@group(0) @binding(11) var<storage, read_write> d_log_scales: array<f32>;
@group(0) @binding(12) var<storage, read_write> d_opacities: array<f32>;
@group(0) @binding(13) var<storage, read_write> d_sh: array<f32>;
@group(0) @binding(14) var<storage, read_write> d_probe: array<f32>;

fn outer3(a: vec3<f32>, b: vec3<f32>) -> mat3x3<f32> {
    return mat3x3<f32>(a * b.x, a * b.y, a * b.z);
}

fn write_zero(i: u32) {
    for (var c = 0u; c < 3u; c++) { d_means[3u * i + c] = 0.0; d_log_scales[3u * i + c] = 0.0; }
    for (var c = 0u; c < 4u; c++) { d_quats[4u * i + c] = 0.0; }
    d_opacities[i] = 0.0;
    d_probe[i] = 0.0;
    let k3 = info.sh_coeffs * 3u;
    for (var c = 0u; c < k3; c++) { d_sh[i * k3 + c] = 0.0; }
}

@compute @workgroup_size(256, 1, 1)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * 256u;
    if (i >= info.n) { return; }
    if (!(radii[i] > 0.0)) { write_zero(i); return; }
    let tr = trace_projection(i);
    if (!tr.ok) { write_zero(i); return; }
    let gb = i * GRAD_STRIDE;
    let g_xy = vec2<f32>(grads[gb], grads[gb + 1u]);
    let g_conic = vec3<f32>(grads[gb + 2u], grads[gb + 3u], grads[gb + 4u]);
    let g_opacity = grads[gb + 5u];
    var g_color = vec3<f32>(grads[gb + 6u], grads[gb + 7u], grads[gb + 8u]);
    let g_depth = grads[gb + 9u];
    let fx = cam.fx; let fy = cam.fy;
    let t = tr.t;
    let w = cam_rotation();

    // Colour → SH and view direction.
    if (tr.color_raw.x < 0.0) { g_color.x = 0.0; }
    if (tr.color_raw.y < 0.0) { g_color.y = 0.0; }
    if (tr.color_raw.z < 0.0) { g_color.z = 0.0; }
    let n = info.sh_active;
    let kk = info.sh_coeffs;
    let basis = sh_basis(tr.view_dir, n);
    let basis_grad = sh_basis_grad(tr.view_dir, n);
    var d_dir = vec3<f32>(0.0);
    for (var k = 0u; k < kk; k++) {
        let base = (i * kk + k) * 3u;
        if (k < n) {
            d_sh[base] = basis[k] * g_color.x;
            d_sh[base + 1u] = basis[k] * g_color.y;
            d_sh[base + 2u] = basis[k] * g_color.z;
            d_dir += basis_grad[k] * dot(sh_coeff(i, k), g_color);
        } else {
            d_sh[base] = 0.0; d_sh[base + 1u] = 0.0; d_sh[base + 2u] = 0.0;
        }
    }
    let d_mean_sh = (d_dir - tr.view_dir * dot(tr.view_dir, d_dir)) / tr.view_dist;

    // Opacity (through the antialias compensation).
    let base_opacity = sigmoid(opacities[i]);
    let d_logit = g_opacity * tr.rho * base_opacity * (1.0 - base_opacity);

    // Conic → dilated covariance.
    let a = tr.cov2.x; let b = tr.cov2.y; let c = tr.cov2.z;
    let inv_det = 1.0 / tr.det;
    let qm = mat2x2<f32>(vec2<f32>(c * inv_det, -b * inv_det), vec2<f32>(-b * inv_det, a * inv_det));
    let gq = mat2x2<f32>(vec2<f32>(g_conic.x, 0.5 * g_conic.y), vec2<f32>(0.5 * g_conic.y, g_conic.z));
    var g2 = qm * gq * qm * -1.0;
    if (info.antialiased != 0u && tr.rho > 0.0) {
        let d_rho = g_opacity * base_opacity;
        let eps = cam.eps2d;
        let adj = mat2x2<f32>(vec2<f32>(c - eps, -b), vec2<f32>(-b, a - eps));
        g2 += d_rho * 0.5 * (adj * (1.0 / (tr.rho * tr.det)) - qm * tr.rho);
    }
    // mat2x2 is symmetric here: g2[0][0] = G00, g2[1][0] = G01, g2[0][1] = G10, g2[1][1] = G11.
    let g00 = g2[0][0]; let g01 = g2[1][0]; let g10 = g2[0][1]; let g11 = g2[1][1];
    let j0 = tr.j0; let j1 = tr.j1;
    let g_cov_cam = outer3(j0, j0) * g00 + outer3(j0, j1) * g01 + outer3(j1, j0) * g10 + outer3(j1, j1) * g11;
    let sc_j0 = tr.cov_cam * j0;
    let sc_j1 = tr.cov_cam * j1;
    let d_j0 = 2.0 * (g00 * sc_j0 + g01 * sc_j1);
    let d_j1 = 2.0 * (g10 * sc_j0 + g11 * sc_j1);

    // → camera-space position.
    let tz2 = t.z * t.z;
    var d_t = vec3<f32>(0.0);
    d_t.z += -fx / tz2 * d_j0.x - fy / tz2 * d_j1.y;
    if (tr.clamped_x) {
        d_t.z += fx * tr.uc / tz2 * d_j0.z;
    } else {
        d_t.x += -fx / tz2 * d_j0.z;
        d_t.z += 2.0 * fx * t.x / (tz2 * t.z) * d_j0.z;
    }
    if (tr.clamped_y) {
        d_t.z += fy * tr.vc / tz2 * d_j1.z;
    } else {
        d_t.y += -fy / tz2 * d_j1.z;
        d_t.z += 2.0 * fy * t.y / (tz2 * t.z) * d_j1.z;
    }
    d_t.x += fx / t.z * g_xy.x;
    d_t.y += fy / t.z * g_xy.y;
    d_t.z += -fx * t.x / tz2 * g_xy.x - fy * t.y / tz2 * g_xy.y;
    d_t.z += g_depth;

    // Σ = M Mᵀ, M = R S.
    let g_cov3 = transpose(w) * g_cov_cam * w;
    let s = mat3x3<f32>(vec3<f32>(tr.scale.x, 0.0, 0.0), vec3<f32>(0.0, tr.scale.y, 0.0), vec3<f32>(0.0, 0.0, tr.scale.z));
    let m = tr.rot * s;
    let g_m = (g_cov3 + transpose(g_cov3)) * m;
    let g_rot = g_m * s;
    // Column j of g_m times column j of rot.
    let d_log_scale = vec3<f32>(dot(g_m[0], tr.rot[0]), dot(g_m[1], tr.rot[1]), dot(g_m[2], tr.rot[2])) * tr.scale;
    let dq_unit = quat_to_rotmat_vjp(tr.q, g_rot);
    let d_quat = (dq_unit - tr.q * dot(dq_unit, tr.q)) / tr.q_norm;
    let d_mean = transpose(w) * d_t + d_mean_sh;

    for (var cc = 0u; cc < 3u; cc++) {
        d_means[3u * i + cc] = d_mean[cc];
        d_log_scales[3u * i + cc] = d_log_scale[cc];
    }
    for (var cc = 0u; cc < 4u; cc++) { d_quats[4u * i + cc] = d_quat[cc]; }
    d_opacities[i] = d_logit;
    let half_w = f32(info.width) * 0.5;
    let half_h = f32(info.height) * 0.5;
    d_probe[i] = sqrt((g_xy.x * half_w) * (g_xy.x * half_w) + (g_xy.y * half_h) * (g_xy.y * half_h));
}
