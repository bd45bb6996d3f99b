//! The inverted-generator artifact: the subject's latent w (all rows of W+) and, after PTI, the generator weights
//! tuned to the subject, beside the weights it started from. `generator.json` names the files and the settings of
//! the inversion; `latent.safetensors` holds w exactly; `tuned.safetensors` (when present) is a full weight file in
//! the same layout as the base, loadable by `Generator::load`.

use std::path::{Path, PathBuf};

use super::{read, read_json, write, write_json, ArtifactError};

const INDEX: &str = "generator.json";
const LATENT: &str = "latent.safetensors";

/// A subject-specific generator.
#[derive(Debug, Clone, PartialEq)]
pub struct InvertedGenerator {
    /// The weights the inversion started from (a converted PanoHead file or a built-in model).
    pub base: PathBuf,
    /// The tuned weights (PTI), relative to the artifact folder; `None` after latent-only inversion.
    pub tuned: Option<PathBuf>,
    /// w, [num_ws, w_dim].
    pub latent: Vec<f32>,
    /// Rows and width of w.
    pub latent_shape: [usize; 2],
    /// Free-form settings of the inversion (steps, learning rates, views), kept for the record.
    pub settings: serde_json::Value,
}

#[derive(serde::Serialize, serde::Deserialize)]
struct Index {
    base: PathBuf,
    tuned: Option<PathBuf>,
    latent: String,
    settings: serde_json::Value,
}

impl InvertedGenerator {
    /// Writes `generator.json` and `latent.safetensors` under `dir` (the tuned weights are written by the stage).
    pub fn save(&self, dir: &Path) -> Result<(), ArtifactError> {
        let path = dir.join(LATENT);
        let view = safetensors::tensor::TensorView::new(
            safetensors::Dtype::F32,
            self.latent_shape.to_vec(),
            bytemuck::cast_slice(&self.latent),
        )
        .map_err(|e| ArtifactError::malformed(&path, e))?;
        let bytes = safetensors::serialize([("w", view)], None).map_err(|e| ArtifactError::malformed(&path, e))?;
        write(&path, &bytes)?;
        let index = Index {
            base: self.base.clone(),
            tuned: self.tuned.clone(),
            latent: LATENT.into(),
            settings: self.settings.clone(),
        };
        write_json(&dir.join(INDEX), &index)
    }

    /// Reads the artifact under `dir`; a tuned weight file that is named but absent is an error.
    pub fn load(dir: &Path) -> Result<Self, ArtifactError> {
        let index: Index = read_json(&dir.join(INDEX))?;
        let path = dir.join(&index.latent);
        let bytes = read(&path)?;
        let st = safetensors::SafeTensors::deserialize(&bytes).map_err(|e| ArtifactError::malformed(&path, e))?;
        let w = st.tensor("w").map_err(|e| ArtifactError::malformed(&path, e))?;
        let shape: [usize; 2] = match (w.dtype(), w.shape()) {
            (safetensors::Dtype::F32, &[r, c]) => [r, c],
            (d, s) => {
                return Err(ArtifactError::malformed(&path, format!("w is {d:?} {s:?}, expected F32 [rows, width]")))
            }
        };
        let latent: Vec<f32> = w.data().chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect();
        if let Some(t) = &index.tuned {
            if !dir.join(t).is_file() {
                return Err(ArtifactError::Missing(dir.join(t)));
            }
        }
        Ok(Self { base: index.base, tuned: index.tuned, latent, latent_shape: shape, settings: index.settings })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_is_exact_and_a_missing_tuned_file_is_reported() {
        let dir = tempfile::tempdir().unwrap();
        let g = InvertedGenerator {
            base: "models/prior.safetensors".into(),
            tuned: None,
            latent: (0..14 * 8).map(|i| (i as f32 * 0.37).sin()).collect(),
            latent_shape: [14, 8],
            settings: serde_json::json!({ "w_steps": 500 }),
        };
        g.save(dir.path()).unwrap();
        assert_eq!(InvertedGenerator::load(dir.path()).unwrap(), g);
        let with_tuned = InvertedGenerator { tuned: Some("tuned.safetensors".into()), ..g };
        with_tuned.save(dir.path()).unwrap();
        let err = InvertedGenerator::load(dir.path()).unwrap_err();
        assert!(matches!(err, ArtifactError::Missing(p) if p.ends_with("tuned.safetensors")));
    }
}
