// The parameter blocks of the splat passes, prepended to every pass that binds `cam` or `info`. Their Rust mirrors
// are `CamParams` and `SplatInfo` in src/splat/gpu/uniforms.rs; a unit test checks that both sides declare the same
// fields in the same order.

// The camera and the options the maths reads.
struct CamParams {
    // World-to-camera rotation, row-major.
    r00: f32, r01: f32, r02: f32,
    r10: f32, r11: f32, r12: f32,
    r20: f32, r21: f32, r22: f32,
    // World-to-camera translation.
    tx: f32, ty: f32, tz: f32,
    // Intrinsics in pixels.
    fx: f32, fy: f32, cx: f32, cy: f32,
    // Camera centre in world space.
    center_x: f32, center_y: f32, center_z: f32,
    near: f32,
    far: f32,
    eps2d: f32,
    max_alpha: f32,
    // Half-width of the smooth alpha cut-off band (0 = hard cut-off).
    smooth_cutoff: f32,
}

// Sizes and switches of one render.
struct SplatInfo {
    n: u32,               // splats (N)
    sh_coeffs: u32,       // SH coefficients per channel in the input (K)
    sh_active: u32,       // SH bases evaluated
    intersections: u32,   // tile intersections (M)
    width: u32,
    height: u32,
    tiles_x: u32,         // tiles per row
    tiles_y: u32,         // tiles per column
    radius_rule: u32,     // 0 INRIA 3σ, 1 gsplat opacity-aware
    stop_rule: u32,       // 0 stop when T < 1e-4, 1 when T ≤ 1e-4
    antialiased: u32,
    sort_size: u32,       // keys the sort runs over (P, a power of two ≥ M)
}
