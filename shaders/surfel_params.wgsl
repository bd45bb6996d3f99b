// The surfel passes' own parameter block, prepended after splat_params.wgsl (whose CamParams and SplatInfo the
// surfel passes share with the 3D ones). Its Rust mirror is `SurfelInfo` in src/splat/surfel/gpu/uniforms.rs; a
// unit test checks that both sides declare the same fields in the same order.

struct SurfelInfo {
    distortion: u32,    // 0 SurFhead's mapped depth, 1 gsplat's
    jacobians: u32,     // 1 when the Jacobian buffer holds N row-major 3×3 matrices, 0 for identities
    radius_rule: u32,   // 0 SurFhead 3·ceil(extent), 1 gsplat ceil(3.33·extent)
    dist_near: f32,     // n of the mapped depth
    dist_far: f32,      // f of the mapped depth
}
