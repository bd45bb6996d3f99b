// Surfel pass 8: per surfel, turn the rasteriser's gradient (H rows, centre, opacity, colour, normal) into
// gradients of the stored parameters and the Jacobian — the steps of src/splat/surfel/math/project_backward.rs —
// and the densification statistic ‖∂L/∂δ‖ of a screen translation δ, in NDC units.

@group(0) @binding(0) var<storage, read_write> means: array<f32>;
@group(0) @binding(1) var<storage, read_write> quats: array<f32>;
@group(0) @binding(2) var<storage, read_write> log_scales: array<f32>;
@group(0) @binding(3) var<storage, read_write> opacities: array<f32>;
@group(0) @binding(4) var<storage, read_write> sh: array<f32>;
@group(0) @binding(5) var<storage, read_write> jacobians: array<f32>;
@group(0) @binding(6) var<storage, read_write> cam: CamParams;
@group(0) @binding(7) var<storage, read_write> info: SplatInfo;
@group(0) @binding(8) var<storage, read_write> surfel: SurfelInfo;
@group(0) @binding(9) var<storage, read_write> radii: array<f32>;
@group(0) @binding(10) var<storage, read_write> grads: array<f32>;
@group(0) @binding(11) var<storage, read_write> d_means: array<f32>;
@group(0) @binding(12) var<storage, read_write> d_quats: array<f32>;
@group(0) @binding(13) var<storage, read_write> d_log_scales: array<f32>;
@group(0) @binding(14) var<storage, read_write> d_opacities: array<f32>;
@group(0) @binding(15) var<storage, read_write> d_sh: array<f32>;
@group(0) @binding(16) var<storage, read_write> d_jacobians: array<f32>;
@group(0) @binding(17) var<storage, read_write> d_probe: array<f32>;

fn write_zero(i: u32) {
    for (var c = 0u; c < 3u; c++) { d_means[3u * i + c] = 0.0; }
    for (var c = 0u; c < 2u; c++) { d_log_scales[2u * i + c] = 0.0; }
    for (var c = 0u; c < 4u; c++) { d_quats[4u * i + c] = 0.0; }
    if (surfel.jacobians != 0u) {
        for (var c = 0u; c < 9u; c++) { d_jacobians[9u * i + c] = 0.0; }
    }
    d_opacities[i] = 0.0;
    d_probe[i] = 0.0;
    let k3 = info.sh_coeffs * 3u;
    for (var c = 0u; c < k3; c++) { d_sh[i * k3 + c] = 0.0; }
}

fn grad3(base: u32) -> vec3<f32> {
    return vec3<f32>(grads[base], grads[base + 1u], grads[base + 2u]);
}

// Kᵀ·v.
fn k_transpose(v: vec3<f32>) -> vec3<f32> {
    return vec3<f32>(cam.fx * v.x, cam.fy * v.y, cam.cx * v.x + cam.cy * v.y + v.z);
}

@compute @workgroup_size(256, 1, 1)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * 256u;
    if (i >= info.n) { return; }
    if (!(radii[i] > 0.0)) { write_zero(i); return; }
    let tr = trace_surfel(i);
    if (!tr.ok) { write_zero(i); return; }
    let gb = i * SURFEL_GRAD_STRIDE;
    let g_hu = grad3(gb);
    let g_hv = grad3(gb + 3u);
    let g_hw = grad3(gb + 6u);
    let g_xy = vec2<f32>(grads[gb + 9u], grads[gb + 10u]);
    let g_opacity = grads[gb + 11u];
    var g_color = grad3(gb + 12u);
    let g_normal = grad3(gb + 15u);
    let w = cam_rotation();
    let wt = transpose(w);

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
    let d_logit = g_opacity * tr.opacity * (1.0 - tr.opacity);

    // AABB centre → rows of H.
    let tv = vec3<f32>(1.0, 1.0, -1.0);
    let d_cu = g_xy.x / tr.dist;
    let d_cv = g_xy.y / tr.dist;
    let d_dist = -(g_xy.x * tr.xy.x + g_xy.y * tr.xy.y) / tr.dist;
    let dh_u = g_hu + d_cu * tv * tr.hw;
    let dh_v = g_hv + d_cv * tv * tr.hw;
    let dh_w = g_hw + tv * (d_cu * tr.hu + d_cv * tr.hv + 2.0 * d_dist * tr.hw);

    // Columns K·t_u, K·t_v, K·μ_c of H → Kᵀ.
    let d_tu = k_transpose(vec3<f32>(dh_u.x, dh_v.x, dh_w.x));
    let d_tv = k_transpose(vec3<f32>(dh_u.y, dh_v.y, dh_w.y));
    let d_mu_c = k_transpose(vec3<f32>(dh_u.z, dh_v.z, dh_w.z));

    // Normal.
    let n_hat = tr.cross_c / tr.cross_len;
    let d_nhat = g_normal * tr.flip;
    let d_cross = wt * ((d_nhat - n_hat * dot(n_hat, d_nhat)) / tr.cross_len);
    var d_a0 = cross(tr.a1, d_cross);
    var d_a1 = cross(d_cross, tr.a0);

    // Tangents and scales.
    let d_tu_w = wt * d_tu;
    let d_tv_w = wt * d_tv;
    d_a0 += tr.scale.x * d_tu_w;
    d_a1 += tr.scale.y * d_tv_w;
    let d_log_scale = vec2<f32>(tr.scale.x * dot(tr.a0, d_tu_w), tr.scale.y * dot(tr.a1, d_tv_w));

    // a_k = J R[:,k] → rotation and Jacobian.
    let r0 = tr.rot[0];
    let r1 = tr.rot[1];
    let jt = transpose(tr.jac);
    let g_rot = mat3x3<f32>(jt * d_a0, jt * d_a1, vec3<f32>(0.0));
    if (surfel.jacobians != 0u) {
        for (var r = 0u; r < 3u; r++) {
            for (var c = 0u; c < 3u; c++) {
                d_jacobians[9u * i + 3u * r + c] = d_a0[r] * r0[c] + d_a1[r] * r1[c];
            }
        }
    }
    let dq_unit = quat_to_rotmat_vjp(tr.q, g_rot);
    let d_quat = (dq_unit - tr.q * dot(dq_unit, tr.q)) / tr.q_norm;
    let d_mean = wt * d_mu_c + d_mean_sh;

    for (var c = 0u; c < 3u; c++) { d_means[3u * i + c] = d_mean[c]; }
    for (var c = 0u; c < 2u; c++) { d_log_scales[2u * i + c] = d_log_scale[c]; }
    for (var c = 0u; c < 4u; c++) { d_quats[4u * i + c] = d_quat[c]; }
    d_opacities[i] = d_logit;
    let shift = vec2<f32>(dot(g_hu, tr.hw) + g_xy.x, dot(g_hv, tr.hw) + g_xy.y);
    let half_w = f32(info.width) * 0.5;
    let half_h = f32(info.height) * 0.5;
    d_probe[i] = sqrt((shift.x * half_w) * (shift.x * half_w) + (shift.y * half_h) * (shift.y * half_h));
}
