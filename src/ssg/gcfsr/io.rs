//! GCFSR weight files: loading a safetensors file under GCFSR's `state_dict` names with strict checks, and
//! exporting a network back to the same layout.
//!
//! Loading reads the architecture off the shapes ([`GcfsrConfig::from_shapes`]), then requires exactly the tensors
//! that architecture has: a missing, unexpected or mis-shaped tensor, or a non-finite value, is an
//! [`crate::error::InputError`] naming the file. The kind (controllable or blind) is not visible in the shapes; it
//! comes from the metadata (`kind`, as `scripts/convert_gcfsr.py` and [`Gcfsr::save`] write it, or the reference
//! fixtures' `config.class`) or from the caller. Exported files hold every tensor as f32 with GCFSR's names and
//! shapes, the unused noise buffers included, so GCFSR's own strict `load_state_dict` accepts them.

use std::collections::HashMap;
use std::path::Path;

use anyhow::Result;
use burn::prelude::*;

use super::config::{GcfsrConfig, GcfsrKind};
use super::model::Gcfsr;
use crate::error::input_error;
use crate::prior::weights::WeightMap;

/// The `format` metadata value of files written by [`Gcfsr::save`].
pub const GCFSR_FORMAT: &str = "avatarback-gcfsr-v1";

impl Gcfsr {
    /// Loads a safetensors file whose metadata states the kind.
    pub fn load(path: &Path, device: &Device) -> Result<Self> {
        let weights = WeightMap::load(path)?;
        let kind = GcfsrKind::from_metadata(&weights.metadata).ok_or_else(|| {
            input_error(path, "the metadata does not say which GCFSR this is (kind = controllable or blind)")
        })?;
        Self::from_weights(&weights, kind, path, device)
    }

    /// Loads a safetensors file as a network of `kind`; metadata that names the other kind is an error.
    pub fn load_as(path: &Path, kind: GcfsrKind, device: &Device) -> Result<Self> {
        let weights = WeightMap::load(path)?;
        match GcfsrKind::from_metadata(&weights.metadata) {
            Some(stated) if stated != kind => Err(input_error(
                path,
                format!("the file holds a {} GCFSR, not a {} one", stated.as_str(), kind.as_str()),
            )),
            _ => Self::from_weights(&weights, kind, path, device),
        }
    }

    /// Builds a network of `kind` from parsed weights, checked strictly; `path` names the source in errors.
    pub fn from_weights(weights: &WeightMap, kind: GcfsrKind, path: &Path, device: &Device) -> Result<Self> {
        let config = GcfsrConfig::from_shapes(kind, &|name| weights.shape(name).map(<[usize]>::to_vec), path)?;
        weights.validate(&config.keys(), path)?;
        Self::build(&config, weights, device)
    }

    /// Writes every tensor of the `state_dict` as f32 to a safetensors file, with the configuration in the
    /// metadata (`format`, `kind`, `out_size`, `num_style_feat`, `channels`).
    pub fn save(&self, path: &Path) -> Result<()> {
        self.save_with_metadata(path, &HashMap::new())
    }

    /// [`Gcfsr::save`] with `extra` metadata entries beside the configuration's (which win on a clash). The bytes
    /// are a function of the weights and the metadata alone (names and keys sorted), so equal networks give equal
    /// files.
    pub fn save_with_metadata(&self, path: &Path, extra: &HashMap<String, String>) -> Result<()> {
        let mut weights = self.state_dict();
        weights.metadata = extra.clone();
        weights.metadata.extend(self.metadata());
        weights.save(path)
    }

    fn metadata(&self) -> HashMap<String, String> {
        let c = &self.config;
        let channels: serde_json::Map<String, serde_json::Value> =
            c.channels.iter().map(|(r, w)| (r.to_string(), (*w).into())).collect();
        HashMap::from([
            ("format".to_string(), GCFSR_FORMAT.to_string()),
            ("kind".to_string(), c.kind.as_str().to_string()),
            ("out_size".to_string(), c.out_size.to_string()),
            ("num_style_feat".to_string(), c.num_style_feat.to_string()),
            ("channels".to_string(), serde_json::Value::Object(channels).to_string()),
        ])
    }
}
