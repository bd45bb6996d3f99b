//! Generator weights: the safetensors file, PanoHead's `state_dict` key names, and the architecture they imply.
//!
//! A weights file holds PanoHead's `TriPlaneGenerator.state_dict()` tensors under their PyTorch names (optionally
//! behind a common prefix, as in the reference fixtures' `param.`), and in its metadata the JSON settings that shapes
//! cannot tell (`rendering_kwargs`, `init_kwargs`, `neural_rendering_resolution`). [`Architecture::from_shapes`]
//! reads every size (w_dim, channels, resolutions, super-resolution layout) from the shapes; [`Architecture::keys`]
//! lists every tensor that architecture needs, so loading checks the file exactly: a missing, extra or mis-shaped
//! tensor is an error naming it. The same key list drives [`WeightMap::random`] (randomly initialised weights of any
//! architecture, used by benchmarks) and the conformance test against the released checkpoint's 295 names.
//!
//! The submodules follow the data flow: `file` reads the safetensors file (prefix, metadata, dtype conversion to
//! f32), `architecture` describes the generator's shapes (the released configuration, or read from a file),
//! `keys` lists the state-dict tensors an architecture needs, `validate` checks a file against them and the parts
//! against each other, and `random` initialises weights for any architecture and `write` saves a map back to a file.

mod architecture;
mod file;
mod keys;
mod random;
mod validate;
mod write;

pub use architecture::{is_buffer, Architecture, SrBlockArch, SynthesisArch};
pub use file::{metadata_json, HostTensor, WeightMap, FIXTURE_PARAM_PREFIX};
pub use random::{gaussian, resample_filter_4x4};
