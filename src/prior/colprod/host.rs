//! The CPU arm of [`super::column_product`]: three GEMMs (the `gemm` crate), each with operands laid out so that
//! its packing reads memory in order. The weight gradient is computed transposed, (columns · Gᵀ), and transposed
//! back: the direct G · columnsᵀ packs a matrix strided by the pixel count and ran 8–15× slower (2.3 against
//! 0.24 ms for 32 × 576 × 1024). The batch's weight gradients are summed in batch order, so results do not depend
//! on the thread count.

use crate::prior::host_gemm::{product, Operand, Threads};

/// Sizes of one call: matrix [M, K], columns [N, K, P], product [N, M, P].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ProductDims {
    /// Batch N.
    pub n: usize,
    /// Rows of the matrix (output channels) M.
    pub m: usize,
    /// Inner size (input channels × window) K.
    pub k: usize,
    /// Columns (output pixels) P.
    pub p: usize,
}

/// matrix [M, K] · columns [N, K, P] → [N, M, P].
pub fn forward(matrix: &[f32], columns: &[f32], d: ProductDims) -> Vec<f32> {
    let mut out = vec![0.0f32; d.n * d.m * d.p];
    if d.k == 0 {
        return out;
    }
    for (dst, cols) in out.chunks_exact_mut((d.m * d.p).max(1)).zip(columns.chunks_exact(d.k * d.p)) {
        product(
            d.m,
            d.p,
            d.k,
            Operand::row_major(matrix, d.k),
            Operand::row_major(cols, d.p),
            dst,
            false,
            Threads::Auto,
        );
    }
    out
}

/// Gradients for the product's gradient g [N, M, P]: (d matrix [M, K], d columns [N, K, P]). The two are
/// independent GEMMs and run side by side (`rayon::join`): below the size where one GEMM splits over the pool,
/// that is the only parallelism a layer's backward has.
pub fn backward(matrix: &[f32], columns: &[f32], g: &[f32], d: ProductDims) -> (Vec<f32>, Vec<f32>) {
    if d.k * d.p * d.m == 0 {
        return (vec![0.0; d.m * d.k], vec![0.0f32; d.n * d.k * d.p]);
    }
    let (d_matrix_t, d_columns) = rayon::join(|| matrix_gradient_t(columns, g, d), || column_gradient(matrix, g, d));
    let mut d_matrix = vec![0.0f32; d.m * d.k];
    for (i, row) in d_matrix_t.chunks_exact(d.m).enumerate() {
        for (j, v) in row.iter().enumerate() {
            d_matrix[j * d.k + i] = *v;
        }
    }
    (d_matrix, d_columns)
}

/// d columns = matrixᵀ · g for every batch entry.
fn column_gradient(matrix: &[f32], g: &[f32], d: ProductDims) -> Vec<f32> {
    let mut d_columns = vec![0.0f32; d.n * d.k * d.p];
    for (dst, gb) in d_columns.chunks_exact_mut(d.k * d.p).zip(g.chunks_exact(d.m * d.p)) {
        product(
            d.k,
            d.p,
            d.m,
            Operand::transposed(matrix, d.k),
            Operand::row_major(gb, d.p),
            dst,
            false,
            Threads::Auto,
        );
    }
    d_columns
}

/// (d matrix)ᵀ = Σ_b columns_b · g_bᵀ, summed in batch order.
fn matrix_gradient_t(columns: &[f32], g: &[f32], d: ProductDims) -> Vec<f32> {
    let mut d_matrix_t = vec![0.0f32; d.k * d.m];
    for (b, (cols, gb)) in columns.chunks_exact(d.k * d.p).zip(g.chunks_exact(d.m * d.p)).enumerate() {
        let (lhs, rhs) = (Operand::row_major(cols, d.p), Operand::transposed(gb, d.p));
        product(d.k, d.m, d.p, lhs, rhs, &mut d_matrix_t, b > 0, Threads::Auto);
    }
    d_matrix_t
}
