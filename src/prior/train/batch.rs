//! One training batch: which subjects and views a step reads (a pure function of the seed and the step, so a
//! resumed run draws exactly the batches an uninterrupted one would), and their targets as tensors.

use burn::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::data::population::PopulationImages;

/// The views of one step, grouped by subject.
#[derive(Debug, Clone, PartialEq)]
pub struct BatchPlan {
    /// Subject indices (into the population's seeds), one backbone pass each.
    pub subjects: Vec<usize>,
    /// View indices (into the population's views), `views_per_subject` per subject, in subject order.
    pub views: Vec<usize>,
}

/// Draws the batch of `step`: distinct subjects, and distinct views of each.
pub fn plan_batch(images: &PopulationImages, seed: u64, step: u64, subjects: usize, views: usize) -> BatchPlan {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ step.wrapping_mul(0x9e37_79b9_7f4a_7c15));
    let n_subjects = images.spec.subjects;
    let per_subject = images.len() / n_subjects.max(1);
    let chosen = distinct(&mut rng, n_subjects, subjects.min(n_subjects));
    let views = chosen
        .iter()
        .flat_map(|&s| {
            distinct(&mut rng, per_subject, views.min(per_subject)).into_iter().map(move |v| s * per_subject + v)
        })
        .collect();
    BatchPlan { subjects: chosen, views }
}

fn distinct(rng: &mut ChaCha8Rng, n: usize, k: usize) -> Vec<usize> {
    let mut picked: Vec<usize> = Vec::with_capacity(k);
    while picked.len() < k {
        let i = rng.random_range(0..n);
        if !picked.contains(&i) {
            picked.push(i);
        }
    }
    picked
}

/// Targets of a batch: images in \[−1, 1\] at the output and the raw resolution, coverage at the raw resolution,
/// and the cameras.
pub struct BatchTargets {
    /// \[B, 3, R, R\].
    pub image: Tensor<4>,
    /// \[B, 3, r, r\] (2×2 area average).
    pub image_raw: Tensor<4>,
    /// \[B, 1, r, r\] in \[0, 1\].
    pub mask_raw: Tensor<4>,
    /// \[B, 25\].
    pub labels: Tensor<2>,
}

/// Builds the targets of `views` on `device`.
pub fn targets(images: &PopulationImages, views: &[usize], device: &Device) -> BatchTargets {
    let r = images.spec.resolution;
    let b = views.len();
    let mut rgb = Vec::with_capacity(b * 3 * r * r);
    let mut alpha = Vec::with_capacity(b * r * r);
    let mut labels = Vec::with_capacity(b * 25);
    for &v in views {
        let (c, a) = images.view(v);
        rgb.extend(c.iter().map(|x| x * 2.0 - 1.0));
        alpha.extend(a);
        labels.extend_from_slice(&images.labels[v]);
    }
    let image = Tensor::<4>::from_data(TensorData::new(rgb, [b, 3, r, r]), device);
    let mask = Tensor::<4>::from_data(TensorData::new(alpha, [b, 1, r, r]), device);
    let half = |t: Tensor<4>| area_half(t);
    BatchTargets {
        image_raw: half(image.clone()),
        mask_raw: half(mask),
        image,
        labels: Tensor::from_data(TensorData::new(labels, [b, 25]), device),
    }
}

/// 2×2 area average of \[N, C, H, W\] (H, W even).
pub fn area_half(t: Tensor<4>) -> Tensor<4> {
    let [n, c, h, w] = t.dims();
    t.reshape([n, c, h / 2, 2, w / 2, 2]).mean_dim(5).mean_dim(3).reshape([n, c, h / 2, w / 2])
}
