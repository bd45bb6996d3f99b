// Projection of one surfel from the parameter buffers (means, quats, log_scales, opacities, sh, jacobians): the
// same steps as `trace_surfel` in src/splat/surfel/math/project.rs. Prepended, after the params and common files,
// to the two surfel projection kernels.

struct SurfelTrace {
    ok: bool,
    q: vec4<f32>,
    q_norm: f32,
    rot: mat3x3<f32>,
    scale: vec2<f32>,
    jac: mat3x3<f32>,
    a0: vec3<f32>,
    a1: vec3<f32>,
    hu: vec3<f32>,
    hv: vec3<f32>,
    hw: vec3<f32>,
    cross_c: vec3<f32>,
    cross_len: f32,
    flip: f32,
    dist: f32,
    xy: vec2<f32>,
    extent: vec2<f32>,
    opacity: f32,
    view_dir: vec3<f32>,
    view_dist: f32,
    color_raw: vec3<f32>,
}

fn sh_coeff(i: u32, k: u32) -> vec3<f32> {
    let base = (i * info.sh_coeffs + k) * 3u;
    return vec3<f32>(sh[base], sh[base + 1u], sh[base + 2u]);
}

// Surfel i's Jacobian (row-major in the buffer), or the identity.
fn load_jacobian(i: u32) -> mat3x3<f32> {
    if (surfel.jacobians == 0u) {
        return mat3x3<f32>(vec3<f32>(1.0, 0.0, 0.0), vec3<f32>(0.0, 1.0, 0.0), vec3<f32>(0.0, 0.0, 1.0));
    }
    let b = 9u * i;
    return mat3x3<f32>(
        vec3<f32>(jacobians[b], jacobians[b + 3u], jacobians[b + 6u]),
        vec3<f32>(jacobians[b + 1u], jacobians[b + 4u], jacobians[b + 7u]),
        vec3<f32>(jacobians[b + 2u], jacobians[b + 5u], jacobians[b + 8u]),
    );
}

fn finite3(v: vec3<f32>) -> bool {
    return is_finite_f(v.x) && is_finite_f(v.y) && is_finite_f(v.z);
}

// K applied to a camera-space vector.
fn apply_k(v: vec3<f32>) -> vec3<f32> {
    return vec3<f32>(cam.fx * v.x + cam.cx * v.z, cam.fy * v.y + cam.cy * v.z, v.z);
}

fn trace_surfel(i: u32) -> SurfelTrace {
    var tr: SurfelTrace;
    tr.ok = false;
    let mean = vec3<f32>(means[3u * i], means[3u * i + 1u], means[3u * i + 2u]);
    let quat = vec4<f32>(quats[4u * i], quats[4u * i + 1u], quats[4u * i + 2u], quats[4u * i + 3u]);
    let log_scale = vec2<f32>(log_scales[2u * i], log_scales[2u * i + 1u]);
    let logit = opacities[i];
    let jac = load_jacobian(i);
    let finite = finite3(mean) && is_finite_f(quat.x) && is_finite_f(quat.y) && is_finite_f(quat.z)
        && is_finite_f(quat.w) && is_finite_f(log_scale.x) && is_finite_f(log_scale.y) && is_finite_f(logit)
        && finite3(jac[0]) && finite3(jac[1]) && finite3(jac[2]);
    if (!finite) { return tr; }
    let qn2 = dot(quat, quat);
    if (!(qn2 >= 1e-12)) { return tr; }
    tr.q_norm = sqrt(qn2);
    tr.q = quat / tr.q_norm;
    let w = cam_rotation();
    let mu_c = w * mean + vec3<f32>(cam.tx, cam.ty, cam.tz);
    if (!(mu_c.z > cam.near && mu_c.z < cam.far)) { return tr; }
    tr.rot = quat_to_rotmat(tr.q);
    tr.scale = exp(log_scale);
    tr.jac = jac;
    tr.a0 = jac * tr.rot[0];
    tr.a1 = jac * tr.rot[1];
    let h0 = apply_k(w * tr.a0 * tr.scale.x);
    let h1 = apply_k(w * tr.a1 * tr.scale.y);
    let h2 = apply_k(mu_c);
    tr.hu = vec3<f32>(h0.x, h1.x, h2.x);
    tr.hv = vec3<f32>(h0.y, h1.y, h2.y);
    tr.hw = vec3<f32>(h0.z, h1.z, h2.z);
    tr.cross_c = w * cross(tr.a0, tr.a1);
    tr.cross_len = length(tr.cross_c);
    if (!(tr.cross_len > 1e-30 && is_finite_f(tr.cross_len))) { return tr; }
    tr.flip = 1.0;
    if (dot(tr.cross_c, mu_c) > 0.0) { tr.flip = -1.0; }
    tr.dist = dual(tr.hw, tr.hw, 1.0);
    if (!(tr.dist < 0.0)) { return tr; }
    tr.xy = vec2<f32>(dual(tr.hu, tr.hw, 1.0) / tr.dist, dual(tr.hv, tr.hw, 1.0) / tr.dist);
    let spread = vec2<f32>(dual(tr.hu, tr.hu, 1.0) / tr.dist, dual(tr.hv, tr.hv, 1.0) / tr.dist);
    tr.extent = sqrt(max(tr.xy * tr.xy - spread, vec2<f32>(1e-4)));
    tr.opacity = sigmoid(logit);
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
