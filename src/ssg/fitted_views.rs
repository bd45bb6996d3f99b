//! A fitted avatar of a held-out subject seen from the generator's cameras, so `eval-prior` can put the inverted
//! prior's back views beside those of `fit`'s avatars on the same subject's capture (`capture --population-seed`).
//!
//! A run folder (its dataset from `run.json`) holds the avatar posed at its first training timestep as world-space PLYs (3DGS, or 2DGS for SurFhead)
//! (`baseline/point_cloud.ply`, the GaussianAvatars baseline, and `point_cloud.ply`, the final avatar). The
//! generator's cameras are placed around the head at that timestep ([`label_camera`]: the canonical frame moved
//! by the head's rigid pose, which the capture's tracked head parameters give), so the renders show the same side
//! of the same head as the generator's views of the canonical subject.

use std::path::Path;

use burn::prelude::*;
use rand::SeedableRng;

use crate::avatar::posed::read_posed_ply;
use crate::avatar::subject::load_subject;
use crate::avatar::Avatar;
use crate::data::population::GeneratorFrame;
use crate::head::HeadModel;
use crate::pipeline::avatarback::frames::label_camera;
use crate::splat::RenderOptions;

/// Renders (planar RGB in \[0, 1\], `resolution`²) of the PLY `ply` of the run at `run` from each label.
pub fn fitted_views(
    run: &Path,
    ply: &str,
    labels: &[[f32; 25]],
    frame: &GeneratorFrame,
    resolution: usize,
    device: &Device,
) -> anyhow::Result<Vec<Vec<f32>>> {
    let subject = load_subject(&crate::pipeline::run::recorded_inputs(run)?.0, HeadModel::procedural(device), true)?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let posed_by = Avatar::new(subject.head.clone(), &subject.flame, 0, &mut rng)?;
    let t0 = subject.train.iter().map(|v| v.timestep).min().unwrap_or(0);
    let (posed, degree) = read_posed_ply(&run.join(ply), device)?;
    let opts = RenderOptions { sh_degree: degree, ..RenderOptions::default() };
    let background = Tensor::<1>::ones([3], device);
    labels
        .iter()
        .map(|label| {
            let camera = label_camera(&posed_by, frame, t0, label, resolution as u32)
                .ok_or_else(|| anyhow::anyhow!("singular generator camera"))?;
            let hwc = posed.render(&camera, background.clone(), &opts, None).rgb;
            let planar = hwc.clamp(0.0, 1.0).permute([2, 0, 1]);
            Ok(planar.try_into_vec_as::<f32>().expect("f32 image"))
        })
        .collect()
}
