//! What can be wrong with an LPIPS weights file. Every error names the file; the kinds say which tensor and how,
//! so the user can tell a truncated download from a file of another network. At the command line an [`LpipsError`]
//! becomes an [`InputError`] (exit code 2).

use std::path::PathBuf;

use super::LpipsNet;
use crate::error::InputError;

/// A weights file that cannot be used, and why.
#[derive(Debug, thiserror::Error)]
#[error("{}: {kind}", .path.display())]
pub struct LpipsError {
    /// The weights file.
    pub path: PathBuf,
    /// What is wrong with it.
    pub kind: LpipsErrorKind,
}

/// The problems [`LpipsError`] reports.
#[derive(Debug, thiserror::Error)]
pub enum LpipsErrorKind {
    /// The file cannot be read.
    #[error("cannot read: {0}")]
    Read(std::io::Error),
    /// The bytes are not a safetensors file.
    #[error("not a safetensors file: {0}")]
    Format(String),
    /// No convolution of either trunk is present.
    #[error(
        "neither LPIPS-AlexNet nor LPIPS-VGG16 weights: no `net.slice*` convolution under the lpips state-dict names"
    )]
    UnknownNet,
    /// An expected tensor is absent.
    #[error("missing tensor `{key}` (an LPIPS-{net} file needs it)")]
    Missing {
        /// The tensor name.
        key: String,
        /// The trunk the file was recognised as.
        net: LpipsNet,
    },
    /// A tensor has the wrong shape.
    #[error("tensor `{key}` has shape {got:?}; LPIPS-{net} needs {want:?}")]
    Shape {
        /// The tensor name.
        key: String,
        /// The shape in the file.
        got: Vec<usize>,
        /// The shape the network needs.
        want: Vec<usize>,
        /// The trunk the file was recognised as.
        net: LpipsNet,
    },
    /// A tensor is stored in a type the loader does not read.
    #[error(
        "tensor `{key}` is {dtype}; only float32, or int8 with a float32 `{key}.__scale__` of shape [1], are read"
    )]
    Dtype {
        /// The tensor name.
        key: String,
        /// The stored type.
        dtype: String,
    },
    /// An int8 tensor lacks a usable scale.
    #[error("int8 tensor `{key}` has no float32 `{key}.__scale__` of shape [1]")]
    Scale {
        /// The tensor name.
        key: String,
    },
    /// A tensor holds NaN or an infinity.
    #[error("tensor `{key}` holds a non-finite value")]
    NonFinite {
        /// The tensor name.
        key: String,
    },
    /// A tensor that is not part of the network.
    #[error("unexpected tensor `{key}`: not part of the LPIPS-{net} state dict")]
    Unexpected {
        /// The tensor name.
        key: String,
        /// The trunk the file was recognised as.
        net: LpipsNet,
    },
}

impl LpipsError {
    /// An error about `path`.
    pub fn new(path: impl Into<PathBuf>, kind: LpipsErrorKind) -> Self {
        Self { path: path.into(), kind }
    }
}

impl From<LpipsError> for InputError {
    fn from(e: LpipsError) -> Self {
        InputError::new(&e.path, e.kind.to_string())
    }
}
