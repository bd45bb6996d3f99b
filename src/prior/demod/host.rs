//! The CPU arm of [`super::demodulation`]: d[n, o] = 1/√(Σ_i s[n, i]²·Σ_k W[o, i, k]² + 1e-8) and its gradients,
//! written as plain loops in a fixed order (the sizes are a layer's channels, a few thousand values).

/// Sizes of one call: styles [N, C_in], weight [C_out, C_in, taps].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DemodShape {
    /// Batch N.
    pub n: usize,
    /// Input channels C_in.
    pub cin: usize,
    /// Output channels C_out.
    pub cout: usize,
    /// Kernel taps k·k.
    pub taps: usize,
}

/// The offset under the square root, StyleGAN2's 1e-8.
const EPS: f32 = 1e-8;

/// Σ_k W[o, i, k]² → [C_out, C_in].
fn weight_squares(weight: &[f32], s: DemodShape) -> Vec<f32> {
    weight.chunks_exact(s.taps.max(1)).map(|taps| taps.iter().map(|v| v * v).sum()).collect()
}

/// Σ_i s[n, i]²·wsq[o, i] for every (n, o) → [N, C_out].
fn modulated_norms(styles: &[f32], wsq: &[f32], s: DemodShape) -> Vec<f32> {
    let mut q = Vec::with_capacity(s.n * s.cout);
    for style in styles.chunks_exact(s.cin) {
        for row in wsq.chunks_exact(s.cin) {
            q.push(style.iter().zip(row).map(|(a, w)| a * a * w).sum::<f32>());
        }
    }
    q
}

/// styles [N, C_in], weight [C_out, C_in, taps] → coefficients [N, C_out].
pub fn forward(styles: &[f32], weight: &[f32], s: DemodShape) -> Vec<f32> {
    let wsq = weight_squares(weight, s);
    modulated_norms(styles, &wsq, s).into_iter().map(|q| 1.0 / (q + EPS).sqrt()).collect()
}

/// Gradients (d styles [N, C_in], d weight [C_out, C_in, taps]) for the coefficients' gradient g [N, C_out].
///
/// With d = (q + ε)^(−1/2): dq = −½·g·d³, d s[n, i] = 2·s[n, i]·Σ_o dq[n, o]·wsq[o, i],
/// d W[o, i, k] = 2·W[o, i, k]·Σ_n dq[n, o]·s[n, i]².
pub fn backward(styles: &[f32], weight: &[f32], g: &[f32], s: DemodShape) -> (Vec<f32>, Vec<f32>) {
    let wsq = weight_squares(weight, s);
    let q = modulated_norms(styles, &wsq, s);
    let dq: Vec<f32> = q
        .iter()
        .zip(g)
        .map(|(q, g)| {
            let d = 1.0 / (q + EPS).sqrt();
            -0.5 * g * d * d * d
        })
        .collect();
    let mut d_styles = vec![0.0f32; s.n * s.cin];
    let mut d_wsq = vec![0.0f32; s.cout * s.cin];
    for ((style, dst), dq_n) in
        styles.chunks_exact(s.cin).zip(d_styles.chunks_exact_mut(s.cin)).zip(dq.chunks_exact(s.cout))
    {
        for ((row, d_row), &dq_o) in wsq.chunks_exact(s.cin).zip(d_wsq.chunks_exact_mut(s.cin)).zip(dq_n) {
            for (((d, w), a), dw) in dst.iter_mut().zip(row).zip(style).zip(d_row.iter_mut()) {
                *d += dq_o * w;
                *dw += dq_o * a * a;
            }
        }
        for (d, a) in dst.iter_mut().zip(style) {
            *d *= 2.0 * a;
        }
    }
    let d_weight = weight
        .chunks_exact(s.taps.max(1))
        .zip(&d_wsq)
        .flat_map(|(taps, dw)| taps.iter().map(move |w| 2.0 * w * dw))
        .collect();
    (d_styles, d_weight)
}
