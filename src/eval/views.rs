//! The views `eval` renders beyond the capture's own cameras: the back-of-head set for the distribution metrics
//! (azimuths 90°–270° at every timestep, AvatarBack's protocol), the judge's three views (135°, 180°, 225°) and
//! the real frontal reference the judge compares them with.
//!
//! Orbit cameras are the run's turntable cameras (`[eval]` distance and focal length, level with the avatar's
//! centre at that timestep), so the renders frame the head as the turntable figure does.

use std::path::Path;

use burn::prelude::*;

use super::scores::Rgb;
use super::variants::Variant;
use crate::avatar::config::EvalConfig;
use crate::avatar::evaluate::orbit_camera;
use crate::data::{Dataset, Split};

/// Azimuths from 90° to 270° inclusive every `step` degrees.
pub fn back_azimuths(step: f32) -> Vec<f32> {
    let step = step.clamp(1.0, 180.0);
    let count = (180.0 / step).floor() as usize;
    (0..=count).map(|i| 90.0 + step * i as f32).collect()
}

/// Renders of `variant` at each azimuth and timestep, `resolution`² pixels (the distribution set).
pub fn orbit_renders(
    variant: &Variant,
    azimuths: &[f32],
    timesteps: &[usize],
    resolution: u32,
    cfg: &EvalConfig,
    background: &Tensor<1>,
) -> Vec<Rgb> {
    let mut out = Vec::with_capacity(azimuths.len() * timesteps.len());
    for &t in timesteps {
        let centre = variant.centre(t);
        for &az in azimuths {
            out.push(variant.render(&orbit_camera(centre, az, resolution, cfg), t, background));
        }
    }
    out
}

/// The real image the judge takes as the frontal reference: the validation camera's first frame (camera 8, the
/// rig's front centre), else the first training frame.
pub fn front_reference(data: &Path) -> anyhow::Result<Rgb> {
    let val = Dataset::open(data, Split::Val).ok().filter(|d| !d.is_empty());
    let ds = match val {
        Some(d) => d,
        None => Dataset::open(data, Split::Train)?,
    };
    let img = ds.image(0)?;
    Ok(Rgb { data: img.rgb.clone(), height: img.height as usize, width: img.width as usize })
}

/// Every timestep of the dataset's train and test splits, in order.
pub fn dataset_timesteps(data: &Path) -> anyhow::Result<Vec<usize>> {
    let mut all = Dataset::open(data, Split::Train)?.timesteps();
    if let Ok(test) = Dataset::open(data, Split::Test) {
        all.extend(test.timesteps());
    }
    all.sort_unstable();
    all.dedup();
    Ok(all)
}
