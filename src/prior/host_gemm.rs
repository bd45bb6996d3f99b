//! Strided f32 matrix products on host slices for the generator's CPU ops (the decoder MLP, the column product):
//! one wrapper over the `gemm` crate, with the operands' layouts named and the threading chosen by the caller.

/// A matrix operand: values with a row stride and a column stride.
#[derive(Clone, Copy)]
pub(crate) struct Operand<'a> {
    values: &'a [f32],
    row: isize,
    col: isize,
}

impl<'a> Operand<'a> {
    /// A row-major matrix with `cols` columns.
    pub(crate) fn row_major(values: &'a [f32], cols: usize) -> Self {
        Self { values, row: cols as isize, col: 1 }
    }

    /// The transpose of a row-major matrix with `cols` columns.
    pub(crate) fn transposed(values: &'a [f32], cols: usize) -> Self {
        Self { values, row: 1, col: cols as isize }
    }
}

/// Who runs a product's threads.
#[derive(Clone, Copy, PartialEq, Eq)]
pub(crate) enum Threads {
    /// The calling thread only (the caller already runs in parallel tasks).
    One,
    /// rayon's pool for products of at least [`PARALLEL_WORK`] multiply-adds, as burn-flex decides for its own.
    Auto,
}

/// Work (multiply-adds) from which [`Threads::Auto`] uses the pool.
const PARALLEL_WORK: usize = 192 * 192 * 192;

/// dst [rows, cols] (row-major) = lhs [rows, inner] · rhs [inner, cols], plus dst when `accumulate`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn product(
    rows: usize,
    cols: usize,
    inner: usize,
    lhs: Operand,
    rhs: Operand,
    dst: &mut [f32],
    accumulate: bool,
    threads: Threads,
) {
    assert!(dst.len() >= rows * cols, "product destination too small");
    if rows == 0 || cols == 0 {
        return;
    }
    let parallelism = if threads == Threads::Auto && rows * cols * inner >= PARALLEL_WORK {
        gemm::Parallelism::Rayon(0)
    } else {
        gemm::Parallelism::None
    };
    // SAFETY: the operands hold the rows × inner and inner × cols values their strides address (the callers pass
    // whole matrices of those sizes), and dst is a separate row-major rows × cols buffer.
    unsafe {
        gemm::gemm(
            rows,
            cols,
            inner,
            dst.as_mut_ptr(),
            1,
            cols as isize,
            accumulate,
            lhs.values.as_ptr(),
            lhs.col,
            lhs.row,
            rhs.values.as_ptr(),
            rhs.col,
            rhs.row,
            1.0,
            1.0,
            false,
            false,
            false,
            parallelism,
        );
    }
}
