//! Reading a weights file: the safetensors tensors (behind the fixtures' `param.` prefix or not) converted from
//! f32, f64, f16, bf16 or u8 to f32, and the metadata strings with their JSON values.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use anyhow::Result;

use crate::error::input_error;

/// One tensor as read from a file: shape (PyTorch order) and row-major f32 values.
#[derive(Debug, Clone)]
pub struct HostTensor {
    /// Dimensions, PyTorch order.
    pub shape: Vec<usize>,
    /// Row-major values, converted to f32.
    pub data: Vec<f32>,
}

/// All tensors of a weights file (prefix stripped) plus its metadata.
#[derive(Debug, Clone, Default)]
pub struct WeightMap {
    /// Tensors by `state_dict` name (fixture prefix removed).
    pub tensors: BTreeMap<String, HostTensor>,
    /// The safetensors metadata, key → string (PanoHead's kwargs are JSON strings).
    pub metadata: HashMap<String, String>,
}

/// The prefix under which the reference fixtures store generator parameters.
pub const FIXTURE_PARAM_PREFIX: &str = "param.";

impl WeightMap {
    /// Reads a safetensors file. When the file stores its parameters behind the fixture prefix `param.`, only those
    /// are kept (prefix removed); otherwise every tensor is a parameter.
    pub fn load(path: &Path) -> Result<Self> {
        let bytes = std::fs::read(path).map_err(|e| input_error(path, format!("cannot read: {e}")))?;
        Self::from_bytes(&bytes, path)
    }

    /// Parses safetensors bytes; `path` only names the source in errors.
    pub fn from_bytes(bytes: &[u8], path: &Path) -> Result<Self> {
        let (_, header) = safetensors::SafeTensors::read_metadata(bytes)
            .map_err(|e| input_error(path, format!("not a safetensors file: {e}")))?;
        let st = safetensors::SafeTensors::deserialize(bytes)
            .map_err(|e| input_error(path, format!("not a safetensors file: {e}")))?;
        let metadata = header.metadata().clone().unwrap_or_default();
        let names: Vec<String> = st.names().into_iter().map(str::to_string).collect();
        let prefixed = names.iter().any(|n| n.starts_with(FIXTURE_PARAM_PREFIX));
        let mut tensors = BTreeMap::new();
        for name in names {
            let key = match (prefixed, name.strip_prefix(FIXTURE_PARAM_PREFIX)) {
                (true, Some(k)) => k.to_string(),
                (true, None) => continue,
                (false, _) => name.clone(),
            };
            let view = st.tensor(&name).map_err(|e| input_error(path, format!("tensor {name}: {e}")))?;
            let data = decode_f32(view.dtype(), view.data())
                .ok_or_else(|| input_error(path, format!("tensor {name}: unsupported dtype {:?}", view.dtype())))?;
            tensors.insert(key, HostTensor { shape: view.shape().to_vec(), data });
        }
        Ok(Self { tensors, metadata })
    }

    /// Shape of a tensor, if present.
    pub fn shape(&self, name: &str) -> Option<&[usize]> {
        self.tensors.get(name).map(|t| t.shape.as_slice())
    }

    /// Whether a tensor is present.
    pub fn has(&self, name: &str) -> bool {
        self.tensors.contains_key(name)
    }

    /// A tensor by name (after [`WeightMap::validate`] this cannot fail for expected names).
    pub fn get(&self, name: &str) -> Result<&HostTensor> {
        self.tensors.get(name).ok_or_else(|| anyhow::anyhow!("missing tensor {name}"))
    }
}

/// The JSON value stored under `key` in the file metadata, if any.
pub fn metadata_json(w: &WeightMap, key: &str) -> Option<serde_json::Value> {
    w.metadata.get(key).and_then(|s| serde_json::from_str(s).ok())
}

fn decode_f32(dtype: safetensors::Dtype, bytes: &[u8]) -> Option<Vec<f32>> {
    use safetensors::Dtype;
    match dtype {
        Dtype::F32 => Some(bytes.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect()),
        Dtype::F64 => {
            Some(bytes.chunks_exact(8).map(|b| f64::from_le_bytes(b.try_into().expect("8 bytes")) as f32).collect())
        }
        Dtype::F16 => Some(bytes.chunks_exact(2).map(|b| f16_to_f32(u16::from_le_bytes([b[0], b[1]]))).collect()),
        Dtype::BF16 => Some(
            bytes.chunks_exact(2).map(|b| f32::from_bits((u16::from_le_bytes([b[0], b[1]]) as u32) << 16)).collect(),
        ),
        Dtype::U8 => Some(bytes.iter().map(|&b| b as f32).collect()),
        _ => None,
    }
}

fn f16_to_f32(h: u16) -> f32 {
    let sign = ((h >> 15) & 1) as u32;
    let exp = ((h >> 10) & 0x1f) as i32;
    let frac = (h & 0x3ff) as u32;
    let v = match exp {
        0 => (frac as f32) * 2f32.powi(-24),
        31 => {
            if frac == 0 {
                f32::INFINITY
            } else {
                f32::NAN
            }
        }
        e => (1.0 + frac as f32 / 1024.0) * 2f32.powi(e - 15),
    };
    if sign == 1 {
        -v
    } else {
        v
    }
}
