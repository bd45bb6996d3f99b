//! Bilinear resizing with `align_corners = false`, with and without PyTorch's antialiasing, as two matrix products.
//!
//! PyTorch's antialiased bilinear resize weights input pixel j for output pixel i by the triangle
//! max(0, 1 − |j + 0.5 − centre|·s⁻¹) with centre = scale·(i + 0.5), scale = in/out and s = max(scale, 1), over the
//! support [centre − s, centre + s), renormalised; for up-sampling it is the ordinary bilinear resize (with edge
//! clamping). Either way the resize is separable and linear, so it is `A_h · X · A_wᵀ` with small host-built
//! matrices: differentiable on every backend through matmul, no custom kernel needed.

use burn::prelude::*;
use burn::tensor::TensorData;

/// The [out, in] interpolation matrix of one axis.
pub fn resize_matrix(input: usize, output: usize, antialias: bool) -> Vec<f32> {
    let scale = input as f64 / output as f64;
    let mut m = vec![0.0f32; output * input];
    for i in 0..output {
        let row = &mut m[i * input..(i + 1) * input];
        if antialias && scale > 1.0 {
            antialiased_row(row, i, scale);
        } else {
            bilinear_row(row, i, scale, input);
        }
    }
    m
}

fn antialiased_row(row: &mut [f32], i: usize, scale: f64) {
    let input = row.len() as i64;
    let centre = scale * (i as f64 + 0.5);
    let support = scale;
    let lo = ((centre - support + 0.5) as i64).max(0);
    let hi = ((centre + support + 0.5) as i64).min(input);
    let mut total = 0.0f64;
    let mut w = Vec::new();
    for j in lo..hi {
        let x = (j as f64 - centre + 0.5) / scale;
        let t = (1.0 - x.abs()).max(0.0);
        w.push(t);
        total += t;
    }
    for (k, j) in (lo..hi).enumerate() {
        row[j as usize] = if total > 0.0 { (w[k] / total) as f32 } else { 0.0 };
    }
}

fn bilinear_row(row: &mut [f32], i: usize, scale: f64, input: usize) {
    let src = (scale * (i as f64 + 0.5) - 0.5).max(0.0);
    let i0 = (src.floor() as usize).min(input - 1);
    let i1 = (i0 + 1).min(input - 1);
    let t = (src - i0 as f64) as f32;
    row[i0] += 1.0 - t;
    row[i1] += t;
}

/// Resizes x [N, C, H, W] to [N, C, out_h, out_w].
pub fn resize_bilinear(x: Tensor<4>, out_h: usize, out_w: usize, antialias: bool) -> Tensor<4> {
    let [n, c, h, w] = x.dims();
    if h == out_h && w == out_w {
        return x;
    }
    let device = x.device();
    let aw = Tensor::<2>::from_data(TensorData::new(resize_matrix(w, out_w, antialias), [out_w, w]), &device);
    let ah = Tensor::<2>::from_data(TensorData::new(resize_matrix(h, out_h, antialias), [out_h, h]), &device);
    let y = x.reshape([n * c * h, w]).matmul(aw.transpose());
    let y = y.reshape([n * c, h, out_w]).swap_dims(1, 2).reshape([n * c * out_w, h]);
    let y = y.matmul(ah.transpose());
    y.reshape([n * c, out_w, out_h]).swap_dims(1, 2).reshape([n, c, out_h, out_w])
}
