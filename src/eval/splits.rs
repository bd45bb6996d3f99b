//! Scores of an avatar on the capture's own splits: the novel-view camera (`val`), the held-out timesteps
//! (`test`, self-reenactment) and the held-out back views (`back`, `transforms_back.json`, grouped by azimuth).
//!
//! Each frame is rendered at its camera and timestep and scored against its image ([`super::scores`]); the ground
//! truth is composited over the run's background with the capture's foreground mask, as training saw it.

use std::collections::BTreeMap;
use std::path::Path;

use burn::prelude::*;

use super::scores::{mean_pair, score_pair, MaskedPair, Rgb};
use super::variants::Variant;
use crate::data::{Dataset, Split};
use crate::metrics::lpips::Lpips;

/// One scored frame.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct ImageRecord {
    /// The image file, relative to the dataset.
    pub image: String,
    /// Timestep index.
    pub timestep: usize,
    /// Camera index.
    pub camera: usize,
    /// Azimuth in degrees when the capture records it (back views of procedural captures).
    pub azimuth_deg: Option<f32>,
    /// Its scores.
    pub scores: MaskedPair,
}

/// A split's scores: the mean over its images and every image.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct SplitRecord {
    /// Number of images.
    pub images: usize,
    /// Mean over the images.
    pub mean: MaskedPair,
    /// Each image, in the split's order.
    pub per_image: Vec<ImageRecord>,
}

/// The back views' scores at one azimuth (mean over its timesteps).
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct AzimuthRecord {
    /// Azimuth in degrees (0° = the face).
    pub azimuth_deg: f32,
    /// Images at this azimuth.
    pub images: usize,
    /// Their mean scores.
    pub mean: MaskedPair,
}

/// A frame's ground truth over the run's background, and its foreground mask.
pub fn ground_truth(ds: &Dataset, i: usize, white: bool) -> anyhow::Result<(Rgb, Vec<f32>)> {
    let img = ds.image(i)?;
    let data = img.rgb_over(white);
    Ok((Rgb { data, height: img.height as usize, width: img.width as usize }.clamped(), img.mask.clone()))
}

/// Scores `variant` on the split of `data`; `None` when the dataset has no such split or it is empty.
pub fn score_split(
    variant: &Variant,
    data: &Path,
    split: Split,
    white: bool,
    background: &Tensor<1>,
    lpips: Option<&Lpips>,
) -> anyhow::Result<Option<SplitRecord>> {
    if !data.join(split.file_name()).is_file() {
        return Ok(None);
    }
    let ds = Dataset::open(data, split)?;
    if ds.is_empty() {
        return Ok(None);
    }
    let azimuths = camera_azimuths(data);
    let mut per_image = Vec::with_capacity(ds.len());
    for (i, frame) in ds.frames.iter().enumerate() {
        let (truth, mask) = ground_truth(&ds, i, white)?;
        let render = variant.render(&frame.camera, frame.timestep, background);
        per_image.push(ImageRecord {
            image: frame.image_path.strip_prefix(data).unwrap_or(&frame.image_path).display().to_string(),
            timestep: frame.timestep,
            camera: frame.camera_index,
            azimuth_deg: azimuths.get(&frame.camera_index).copied(),
            scores: score_pair(&render, &truth, &mask, lpips),
        });
    }
    let mean = mean_pair(&per_image.iter().map(|r| r.scores).collect::<Vec<_>>()).expect("non-empty split");
    Ok(Some(SplitRecord { images: per_image.len(), mean, per_image }))
}

/// The back split's images grouped by azimuth (by camera when the capture records no azimuths), in order.
pub fn by_azimuth(back: &SplitRecord) -> Vec<AzimuthRecord> {
    let mut groups: BTreeMap<i64, (f32, Vec<MaskedPair>)> = BTreeMap::new();
    for r in &back.per_image {
        let az = r.azimuth_deg.unwrap_or(r.camera as f32);
        groups.entry((az * 1000.0).round() as i64).or_insert((az, Vec::new())).1.push(r.scores);
    }
    groups
        .into_values()
        .filter_map(|(az, pairs)| {
            Some(AzimuthRecord { azimuth_deg: az, images: pairs.len(), mean: mean_pair(&pairs)? })
        })
        .collect()
}

/// Camera index → azimuth of the capture's back cameras (`capture.json`); empty for other datasets.
pub fn camera_azimuths(data: &Path) -> BTreeMap<usize, f32> {
    let text = std::fs::read_to_string(data.join("capture.json")).unwrap_or_default();
    let value: serde_json::Value = serde_json::from_str(&text).unwrap_or_default();
    let list = |key: &str| value[key].as_array().cloned().unwrap_or_default();
    list("back_camera_indices")
        .iter()
        .zip(list("back_azimuths_deg").iter())
        .filter_map(|(i, a)| Some((i.as_u64()? as usize, a.as_f64()? as f32)))
        .collect()
}
