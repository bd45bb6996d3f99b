//! The subject a run fits: the head model, the tracked parameters of every timestep, and the views of each split
//! as training-ready tensors (an adapter over [`crate::data::Dataset`]).
//!
//! Training reads only `transforms_train.json`; the validation and test splits are for metrics and curves, and
//! the back views (`transforms_back.json`) are loaded separately by [`load_back_views`], only for the final
//! evaluation, so they can never leak into training.

use std::path::Path;

use burn::prelude::*;

use super::train::View;
use crate::data::{Dataset, Split};
use crate::head::{FlameParams, HeadModel};

/// Everything a run trains on and evaluates against (back views excluded).
#[derive(Debug, Clone)]
pub struct Subject {
    /// The head model the Gaussians are bound to.
    pub head: HeadModel,
    /// Tracked head parameters of timesteps 0..T (T = largest timestep index of any split + 1).
    pub flame: Vec<FlameParams>,
    /// Training views.
    pub train: Vec<View>,
    /// The training views' foreground masks \[H·W\] in \[0, 1\] (all ones when the dataset has none).
    pub train_masks: Vec<Vec<f32>>,
    /// GaussianAvatars' scene extent E of the training cameras.
    pub extent: f32,
    /// Novel-view validation views (camera 8, training timesteps); may be empty.
    pub val: Vec<View>,
    /// Self-reenactment views (held-out timesteps); may be empty.
    pub test: Vec<View>,
}

/// Loads the train, val and test splits of the dataset at `dir`. `white` picks the background the images are
/// composited over (datasets store white-background images and a foreground mask).
pub fn load_subject(dir: &Path, head: HeadModel, white: bool) -> anyhow::Result<Subject> {
    let device = head.device().clone();
    let train = Dataset::load(dir, Split::Train)?;
    if train.is_empty() {
        return Err(crate::error::input_error(dir.join(Split::Train.file_name()), "the training split has no frames"));
    }
    let optional = |split: Split| -> anyhow::Result<Option<Dataset>> {
        if dir.join(split.file_name()).exists() {
            Dataset::load(dir, split).map(Some)
        } else {
            Ok(None)
        }
    };
    let val = optional(Split::Val)?;
    let test = optional(Split::Test)?;
    let splits: Vec<&Dataset> = [Some(&train), val.as_ref(), test.as_ref()].into_iter().flatten().collect();
    let flame = per_timestep_params(&splits, &head);
    let train_masks = (0..train.len()).map(|i| train.image(i).map(|img| img.mask.clone())).collect::<Result<_, _>>()?;
    Ok(Subject {
        train: views_of(&train, &device, white)?,
        train_masks,
        extent: train.cameras_extent(),
        val: val.as_ref().map(|d| views_of(d, &device, white)).transpose()?.unwrap_or_default(),
        test: test.as_ref().map(|d| views_of(d, &device, white)).transpose()?.unwrap_or_default(),
        head,
        flame,
    })
}

/// The back views of the dataset at `dir`, when it has `transforms_back.json` (evaluation only).
pub fn load_back_views(dir: &Path, device: &Device, white: bool) -> anyhow::Result<Vec<View>> {
    if !dir.join(Split::Back.file_name()).exists() {
        return Ok(Vec::new());
    }
    views_of(&Dataset::load(dir, Split::Back)?, device, white)
}

/// Head parameters for every timestep index up to the largest one used; timesteps without a parameter file get
/// zeros with the identity of the first one that has a file (GA takes shape and static offset from timestep 0).
fn per_timestep_params(splits: &[&Dataset], head: &HeadModel) -> Vec<FlameParams> {
    let max_t = splits.iter().flat_map(|d| d.frames.iter().map(|f| f.timestep)).max().unwrap_or(0);
    let known = |t: usize| splits.iter().find_map(|d| d.flame_params.get(&t).cloned());
    let first = (0..=max_t).find_map(known).unwrap_or_else(|| FlameParams::zeros(head.n_shape(), head.n_expr()));
    (0..=max_t)
        .map(|t| {
            known(t).unwrap_or_else(|| FlameParams {
                shape: first.shape.clone(),
                static_offset: first.static_offset.clone(),
                ..FlameParams::zeros(head.n_shape(), head.n_expr())
            })
        })
        .collect()
}

/// The frames of a split as views; on a black background the white composite is redone with the mask.
fn views_of(ds: &Dataset, device: &Device, white: bool) -> anyhow::Result<Vec<View>> {
    let mut views = Vec::with_capacity(ds.len());
    for (i, frame) in ds.frames.iter().enumerate() {
        let img = ds.image(i)?;
        let rgb = img.rgb_over(white);
        let shape = [img.height as usize, img.width as usize, 3];
        views.push(View {
            camera: frame.camera,
            timestep: frame.timestep,
            image: Tensor::from_data(TensorData::new(rgb, shape), device),
            name: frame.image_path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default(),
        });
    }
    Ok(views)
}
