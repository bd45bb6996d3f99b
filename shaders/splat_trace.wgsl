// Projection of one splat from the parameter buffers (means, quats, log_scales, opacities, sh): the same steps
// as `trace_projection` in src/splat/math/project.rs. Prepended, after splat_params.wgsl and splat_common.wgsl, to
// the projection kernels.

struct Trace {
    ok: bool,
    q: vec4<f32>,
    q_norm: f32,
    rot: mat3x3<f32>,
    scale: vec3<f32>,
    t: vec3<f32>,
    clamped_x: bool,
    clamped_y: bool,
    uc: f32,
    vc: f32,
    j0: vec3<f32>,
    j1: vec3<f32>,
    cov_cam: mat3x3<f32>,
    cov2: vec3<f32>,
    det: f32,
    rho: f32,
    opacity: f32,
    view_dir: vec3<f32>,
    view_dist: f32,
    color_raw: vec3<f32>,
}

fn sh_coeff(i: u32, k: u32) -> vec3<f32> {
    let base = (i * info.sh_coeffs + k) * 3u;
    return vec3<f32>(sh[base], sh[base + 1u], sh[base + 2u]);
}

fn trace_projection(i: u32) -> Trace {
    var tr: Trace;
    tr.ok = false;
    let mean = vec3<f32>(means[3u * i], means[3u * i + 1u], means[3u * i + 2u]);
    let quat = vec4<f32>(quats[4u * i], quats[4u * i + 1u], quats[4u * i + 2u], quats[4u * i + 3u]);
    let log_scale = vec3<f32>(log_scales[3u * i], log_scales[3u * i + 1u], log_scales[3u * i + 2u]);
    let logit = opacities[i];
    let finite = is_finite_f(mean.x) && is_finite_f(mean.y) && is_finite_f(mean.z)
        && is_finite_f(quat.x) && is_finite_f(quat.y) && is_finite_f(quat.z) && is_finite_f(quat.w)
        && is_finite_f(log_scale.x) && is_finite_f(log_scale.y) && is_finite_f(log_scale.z) && is_finite_f(logit);
    if (!finite) { return tr; }
    let qn2 = dot(quat, quat);
    if (!(qn2 >= 1e-12)) { return tr; }
    tr.q_norm = sqrt(qn2);
    tr.q = quat / tr.q_norm;
    let w = cam_rotation();
    let t = w * mean + vec3<f32>(cam.tx, cam.ty, cam.tz);
    if (!(t.z > cam.near && t.z < cam.far)) { return tr; }
    tr.t = t;
    tr.rot = quat_to_rotmat(tr.q);
    tr.scale = exp(log_scale);
    let m = tr.rot * mat3x3<f32>(vec3<f32>(tr.scale.x, 0.0, 0.0), vec3<f32>(0.0, tr.scale.y, 0.0), vec3<f32>(0.0, 0.0, tr.scale.z));
    let cov3 = m * transpose(m);
    let fx = cam.fx; let fy = cam.fy; let cx = cam.cx; let cy = cam.cy;
    let width = f32(info.width); let height = f32(info.height);
    let tan_fx = width / (2.0 * fx);
    let tan_fy = height / (2.0 * fy);
    let lim_x_neg = cx / fx + 0.3 * tan_fx;
    let lim_x_pos = (width - cx) / fx + 0.3 * tan_fx;
    let lim_y_neg = cy / fy + 0.3 * tan_fy;
    let lim_y_pos = (height - cy) / fy + 0.3 * tan_fy;
    let u = t.x / t.z;
    let v = t.y / t.z;
    tr.uc = clamp(u, -lim_x_neg, lim_x_pos);
    tr.vc = clamp(v, -lim_y_neg, lim_y_pos);
    tr.clamped_x = tr.uc != u;
    tr.clamped_y = tr.vc != v;
    tr.j0 = vec3<f32>(fx / t.z, 0.0, -fx * tr.uc / t.z);
    tr.j1 = vec3<f32>(0.0, fy / t.z, -fy * tr.vc / t.z);
    tr.cov_cam = w * cov3 * transpose(w);
    let a0 = dot(tr.j0, tr.cov_cam * tr.j0);
    let b = dot(tr.j0, tr.cov_cam * tr.j1);
    let c0 = dot(tr.j1, tr.cov_cam * tr.j1);
    let det0 = a0 * c0 - b * b;
    let a = a0 + cam.eps2d;
    let c = c0 + cam.eps2d;
    tr.det = a * c - b * b;
    if (!(tr.det > 0.0)) { return tr; }
    tr.cov2 = vec3<f32>(a, b, c);
    tr.rho = 1.0;
    if (info.antialiased != 0u) { tr.rho = sqrt(max(det0 / tr.det, 0.0)); }
    tr.opacity = sigmoid(logit) * tr.rho;
    let to_mean = mean - vec3<f32>(cam.center_x, cam.center_y, cam.center_z);
    tr.view_dist = max(length(to_mean), 1e-12);
    tr.view_dir = to_mean / tr.view_dist;
    let n = info.sh_active;
    let basis = sh_basis(tr.view_dir, n);
    var color = vec3<f32>(0.5);
    for (var k = 0u; k < n; k++) {
        color += basis[k] * sh_coeff(i, k);
    }
    tr.color_raw = color;
    tr.ok = true;
    return tr;
}

