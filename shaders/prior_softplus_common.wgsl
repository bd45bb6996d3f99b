// Shared helpers of the softplus passes (prepended to each): the element count and softplus / sigmoid in the
// form of the host arm (src/prior/softplus/host.rs): e^{-|x|}, then log1p as 2 atanh(y / (2 + y)).

// Size of one call, bound as `info` (mirrored by `SoftplusInfo` in src/prior/softplus/gpu.rs).
struct SoftplusInfo {
    n: u32,
    pad0: u32,
    pad1: u32,
    pad2: u32,
}

fn thread_index(gid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return gid.x + gid.y * nwg.x * 256u;
}

// e^{a} for a <= 0, clamped at -87 like the host arm.
fn exp_nonpositive(a: f32) -> f32 {
    return exp(select(a, -87.0, a < -87.0));
}

// log(1 + y) for y in [0, 1].
fn log1p_unit(y: f32) -> f32 {
    let s = y / (2.0 + y);
    let s2 = s * s;
    let series = 1.0 + s2 * (1.0 / 3.0 + s2 * (1.0 / 5.0 + s2 * (1.0 / 7.0 + s2 * (1.0 / 9.0
        + s2 * (1.0 / 11.0 + s2 * (1.0 / 13.0 + s2 * (1.0 / 15.0)))))));
    return 2.0 * s * series;
}

fn softplus_one(x: f32) -> f32 {
    return select(0.0, x, x > 0.0) + log1p_unit(exp_nonpositive(-abs(x)));
}

fn sigmoid_one(x: f32) -> f32 {
    let e = exp_nonpositive(-abs(x));
    let inv = 1.0 / (1.0 + e);
    return select(e * inv, inv, x >= 0.0);
}
