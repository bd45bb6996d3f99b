//! Device buffers of the passes: uploads of plain data and parameter structs, uninitialised scratch, read-backs,
//! and tensors over a pass's output.

use burn::backend::wgpu::CubeTensor;
use burn::backend::DispatchDevice;
use burn::prelude::Device;
use burn::tensor::{DType, Shape};
use cubecl::server::Handle;

use super::{Client, WgslError, WgslUniform};

/// The dtype of our float buffers.
pub const F32: DType = DType::F32;
/// The dtype of our index buffers exposed as int tensors.
pub const I32: DType = DType::I32;

/// Uploads plain data; never a zero-sized buffer (wgpu rejects empty bindings).
pub fn upload<T: bytemuck::Pod>(client: &Client, data: &[T]) -> Handle {
    let bytes: &[u8] = bytemuck::cast_slice(data);
    if bytes.is_empty() {
        client.create_from_slice(&[0u8; 16])
    } else {
        client.create_from_slice(bytes)
    }
}

/// Uploads one parameter struct.
pub fn upload_uniform<T: WgslUniform>(client: &Client, value: &T) -> Handle {
    upload(client, std::slice::from_ref(value))
}

/// An uninitialised buffer of `n` 4-byte elements (at least four).
pub fn scratch(client: &Client, n: usize) -> Handle {
    client.empty(n.max(4) * 4)
}

/// The first `n` u32 values of a buffer, read back to the host (this waits for the device).
pub fn read_u32s(client: &Client, handle: Handle, n: usize) -> Result<Vec<u32>, WgslError> {
    let bytes = client.read_one(handle).map_err(|e| WgslError::Readback(format!("{e:?}")))?;
    let words = bytes.chunks_exact(4).take(n).map(|w| u32::from_le_bytes([w[0], w[1], w[2], w[3]]));
    let values: Vec<u32> = words.collect();
    if values.len() < n {
        return Err(WgslError::Readback(format!("{} values for {n} wanted", values.len())));
    }
    Ok(values)
}

/// A contiguous tensor of `shape` over `handle`, on the client and device of `like`.
pub fn tensor_like(like: &CubeTensor, handle: Handle, shape: Vec<usize>, dtype: DType) -> CubeTensor {
    CubeTensor::new_contiguous(like.client.clone(), like.device.clone(), Shape::from(shape), handle, dtype)
}

/// The compute client of a wgpu device (autodiff or not), for running a pass on host data.
pub fn client_of(device: &Device) -> Result<Client, WgslError> {
    match device.clone().inner().as_dispatch() {
        DispatchDevice::Cube(cube) => Ok(cube.client()),
        #[allow(unreachable_patterns)]
        other => Err(WgslError::NotAGpuDevice(format!("{other:?}"))),
    }
}
