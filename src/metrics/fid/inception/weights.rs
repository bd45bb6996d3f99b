//! Reading the FID Inception weights: a safetensors file under torchvision's `Inception3` names, as written by
//! `scripts/convert_inception.py` from pytorch-fid's `pt_inception-2015-12-05-6726825d.pth`, or as the fixtures
//! store them.
//!
//! Two storage forms are accepted per tensor: plain f32, or int8 `NAME` with an f32 `NAME.__scale__` of one
//! element, dequantised as `f32(q) · scale` (one f32 multiplication, as the fixture README prescribes). The
//! tensors that are not on the pool3 path, `fc.*` and the `*.num_batches_tracked` counters, are skipped. The
//! network builder then takes every tensor it needs by name and shape through [`WeightTaker`], and any tensor
//! left over is an error, so a file of another network is refused rather than half used. Every error names the
//! file and the tensor. The SHA-256 of the file bytes is kept for the result files.

use std::cell::RefCell;
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use safetensors::{Dtype, SafeTensors};
use sha2::{Digest, Sha256};

use crate::metrics::fid::error::FidError;

/// The suffix of the scale partner of an int8 tensor.
pub const SCALE_SUFFIX: &str = ".__scale__";

/// One tensor of the file, dequantised to f32.
#[derive(Debug, Clone, PartialEq)]
pub struct WeightTensor {
    /// Dimensions, PyTorch order.
    pub shape: Vec<usize>,
    /// Row-major values.
    pub data: Vec<f32>,
}

/// The pool3-path tensors of a weights file, by torchvision name, with the file's SHA-256.
#[derive(Debug, Clone, PartialEq)]
pub struct InceptionWeights {
    /// The file they came from (named in errors).
    pub path: PathBuf,
    /// Tensors by name, `fc.*`, `*.num_batches_tracked` and the `__scale__` partners removed.
    pub tensors: BTreeMap<String, WeightTensor>,
    /// Lower-case hex SHA-256 of the file bytes.
    pub sha256: String,
}

/// Whether a tensor of the file is known to lie off the pool3 path and is skipped.
pub fn is_skipped(name: &str) -> bool {
    name.starts_with("fc.") || name.ends_with(".num_batches_tracked")
}

impl InceptionWeights {
    /// Reads and decodes a safetensors weights file.
    pub fn read(path: &Path) -> Result<Self, FidError> {
        let bytes = std::fs::read(path).map_err(|e| FidError::weights(path, format!("cannot read: {e}")))?;
        Self::from_bytes(&bytes, path)
    }

    /// Decodes safetensors bytes; `path` names the source in errors.
    pub fn from_bytes(bytes: &[u8], path: &Path) -> Result<Self, FidError> {
        let err = |msg: String| FidError::weights(path, msg);
        let st = SafeTensors::deserialize(bytes).map_err(|e| err(format!("not a safetensors file: {e}")))?;
        let names: BTreeSet<String> = st.names().into_iter().map(str::to_string).collect();
        let mut tensors = BTreeMap::new();
        for name in &names {
            if is_skipped(name) {
                continue;
            }
            if let Some(base) = name.strip_suffix(SCALE_SUFFIX) {
                if !names.contains(base) {
                    return Err(err(format!("tensor {name}: no int8 tensor {base} to scale")));
                }
                continue;
            }
            let view = st.tensor(name).map_err(|e| err(format!("tensor {name}: {e}")))?;
            let scale_name = format!("{name}{SCALE_SUFFIX}");
            let data = match view.dtype() {
                Dtype::F32 if names.contains(&scale_name) => {
                    return Err(err(format!("tensor {name} is float32 but has a {scale_name} partner (int8 expected)")))
                }
                Dtype::F32 => decode_f32(view.data()),
                Dtype::I8 => {
                    let scale = read_scale(&st, &scale_name).map_err(|m| err(format!("tensor {name}: {m}")))?;
                    view.data().iter().map(|&q| (q as i8) as f32 * scale).collect()
                }
                other => {
                    return Err(err(format!(
                        "tensor {name} has dtype {other:?}; float32 or int8 + {SCALE_SUFFIX} expected"
                    )))
                }
            };
            tensors.insert(name.clone(), WeightTensor { shape: view.shape().to_vec(), data });
        }
        Ok(Self { path: path.to_path_buf(), tensors, sha256: sha256_hex(bytes) })
    }
}

/// The scale of an int8 tensor: its float32 one-element partner.
fn read_scale(st: &SafeTensors, scale_name: &str) -> Result<f32, String> {
    let view = st.tensor(scale_name).map_err(|_| format!("int8 without its {scale_name} partner"))?;
    if view.dtype() != Dtype::F32 || view.shape().iter().product::<usize>() != 1 {
        return Err(format!("{scale_name} must be one float32 value, found {:?} {:?}", view.dtype(), view.shape()));
    }
    let scale = decode_f32(view.data())[0];
    if !scale.is_finite() {
        return Err(format!("{scale_name} is {scale}"));
    }
    Ok(scale)
}

fn decode_f32(bytes: &[u8]) -> Vec<f32> {
    bytes.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect()
}

/// Lower-case hex SHA-256 of `bytes`.
pub fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes).iter().map(|b| format!("{b:02x}")).collect()
}

/// Hands out the tensors of [`InceptionWeights`] by name and expected shape, remembering which were taken.
pub struct WeightTaker<'a> {
    weights: &'a InceptionWeights,
    taken: RefCell<BTreeSet<String>>,
}

impl<'a> WeightTaker<'a> {
    /// A taker over `weights`, nothing taken yet.
    pub fn new(weights: &'a InceptionWeights) -> Self {
        Self { weights, taken: RefCell::new(BTreeSet::new()) }
    }

    /// The values of tensor `name`, which must have `shape` and finite values.
    pub fn take(&self, name: &str, shape: &[usize]) -> Result<&'a [f32], FidError> {
        let err = |msg: String| FidError::weights(&self.weights.path, msg);
        let t = self.weights.tensors.get(name).ok_or_else(|| err(format!("missing tensor {name}")))?;
        if t.shape != shape {
            return Err(err(format!("tensor {name} has shape {:?}; the FID Inception needs {shape:?}", t.shape)));
        }
        if let Some(i) = t.data.iter().position(|v| !v.is_finite()) {
            return Err(err(format!("tensor {name} holds a non-finite value at flat index {i}")));
        }
        self.taken.borrow_mut().insert(name.to_string());
        Ok(&t.data)
    }

    /// Checks that every tensor of the file was taken: a leftover means the file is not the FID Inception.
    pub fn finish(self) -> Result<(), FidError> {
        let taken = self.taken.into_inner();
        match self.weights.tensors.keys().find(|k| !taken.contains(*k)) {
            Some(extra) => Err(FidError::weights(
                &self.weights.path,
                format!("unexpected tensor {extra} (not on the pool3 path of the FID Inception-v3)"),
            )),
            None => Ok(()),
        }
    }
}
