//! Writing a discriminator back to safetensors under PanoHead's `state_dict` names (f32, no prefix), with the
//! architecture's `D_kwargs` in the metadata, so [`DualDiscriminator::load`] reads the file back unchanged.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use anyhow::Result;

use super::arch::CLASS_NAME;
use super::model::DualDiscriminator;
use crate::error::input_error;
use crate::prior::weights::{HostTensor, WeightMap};

impl DualDiscriminator {
    /// Every parameter and buffer on the host, by PanoHead name, with the `D_kwargs` metadata.
    pub fn to_weight_map(&self) -> WeightMap {
        let tensors: BTreeMap<String, HostTensor> = self
            .named_tensors()
            .into_iter()
            .map(|(name, t)| {
                let (shape, data) = t.host();
                (name, HostTensor { shape, data })
            })
            .collect();
        WeightMap { tensors, metadata: self.export_metadata() }
    }

    /// The weights as safetensors bytes.
    pub fn to_safetensors(&self) -> Result<Vec<u8>> {
        let map = self.to_weight_map();
        let bytes: Vec<(String, Vec<usize>, Vec<u8>)> = map
            .tensors
            .into_iter()
            .map(|(name, t)| (name, t.shape, t.data.iter().flat_map(|v| v.to_le_bytes()).collect()))
            .collect();
        let mut views = Vec::with_capacity(bytes.len());
        for (name, shape, data) in &bytes {
            views.push((
                name.as_str(),
                safetensors::tensor::TensorView::new(safetensors::Dtype::F32, shape.clone(), data)?,
            ));
        }
        Ok(safetensors::serialize(views, Some(map.metadata))?)
    }

    /// Writes the weights to `path` (atomically: a complete file or none).
    pub fn save(&self, path: &Path) -> Result<()> {
        let bytes = self.to_safetensors().map_err(|e| input_error(path, format!("cannot encode weights: {e}")))?;
        crate::files::write_atomically(path, &bytes)
    }

    fn export_metadata(&self) -> HashMap<String, String> {
        HashMap::from([
            ("D_kwargs".to_string(), self.arch.kwargs_json().to_string()),
            ("class_name".to_string(), serde_json::Value::from(CLASS_NAME).to_string()),
        ])
    }
}
