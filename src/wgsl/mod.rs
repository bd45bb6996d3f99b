//! Hand-written WGSL compute passes on burn's wgpu backend, shared by the splat renderer ([`crate::splat::gpu`])
//! and the tri-grid sampler of the generator ([`crate::prior`]).
//!
//! A pass is one `.wgsl` file from `shaders/` with its shared prelude files prepended ([`WgslPass`]); it is compiled
//! by wgpu from WGSL through burn's `template` feature (`SourceKernel`) and launched over storage buffers in binding
//! order ([`launch`]). Small parameter blocks are `#[repr(C)]` Pod structs declared with `wgsl_uniform!`, each the
//! mirror of a WGSL `struct`; a unit test of each user parses the WGSL declaration and checks that both sides have
//! the same fields in the same order and the same size.

mod buffers;
#[cfg(test)]
pub(crate) mod layout;
mod pass;
mod uniform;

pub use buffers::{client_of, read_u32s, scratch, tensor_like, upload, upload_uniform, F32, I32};
pub use pass::{groups_1d, launch, WgslPass, WG};
pub(crate) use uniform::wgsl_uniform;
pub use uniform::WgslUniform;

/// The compute client of a CubeCL device (the wgpu runtime here).
pub type Client = cubecl::client::Client;

/// Why a pass could not run or be read back when called from host data.
#[derive(Debug, thiserror::Error)]
pub enum WgslError {
    /// The device does not run on CubeCL (it is a CPU backend).
    #[error("{0} is not a wgpu (CubeCL) device")]
    NotAGpuDevice(String),
    /// Reading a buffer back from the device failed.
    #[error("reading a buffer back from the device failed: {0}")]
    Readback(String),
}
