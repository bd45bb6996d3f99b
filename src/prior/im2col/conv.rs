//! The generator's dense convolutions written on [`super::im2col`] columns: the weight matrix times the columns
//! ([`crate::prior::colprod`]), the same sum as the burn convolution it replaces (cross-correlation with zero
//! padding), in another order.

use burn::prelude::*;

use super::im2col;
use crate::prior::colprod::column_product;

/// Dense cross-correlation: x [N, C_in, H, W], weight [C_out, C_in, k, k] over columns with `pad` and input
/// spacing `stride` → [N, C_out, OH, OW].
pub fn dense(x: Tensor<4>, weight: Tensor<4>, pad: usize, stride: usize) -> Tensor<4> {
    let [n, cin, h, w] = x.dims();
    let [cout, _, k, _] = weight.dims();
    let (oh, ow) = out_size(h, w, k, pad, stride);
    let matrix = weight.reshape([cout, cin * k * k]);
    let columns = if k == 1 && pad == 0 && stride == 1 {
        x.reshape([n, cin, h * w])
    } else {
        im2col(x, k, pad, stride).reshape([n, cin * k * k, oh * ow])
    };
    column_product(matrix, columns).reshape([n, cout, oh, ow])
}

/// Output side of a k-window over a side-`h` input with `stride − 1` inserted zeros and `pad` padding.
fn out_size(h: usize, w: usize, k: usize, pad: usize, stride: usize) -> (usize, usize) {
    let side = |s: usize| ((s.max(1) - 1) * stride + 1 + 2 * pad + 1).saturating_sub(k);
    (side(h), side(w))
}

/// Values of the column tensor of x [N, C, H, W] for a k-window (what [`super::use_columns`] bounds).
pub fn columns_of(x: &Tensor<4>, k: usize, pad: usize, stride: usize) -> usize {
    let [n, c, h, w] = x.dims();
    let (oh, ow) = out_size(h, w, k, pad, stride);
    n * c * k * k * oh * ow
}
