//! The CPU arm of softplus: branch-free f32 code that the compiler vectorises, split over rayon in fixed chunks
//! (each element's arithmetic is independent of the split, so results are bitwise deterministic).
//!
//! e^{−|x|} uses a Cody–Waite reduction to r ∈ [−ln2/2, ln2/2] with a degree-7 Taylor polynomial (truncation below
//! 6e-9 relative) and builds 2^k from its bits; log1p(y) for y ∈ [0, 1] is 2·atanh(y/(2 + y)), an odd series in
//! s ≤ 1/3 to s¹⁵ (truncation below 2e-9). Arguments below −87 are clamped there, so e^{−|x|} never goes subnormal:
//! softplus(x) for x < −87 is 1.6e-38 instead of eˣ, an absolute difference below 2e-38. On x86-64 the same code
//! is also compiled for AVX2 and chosen at run time; it computes the same operations in wider registers (no fused
//! multiply–add), so both paths give the same bits.

use rayon::prelude::*;

/// Elements per rayon task.
const CHUNK: usize = 8192;

const LOG2E: f32 = std::f32::consts::LOG2_E;
const LN2_HI: f32 = 0.693_359_4;
const LN2_LO: f32 = -2.121_944_4e-4;
/// 1.5·2²³: adding it rounds an f32 of magnitude below 2²² to the nearest integer, kept in the low mantissa bits.
const ROUND_MAGIC: f32 = 12_582_912.0;

/// e^{a} for a ≤ 0 (clamped at −87).
#[inline(always)]
fn exp_nonpositive(a: f32) -> f32 {
    // A comparison rather than f32::max, so that NaN propagates.
    let a = if a < -87.0 { -87.0 } else { a };
    let shifted = a * LOG2E + ROUND_MAGIC;
    let k = shifted - ROUND_MAGIC;
    let ki = shifted.to_bits() as i32 - ROUND_MAGIC.to_bits() as i32;
    let r = a - k * LN2_HI - k * LN2_LO;
    let p = 1.0
        + r * (1.0
            + r * (0.5
                + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0 + r * (1.0 / 5040.0)))))));
    p * f32::from_bits(((ki + 127) << 23) as u32)
}

/// log(1 + y) for y ∈ [0, 1].
#[inline(always)]
fn log1p_unit(y: f32) -> f32 {
    let s = y / (2.0 + y);
    let s2 = s * s;
    let series = 1.0
        + s2 * (1.0 / 3.0
            + s2 * (1.0 / 5.0
                + s2 * (1.0 / 7.0 + s2 * (1.0 / 9.0 + s2 * (1.0 / 11.0 + s2 * (1.0 / 13.0 + s2 * (1.0 / 15.0)))))));
    2.0 * s * series
}

/// softplus of one value: max(x, 0) + log1p(e^{−|x|}).
#[inline(always)]
pub fn softplus_one(x: f32) -> f32 {
    let relu = if x > 0.0 { x } else { 0.0 };
    relu + log1p_unit(exp_nonpositive(-x.abs()))
}

/// σ(x) = 1 / (1 + e^{−x}), from e^{−|x|} so that it never overflows.
#[inline(always)]
pub fn sigmoid_one(x: f32) -> f32 {
    let e = exp_nonpositive(-x.abs());
    let inv = 1.0 / (1.0 + e);
    if x >= 0.0 {
        inv
    } else {
        e * inv
    }
}

#[inline(always)]
fn forward_slice(out: &mut [f32], x: &[f32]) {
    for (o, &v) in out.iter_mut().zip(x) {
        *o = softplus_one(v);
    }
}

