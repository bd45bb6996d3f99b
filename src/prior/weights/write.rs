//! Writing a weights file: every tensor as f32 under its `state_dict` name, the metadata strings alongside, in
//! the safetensors layout [`WeightMap::load`] reads (no prefix).
//!
//! The header is assembled here rather than by the `safetensors` crate, whose metadata map is a `HashMap`
//! serialised in the process's random iteration order: with tensors and metadata keys sorted, the same map always
//! gives the same bytes, so a resumed training run can be compared byte for byte with an uninterrupted one.

use std::collections::BTreeMap;
use std::path::Path;

use super::WeightMap;

impl WeightMap {
    /// The safetensors bytes of every tensor and the metadata, deterministic (sorted names and keys).
    pub fn to_bytes(&self) -> anyhow::Result<Vec<u8>> {
        let mut header = serde_json::Map::new();
        if !self.metadata.is_empty() {
            let sorted: BTreeMap<&String, &String> = self.metadata.iter().collect();
            header.insert("__metadata__".into(), serde_json::to_value(sorted)?);
        }
        let mut offset = 0usize;
        for (name, t) in &self.tensors {
            let expected: usize = t.shape.iter().product();
            anyhow::ensure!(
                expected == t.data.len(),
                "tensor {name}: shape {:?} holds {} values",
                t.shape,
                t.data.len()
            );
            let end = offset + 4 * t.data.len();
            header.insert(
                name.clone(),
                serde_json::json!({ "dtype": "F32", "shape": t.shape, "data_offsets": [offset, end] }),
            );
            offset = end;
        }
        let mut json = serde_json::to_vec(&serde_json::Value::Object(header))?;
        json.resize(json.len().div_ceil(8) * 8, b' ');
        let mut bytes = Vec::with_capacity(8 + json.len() + offset);
        bytes.extend_from_slice(&(json.len() as u64).to_le_bytes());
        bytes.extend_from_slice(&json);
        for t in self.tensors.values() {
            bytes.extend_from_slice(bytemuck::cast_slice(&t.data));
        }
        Ok(bytes)
    }

    /// Writes the map to `path` atomically.
    pub fn save(&self, path: &Path) -> anyhow::Result<()> {
        crate::files::write_atomically(path, &self.to_bytes()?)
    }
}
