//! The weight-matrix × columns product of the column convolutions ([`super::im2col::conv`]) as one differentiable
//! op on the CPU backends.
//!
//! burn's autodiff differentiates a matrix product through products with transposed views (G·Bᵀ and Aᵀ·G). For
//! the shapes of a convolution over columns (a small weight matrix, columns thousands of pixels wide) burn-flex
//! runs those 8–15× slower than the forward, which made the generator's backward several times its forward. This
//! op's backward ([`host`]) is two GEMMs as fast as the forward. The matrix is shared by the batch, so its gradient
//! sums over it. The wgpu arm is the host path, kept so the op is defined everywhere; the layers use the column
//! convolutions on the CPU backends only.

// burn-ndarray is deprecated upstream; the design keeps it selectable, so its backend is named here on purpose.
#![allow(deprecated)]

pub mod host;

use burn::backend::autodiff::{
    checkpoint::{base::Checkpointer, strategy::CheckpointStrategy},
    grads::Gradients,
    ops::{Backward, Ops, OpsKind},
    Autodiff,
};
use burn::backend::{backend_extension, tensor::FloatTensor, Dispatch, TensorMetadata};
use burn::prelude::*;

pub use host::ProductDims;

use super::host_op::{constant_output, read_host, write_host};

/// The column-product op on every backend.
#[allow(deprecated)]
#[backend_extension(Cube, Flex, NdArray, Autodiff)]
pub trait ColumnProductOps: burn::backend::Backend {
    /// matrix [M, K] · columns [N, K, P] → [N, M, P].
    fn column_product(matrix: FloatTensor<Self>, columns: FloatTensor<Self>) -> FloatTensor<Self>;
    /// (d matrix, d columns) for the product's gradient [N, M, P].
    fn column_product_backward(
        matrix: FloatTensor<Self>,
        columns: FloatTensor<Self>,
        grad: FloatTensor<Self>,
    ) -> (FloatTensor<Self>, FloatTensor<Self>);
}

/// matrix [M, K] · columns [N, K, P] → [N, M, P], the same matrix for every batch entry.
pub fn column_product(matrix: Tensor<2>, columns: Tensor<3>) -> Tensor<3> {
    Tensor::from_dispatch(Dispatch::column_product(matrix.into_dispatch(), columns.into_dispatch()))
}

fn dims_of(matrix: &[usize], columns: &[usize]) -> ProductDims {
    assert_eq!(matrix.len(), 2, "column product matrix must be [M, K]");
    assert_eq!(columns.len(), 3, "column product columns must be [N, K, P]");
    assert_eq!(matrix[1], columns[1], "column product inner sizes differ");
    ProductDims { n: columns[0], m: matrix[0], k: matrix[1], p: columns[2] }
}

fn host_forward<B: burn::backend::Backend>(matrix: FloatTensor<B>, columns: FloatTensor<B>) -> FloatTensor<B> {
    let device = matrix.device();
    let (ms, md) = read_host::<B>(matrix);
    let (cs, cd) = read_host::<B>(columns);
    let d = dims_of(&ms, &cs);
    write_host::<B>(host::forward(&md, &cd, d), vec![d.n, d.m, d.p], &device)
}

fn host_backward<B: burn::backend::Backend>(
    matrix: FloatTensor<B>,
    columns: FloatTensor<B>,
    grad: FloatTensor<B>,
) -> (FloatTensor<B>, FloatTensor<B>) {
    let device = matrix.device();
    let (ms, md) = read_host::<B>(matrix);
    let (cs, cd) = read_host::<B>(columns);
    let (_, gd) = read_host::<B>(grad);
    let (dm, dc) = host::backward(&md, &cd, &gd, dims_of(&ms, &cs));
    (write_host::<B>(dm, ms, &device), write_host::<B>(dc, cs, &device))
}

/// The host arm of the op on a backend.
macro_rules! host_arm {
    ($backend:ty) => {
        impl ColumnProductOps for $backend {
            fn column_product(matrix: FloatTensor<Self>, columns: FloatTensor<Self>) -> FloatTensor<Self> {
                host_forward::<Self>(matrix, columns)
            }
            fn column_product_backward(
                matrix: FloatTensor<Self>,
                columns: FloatTensor<Self>,
                grad: FloatTensor<Self>,
            ) -> (FloatTensor<Self>, FloatTensor<Self>) {
                host_backward::<Self>(matrix, columns, grad)
            }
        }
    };
}

host_arm!(burn::backend::Flex);
host_arm!(burn::backend::NdArray);
host_arm!(burn::backend::wgpu::CubeBackend);

impl<B: ColumnProductOps, C: CheckpointStrategy> ColumnProductOps for Autodiff<B, C> {
    fn column_product(matrix: FloatTensor<Self>, columns: FloatTensor<Self>) -> FloatTensor<Self> {
        #[derive(Debug)]
        struct ColumnProductBackward;
        impl<B: ColumnProductOps> Backward<B, 2> for ColumnProductBackward {
            type State = (FloatTensor<B>, FloatTensor<B>);
            fn backward(self, ops: Ops<Self::State, 2>, grads: &mut Gradients, _c: &mut Checkpointer) {
                let [node_matrix, node_columns] = ops.parents;
                let grad = grads.consume::<B>(&ops.node);
                let (matrix, columns) = ops.state;
                let (dm, dc) = B::column_product_backward(matrix, columns, grad);
                if let Some(node) = node_matrix {
                    grads.register::<B>(node.id, dm);
                }
                if let Some(node) = node_columns {
                    grads.register::<B>(node.id, dc);
                }
            }
        }
        let (matrix, gm) = matrix.into_parts();
        let (columns, gc) = columns.into_parts();
        match ColumnProductBackward.prepare::<C>([gm, gc]).compute_bound().stateful() {
            OpsKind::Tracked(prep) => {
                let out = B::column_product(matrix.clone(), columns.clone());
                prep.finish((matrix, columns), out)
            }
            OpsKind::UnTracked(prep) => prep.finish(B::column_product(matrix, columns)),
        }
    }

    fn column_product_backward(
        matrix: FloatTensor<Self>,
        columns: FloatTensor<Self>,
        grad: FloatTensor<Self>,
    ) -> (FloatTensor<Self>, FloatTensor<Self>) {
        // Second-order gradients are not supported: the results are constants of the graph.
        let (m, gm) = matrix.into_parts();
        let (c, gc) = columns.into_parts();
        let (g, _) = grad.into_parts();
        let (dm, dc) = B::column_product_backward(m, c, g);
        (constant_output::<B, C>(gm, dm), constant_output::<B, C>(gc, dc))
    }
}