#[inline(always)]
fn backward_slice(out: &mut [f32], x: &[f32], g: &[f32]) {
    for ((o, &v), &gv) in out.iter_mut().zip(x).zip(g) {
        *o = gv * sigmoid_one(v);
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn forward_slice_avx2(out: &mut [f32], x: &[f32]) {
    forward_slice(out, x);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn backward_slice_avx2(out: &mut [f32], x: &[f32], g: &[f32]) {
    backward_slice(out, x, g);
}

/// Whether the AVX2 build of the loops may run here.
fn has_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// softplus of every element of `x` into `out`, on this thread (the AVX2 loop where the CPU has it).
pub fn forward_into(out: &mut [f32], x: &[f32]) {
    #[cfg(target_arch = "x86_64")]
    if has_avx2() {
        // SAFETY: AVX2 was detected on this CPU.
        unsafe { forward_slice_avx2(out, x) };
        return;
    }
    forward_slice(out, x);
}

/// g·σ(x) for every element, on this thread.
pub fn backward_into(out: &mut [f32], x: &[f32], g: &[f32]) {
    #[cfg(target_arch = "x86_64")]
    if has_avx2() {
        // SAFETY: AVX2 was detected on this CPU.
        unsafe { backward_slice_avx2(out, x, g) };
        return;
    }
    backward_slice(out, x, g);
}

/// softplus of every element.
pub fn forward(x: &[f32]) -> Vec<f32> {
    let mut out = vec![0.0f32; x.len()];
    out.par_chunks_mut(CHUNK).zip(x.par_chunks(CHUNK)).for_each(|(o, x)| forward_into(o, x));
    out
}

/// grad · σ(x) for every element.
pub fn backward(x: &[f32], grad: &[f32]) -> Vec<f32> {
    assert_eq!(x.len(), grad.len(), "softplus backward: input and gradient sizes differ");
    let mut out = vec![0.0f32; x.len()];
    out.par_chunks_mut(CHUNK)
        .zip(x.par_chunks(CHUNK).zip(grad.par_chunks(CHUNK)))
        .for_each(|(o, (x, g))| backward_into(o, x, g));
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reference(x: f64) -> f64 {
        x.max(0.0) + (-x.abs()).exp().ln_1p()
    }

    fn grid() -> Vec<f32> {
        (-4000..=4000).map(|i| i as f32 * 0.0123).chain([0.0, -0.0, 1e-30, -1e-30, 60.0, -60.0, 86.0]).collect()
    }

    #[test]
    fn softplus_is_within_a_few_ulp_of_the_f64_formula() {
        let worst = grid()
            .iter()
            .map(|&x| ((softplus_one(x) as f64 - reference(x as f64)) / reference(x as f64)).abs())
            .fold(0.0, f64::max);
        assert!(worst < 4e-7, "worst relative error {worst:e}");
    }

    #[test]
    fn sigmoid_is_within_a_few_ulp_of_the_f64_formula() {
        let worst = grid()
            .iter()
            .map(|&x| {
                let r = 1.0 / (1.0 + (-(x as f64)).exp());
                ((sigmoid_one(x) as f64 - r) / r).abs()
            })
            .fold(0.0, f64::max);
        assert!(worst < 4e-7, "worst relative error {worst:e}");
    }

    #[test]
    fn the_wide_and_the_scalar_loops_give_the_same_bits() {
        let x = grid();
        let mut scalar = vec![0.0; x.len()];
        forward_slice(&mut scalar, &x);
        let wide = forward(&x);
        assert!(scalar.iter().zip(&wide).all(|(a, b)| a.to_bits() == b.to_bits()));
        let g: Vec<f32> = x.iter().map(|v| v.sin()).collect();
        let mut scalar = vec![0.0; x.len()];
        backward_slice(&mut scalar, &x, &g);
        let wide = backward(&x, &g);
        assert!(scalar.iter().zip(&wide).all(|(a, b)| a.to_bits() == b.to_bits()));
    }

    #[test]
    fn extreme_inputs_stay_finite_and_nan_propagates() {
        assert_eq!(softplus_one(1e30), 1e30);
        assert!(softplus_one(-1e30) >= 0.0 && softplus_one(-1e30) < 1e-37);
        assert_eq!(sigmoid_one(1e30), 1.0);
        assert!(sigmoid_one(-1e30) < 1e-37);
        assert!(softplus_one(f32::NAN).is_nan());
    }
}
