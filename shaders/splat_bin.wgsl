// The 3D splats' side of the shared emit pass (splat_emit_intersections.wgsl), prepended to it after
// splat_params.wgsl and splat_common.wgsl: where a projected splat keeps its sort depth and opacity, and the exact
// ellipse–tile test that splat_project_forward.wgsl counted tiles with.

fn splat_depth_bits(i: u32) -> u32 {
    return bitcast<u32>(projected[i * PROJ_STRIDE + 9u]);
}

fn splat_opacity(i: u32) -> f32 {
    return projected[i * PROJ_STRIDE + 5u];
}

fn reaches_tile(i: u32, tx: u32, ty: u32, limit: f32) -> bool {
    let base = i * PROJ_STRIDE;
    let xy = vec2<f32>(projected[base], projected[base + 1u]);
    let conic = vec3<f32>(projected[base + 2u], projected[base + 3u], projected[base + 4u]);
    return !(min_power_over_tile(xy, conic, tx, ty) > limit);
}
