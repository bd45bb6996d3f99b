//! Helpers of the generator's custom ops on the CPU backends: read a backend tensor's values on the host, upload
//! host values back, and wrap a result as an autodiff constant (second-order gradients are not supported by these
//! ops).
//!
//! On burn-flex a contiguous f32 tensor is read in place: the op borrows its buffer. Going through `into_data`
//! instead copied every input two or three times whenever the autodiff graph also held it (the usual case: a
//! tracked op keeps its inputs for the backward), about 5 % of a PTI step at the tiny configuration.

use burn::backend::autodiff::{
    checkpoint::{base::Checkpointer, strategy::CheckpointStrategy},
    grads::Gradients,
    ops::{Backward, Ops, OpsKind},
    Autodiff,
};
use burn::backend::flex::FlexTensor;
use burn::backend::{tensor::FloatTensor, TensorMetadata};
use burn::tensor::DType;
use burn::tensor::TensorData;

/// A tensor's f32 values on the host: borrowed from a burn-flex buffer, or read back into a vector.
pub(crate) enum HostData {
    /// A contiguous f32 burn-flex tensor, read where it lies.
    Flex(FlexTensor),
    /// Values read back from any other tensor.
    Owned(Vec<f32>),
}

impl std::ops::Deref for HostData {
    type Target = [f32];
    fn deref(&self) -> &[f32] {
        match self {
            HostData::Flex(t) => t.as_slice::<f32>().expect("checked contiguous f32 when read"),
            HostData::Owned(v) => v,
        }
    }
}

/// The tensor itself when its values already lie in order from the buffer's start, else a compacted copy.
fn contiguous(t: FlexTensor) -> FlexTensor {
    if t.as_slice::<f32>().is_some() {
        t
    } else {
        t.to_contiguous()
    }
}

/// Reads a backend tensor's values on the host as f32 (in place on burn-flex when it can).
pub(crate) fn read_host<B: burn::backend::Backend>(t: FloatTensor<B>) -> (Vec<usize>, HostData) {
    let shape = t.shape().to_vec();
    let any: Box<dyn std::any::Any> = Box::new(t);
    let t = match any.downcast::<FlexTensor>() {
        Ok(flex) if flex.dtype() == DType::F32 => return (shape, HostData::Flex(contiguous(*flex))),
        Ok(flex) => *(flex as Box<dyn std::any::Any>).downcast::<FloatTensor<B>>().expect("the same type"),
        Err(other) => *other.downcast::<FloatTensor<B>>().expect("the same type"),
    };
    let data = burn::tensor::try_read_sync(B::float_into_data(t))
        .expect("synchronous read-back is supported on native platforms")
        .expect("tensor read-back failed");
    (shape, HostData::Owned(data.convert::<f32>().try_into_vec::<f32>().expect("f32 data")))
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
