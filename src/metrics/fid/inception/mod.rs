//! The FID Inception-v3 of pytorch-fid (the 2015-12-05 TensorFlow graph converted to PyTorch) up to its 2048-d
//! pool3 output, as burn ops on any backend, inference only.
//!
//! [`weights`] reads the safetensors file (torchvision `Inception3` names, f32 or int8 + scale), [`conv`] holds
//! `BasicConv2d` with its BatchNorm folded and the poolings, [`blocks`] the mixed blocks, and [`network`] the
//! whole path with the chunked feature extraction the metrics call.

pub mod blocks;
pub mod conv;
pub mod network;
pub mod weights;

pub use network::{InceptionV3, Stages, CHUNK, FEATURE_DIM};
pub use weights::{InceptionWeights, WeightTensor};
