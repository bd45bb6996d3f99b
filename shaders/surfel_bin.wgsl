// The surfels' side of the shared emit pass (splat_emit_intersections.wgsl), prepended to it after
// splat_params.wgsl, splat_common.wgsl, surfel_params.wgsl and surfel_common.wgsl: where a projected surfel keeps
// its sort depth (H_w.z) and opacity, and the tile test surfel_project_forward.wgsl counted tiles with.

fn splat_depth_bits(i: u32) -> u32 {
    return bitcast<u32>(projected[i * SURFEL_STRIDE + 8u]);
}

fn splat_opacity(i: u32) -> f32 {
    return projected[i * SURFEL_STRIDE + 11u];
}

fn reaches_tile(i: u32, tx: u32, ty: u32, limit: f32) -> bool {
    let base = i * SURFEL_STRIDE;
    let xy = vec2<f32>(projected[base + 9u], projected[base + 10u]);
    let bbox = vec4<f32>(projected[base + 18u], projected[base + 19u], projected[base + 20u], projected[base + 21u]);
    return surfel_reaches_tile(xy, bbox, limit, tx, ty);
}
