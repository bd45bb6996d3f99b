//! Helpers of the generator's custom ops on the CPU backends: read a backend tensor to a host `Vec`, upload one
//! back, and wrap a result as an autodiff constant (second-order gradients are not supported by these ops).

use burn::backend::autodiff::{
    checkpoint::{base::Checkpointer, strategy::CheckpointStrategy},
    grads::Gradients,
    ops::{Backward, Ops, OpsKind},
    Autodiff,
};
use burn::backend::{tensor::FloatTensor, TensorMetadata};
use burn::tensor::TensorData;

/// Reads a backend tensor to the host as f32.
pub(crate) fn read_host<B: burn::backend::Backend>(t: FloatTensor<B>) -> (Vec<usize>, Vec<f32>) {
    let shape = t.shape().to_vec();
    let data = burn::tensor::try_read_sync(B::float_into_data(t))
        .expect("synchronous read-back is supported on native platforms")
        .expect("tensor read-back failed");
    (shape, data.convert::<f32>().try_into_vec::<f32>().expect("f32 data"))
}

/// Uploads host f32 values as a backend tensor.
pub(crate) fn write_host<B: burn::backend::Backend>(
    data: Vec<f32>,
    shape: Vec<usize>,
    device: &burn::backend::tensor::Device<B>,
) -> FloatTensor<B> {
    B::float_from_data(TensorData::new(data, shape), device)
}

/// Wraps a primitive as an autodiff tensor whose backward propagates nothing.
pub(crate) fn constant_output<B: burn::backend::Backend, C: CheckpointStrategy>(
    guard: burn::backend::autodiff::ops::NodeGuard,
    out: FloatTensor<B>,
) -> FloatTensor<Autodiff<B, C>> {
    #[derive(Debug)]
    struct NoBackward;
    impl<B: burn::backend::Backend> Backward<B, 1> for NoBackward {
        type State = ();
        fn backward(self, _ops: Ops<Self::State, 1>, _grads: &mut Gradients, _c: &mut Checkpointer) {}
    }
    match NoBackward.prepare::<C>([guard]).compute_bound().stateful() {
        OpsKind::Tracked(prep) => prep.finish((), out),
        OpsKind::UnTracked(prep) => prep.finish(out),
    }
}
