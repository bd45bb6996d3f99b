//! The CPU arm of the modulated-convolution epilogue: one pass per (sample, channel) plane forward, one backward
//! that also forms the plane's sums for the demodulation, noise-strength and bias gradients; the per-plane sums are
//! added in plane order, so the result does not depend on the thread count.

use rayon::prelude::*;

/// √2, the gain after the leaky ReLU.
const GAIN: f32 = std::f32::consts::SQRT_2;
/// The leaky ReLU's negative slope.
const SLOPE: f32 = 0.2;

/// Sizes of one call: x [N, C, H·W]; the noise image is shared by the batch when `noise_per_sample` is false.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EpilogueShape {
    /// Batch size.
    pub n: usize,
    /// Channels.
    pub c: usize,
    /// Pixels per plane.
    pub hw: usize,
    /// Whether the noise holds one image per sample ([N, 1, H, W]) rather than one ([1, 1, H, W]).
    pub noise_per_sample: bool,
}

/// The inputs on the host.
pub struct EpilogueInputs<'a> {
    /// Convolution output [N, C, H·W].
    pub x: &'a [f32],
    /// Demodulation coefficients [N, C].
    pub demod: &'a [f32],
    /// Noise image(s) [N or 1, H·W].
    pub noise: &'a [f32],
    /// Noise strength (one value).
    pub strength: f32,
    /// Bias \[C\].
    pub bias: &'a [f32],
}

impl EpilogueInputs<'_> {
    fn noise_plane(&self, s: &EpilogueShape, n: usize) -> &[f32] {
        let i = if s.noise_per_sample { n } else { 0 };
        &self.noise[i * s.hw..(i + 1) * s.hw]
    }

    /// The pre-activation of element `i` of plane (n, c): x·d + noise·strength + bias, in the composed ops' order.
    #[inline(always)]
    fn pre(&self, x: f32, d: f32, noise: f32, b: f32) -> f32 {
        x * d + noise * self.strength + b
    }
}

/// lrelu(x·d + noise·strength + bias, 0.2)·√2 for every element.
pub fn forward(inp: &EpilogueInputs, s: &EpilogueShape) -> Vec<f32> {
    let mut out = vec![0.0f32; s.n * s.c * s.hw];
    out.par_chunks_mut(s.hw.max(1)).enumerate().for_each(|(plane, dst)| {
        let (n, c) = (plane / s.c, plane % s.c);
        let (d, b) = (inp.demod[plane], inp.bias[c]);
        let noise = inp.noise_plane(s, n);
        let x = &inp.x[plane * s.hw..(plane + 1) * s.hw];
        for ((o, &xv), &nz) in dst.iter_mut().zip(x).zip(noise) {
            let v = inp.pre(xv, d, nz, b);
            *o = if v < 0.0 { v * SLOPE } else { v } * GAIN;
        }
    });
    out
}

/// Gradients for the output gradient g [N, C, H·W]: (d x, d demod [N, C], d strength, d bias \[C\]).
pub fn backward(inp: &EpilogueInputs, g: &[f32], s: &EpilogueShape) -> (Vec<f32>, Vec<f32>, f32, Vec<f32>) {
    let mut dx = vec![0.0f32; s.n * s.c * s.hw];
    // Per plane: (Σ g'·x, Σ g'·noise, Σ g') with g' the gradient before the bias.
    let sums: Vec<[f32; 3]> = dx
        .par_chunks_mut(s.hw.max(1))
        .enumerate()
        .map(|(plane, dst)| {
            let (n, c) = (plane / s.c, plane % s.c);
            let (d, b) = (inp.demod[plane], inp.bias[c]);
            let noise = inp.noise_plane(s, n);
            let x = &inp.x[plane * s.hw..(plane + 1) * s.hw];
            let gp = &g[plane * s.hw..(plane + 1) * s.hw];
            let mut acc = [0.0f32; 3];
            for (((o, &xv), &nz), &gv) in dst.iter_mut().zip(x).zip(noise).zip(gp) {
                let v = inp.pre(xv, d, nz, b);
                let gpre = if v < 0.0 { gv * GAIN * SLOPE } else { gv * GAIN };
                *o = gpre * d;
                acc[0] += gpre * xv;
                acc[1] += gpre * nz;
                acc[2] += gpre;
            }
            acc
        })
        .collect();
    let demod: Vec<f32> = sums.iter().map(|a| a[0]).collect();
    let strength = sums.iter().map(|a| a[1]).sum();
    let mut bias = vec![0.0f32; s.c];
    for (plane, a) in sums.iter().enumerate() {
        bias[plane % s.c] += a[2];
    }
    (dx, demod, strength, bias)
}
