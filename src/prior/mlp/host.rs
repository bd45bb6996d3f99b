//! The CPU arm of the decoder MLP: blocked single-threaded GEMM (the `gemm` crate) on row blocks of the samples in parallel,
//! softplus from the vectorised loop of [`crate::prior::softplus::host`], and the backward's weight gradients as
//! per-block partial products summed in block order (deterministic whatever the thread count).

use rayon::prelude::*;

use crate::prior::host_gemm::{product, Operand, Threads};
use crate::prior::softplus::host::{backward_into, forward_into};

/// Rows (samples) per task.
const ROWS: usize = 1024;

/// The row blocks already run in parallel, so each product stays on its task's thread: a threaded product inside
/// them oversubscribed the cores (matrixmultiply's own pool spun while it waited).
const ONE: Threads = Threads::One;

/// Sizes and the equalised-learning-rate gains of one call.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MlpShape {
    /// Samples M.
    pub m: usize,
    /// Input features C.
    pub c: usize,
    /// Hidden units H.
    pub h: usize,
    /// Outputs K.
    pub k: usize,
    /// Run-time gains: first layer weight and bias, second layer weight and bias.
    pub gains: [f32; 4],
}

/// The four parameters with their gains applied: W0 [H, C], b0 \[H\], W1 [K, H], b1 \[K\].
pub struct Scaled {
    w0: Vec<f32>,
    b0: Vec<f32>,
    w1: Vec<f32>,
    b1: Vec<f32>,
}

impl Scaled {
    /// Applies the gains.
    pub fn new(w0: &[f32], b0: &[f32], w1: &[f32], b1: &[f32], s: &MlpShape) -> Self {
        let scale = |v: &[f32], g: f32| v.iter().map(|x| x * g).collect();
        Self {
            w0: scale(w0, s.gains[0]),
            b0: scale(b0, s.gains[1]),
            w1: scale(w1, s.gains[2]),
            b1: scale(b1, s.gains[3]),
        }
    }
}

/// The pre-activation x·W0ᵀ + b0 of `rows` samples.
fn pre_activation(x: &[f32], p: &Scaled, s: &MlpShape, rows: usize) -> Vec<f32> {
    let mut pre = vec![0.0f32; rows * s.h];
    for row in pre.chunks_exact_mut(s.h) {
        row.copy_from_slice(&p.b0);
    }
    product(rows, s.h, s.c, Operand::row_major(x, s.c), Operand::transposed(&p.w0, s.c), &mut pre, true, ONE);
    pre
}

/// y [M, K] = softplus(x·W0ᵀ + b0)·W1ᵀ + b1.
pub fn forward(x: &[f32], p: &Scaled, s: &MlpShape) -> Vec<f32> {
    let mut y = vec![0.0f32; s.m * s.k];
    y.par_chunks_mut(ROWS * s.k).zip(x.par_chunks(ROWS * s.c)).for_each(|(yb, xb)| {
        let rows = xb.len() / s.c.max(1);
        let pre = pre_activation(xb, p, s, rows);
        let mut hidden = vec![0.0f32; pre.len()];
        forward_into(&mut hidden, &pre);
        output_layer(&hidden, p, s, yb);
    });
    y
}

/// [`forward`] that also returns what the backward needs: (y [M, K], pre-activation [M, H], hidden [M, H]).
pub fn forward_kept(x: &[f32], p: &Scaled, s: &MlpShape) -> [Vec<f32>; 3] {
    let (mut y, mut pre, mut hidden) = (vec![0.0f32; s.m * s.k], vec![0.0f32; s.m * s.h], vec![0.0f32; s.m * s.h]);
    y.par_chunks_mut(ROWS * s.k)
        .zip(pre.par_chunks_mut(ROWS * s.h))
        .zip(hidden.par_chunks_mut(ROWS * s.h))
        .zip(x.par_chunks(ROWS * s.c))
        .for_each(|(((yb, pb), hb), xb)| {
            let rows = xb.len() / s.c.max(1);
            pb.copy_from_slice(&pre_activation(xb, p, s, rows));
            forward_into(hb, pb);
            output_layer(hb, p, s, yb);
        });
    [y, pre, hidden]
}

