//! The refiner's weights file: a GCFSR safetensors file (kind = controllable, out_size, widths) that GCFSR's
//! loader reads, plus the degradation recipe it was trained for and the render settings of its population in the
//! metadata, so evaluation and inference can repeat both.

use std::collections::HashMap;
use std::path::Path;

use burn::prelude::*;

use super::config::TrainRefinerConfig;
use super::degrade::DegradationRecipe;
use crate::data::population::PopulationSpec;
use crate::error::input_error;
use crate::prior::weights::WeightMap;
use crate::ssg::gcfsr::{Gcfsr, GcfsrKind};

/// A loaded refiner.
pub struct Refiner {
    /// The network.
    pub network: Gcfsr,
    /// How its inputs are degraded (the factor among it).
    pub degradation: DegradationRecipe,
    /// How its training views were rendered (resolution, supersampling, background, frame, cameras).
    pub population: PopulationSpec,
}

/// Writes `g` to `path` with the recipe and the training configuration of `cfg` in the metadata.
pub fn save_refiner(g: &Gcfsr, cfg: &TrainRefinerConfig, path: &Path) -> anyhow::Result<()> {
    let meta = HashMap::from([
        ("trained_by".to_string(), "avatarback train-refiner (L1 + D-SSIM on degraded population renders)".into()),
        ("scale".to_string(), cfg.degradation.scale.to_string()),
        ("degradation".to_string(), serde_json::to_string(&cfg.degradation)?),
        ("population".to_string(), serde_json::to_string(&cfg.population)?),
        ("train_config".to_string(), serde_json::to_string(cfg)?),
    ]);
    g.save_with_metadata(path, &meta)
}

/// Reads a refiner written by [`save_refiner`] onto `device`.
pub fn load_refiner(path: &Path, device: &Device) -> anyhow::Result<Refiner> {
    let weights = WeightMap::load(path)?;
    if GcfsrKind::from_metadata(&weights.metadata) != Some(GcfsrKind::Controllable) {
        return Err(input_error(path, "not a refiner: the metadata does not say kind = controllable"));
    }
    let json = |key: &str| {
        weights.metadata.get(key).ok_or_else(|| input_error(path, format!("not a refiner: no {key} in the metadata")))
    };
    let degradation: DegradationRecipe = serde_json::from_str(json("degradation")?)
        .map_err(|e| input_error(path, format!("bad degradation metadata: {e}")))?;
    let population: PopulationSpec = serde_json::from_str(json("population")?)
        .map_err(|e| input_error(path, format!("bad population metadata: {e}")))?;
    let network = Gcfsr::from_weights(&weights, GcfsrKind::Controllable, path, device)?;
    let s = network.config.out_size;
    if population.resolution != s {
        return Err(input_error(path, format!("population resolution {} is not out_size {s}", population.resolution)));
    }
    degradation.check(s).map_err(|e| input_error(path, e))?;
    Ok(Refiner { network, degradation, population })
}