/// yb = hidden·W1ᵀ + b1 for one block.
fn output_layer(hidden: &[f32], p: &Scaled, s: &MlpShape, yb: &mut [f32]) {
    let rows = yb.len() / s.k.max(1);
    for row in yb.chunks_exact_mut(s.k) {
        row.copy_from_slice(&p.b1);
    }
    product(rows, s.k, s.h, Operand::row_major(hidden, s.h), Operand::transposed(&p.w1, s.h), yb, true, ONE);
}

/// What [`forward_kept`] kept of one call: the pre-activation and the hidden layer, [M, H] each.
#[derive(Debug, Clone, Copy)]
pub struct Kept<'a> {
    /// x·W0ᵀ + b0.
    pub pre: &'a [f32],
    /// softplus of it.
    pub hidden: &'a [f32],
}

/// Gradients of [`forward`] for the output gradient gy [M, K]: (dx, dW0, db0, dW1, db1), with respect to the
/// stored (unscaled) parameters, from the forward's kept hidden layer.
pub fn backward(x: &[f32], p: &Scaled, kept: Kept<'_>, gy: &[f32], s: &MlpShape) -> [Vec<f32>; 5] {
    let blocks: Vec<(usize, usize)> = (0..s.m).step_by(ROWS).map(|r0| (r0, (r0 + ROWS).min(s.m))).collect();
    let parts: Vec<(Vec<f32>, [Vec<f32>; 4])> = blocks
        .par_iter()
        .map(|&(r0, r1)| {
            let rows = r1 - r0;
            let (xb, gb) = (&x[r0 * s.c..r1 * s.c], &gy[r0 * s.k..r1 * s.k]);
            let (pre, hidden) = (&kept.pre[r0 * s.h..r1 * s.h], &kept.hidden[r0 * s.h..r1 * s.h]);
            let mut dw1 = vec![0.0f32; s.k * s.h];
            product(
                s.k,
                s.h,
                rows,
                Operand::transposed(gb, s.k),
                Operand::row_major(hidden, s.h),
                &mut dw1,
                false,
                ONE,
            );
            let db1 = column_sums(gb, s.k);
            let mut dh = vec![0.0f32; rows * s.h];
            product(rows, s.h, s.k, Operand::row_major(gb, s.k), Operand::row_major(&p.w1, s.h), &mut dh, false, ONE);
            let mut dpre = vec![0.0f32; rows * s.h];
            backward_into(&mut dpre, pre, &dh);
            let mut dw0 = vec![0.0f32; s.h * s.c];
            product(s.h, s.c, rows, Operand::transposed(&dpre, s.h), Operand::row_major(xb, s.c), &mut dw0, false, ONE);
            let db0 = column_sums(&dpre, s.h);
            let mut dx = vec![0.0f32; rows * s.c];
            product(
                rows,
                s.c,
                s.h,
                Operand::row_major(&dpre, s.h),
                Operand::row_major(&p.w0, s.c),
                &mut dx,
                false,
                ONE,
            );
            (dx, [dw0, db0, dw1, db1])
        })
        .collect();
    let dx: Vec<f32> = parts.iter().flat_map(|(dx, _)| dx.iter().copied()).collect();
    let sum = |i: usize, len: usize, gain: f32| -> Vec<f32> {
        let mut acc = vec![0.0f32; len];
        for (_, g) in &parts {
            for (a, v) in acc.iter_mut().zip(&g[i]) {
                *a += v;
            }
        }
        acc.iter().map(|v| v * gain).collect()
    };
    let g = s.gains;
    [dx, sum(0, s.h * s.c, g[0]), sum(1, s.h, g[1]), sum(2, s.k * s.h, g[2]), sum(3, s.k, g[3])]
}

/// Σ over rows of a row-major [rows, n] block.
fn column_sums(v: &[f32], n: usize) -> Vec<f32> {
    let mut acc = vec![0.0f32; n];
    for row in v.chunks_exact(n) {
        for (a, x) in acc.iter_mut().zip(row) {
            *a += x;
        }
    }
    acc
}
