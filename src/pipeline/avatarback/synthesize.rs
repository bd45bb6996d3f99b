//! The `synthesize` stage: pseudo back views `G(w*, c_j)` of the subject-specific generator at azimuths 90°–270°
//! (step and elevations from the config) — the generator's own super-resolved image, or, with a refiner (a GCFSR
//! file), the refiner's restoration of the bicubic-enlarged raw image — each with the
//! generator's mask and its camera in the capture's world at the inversion's timestep. Writes the `PseudoViews`
//! artifact and `pseudo_views.png`, a contact sheet.

use burn::prelude::*;
use image::{GrayImage, Luma, RgbImage};

use super::frames::label_camera;
use crate::avatar::plot::contact_sheet;
use crate::pipeline::artifacts::{InvertedGenerator, PseudoView, PseudoViews};
use crate::pipeline::stage::{is_done, mark_done, round_name, stage_dir, Stage, StageContext, StageOutcome};
use crate::prior::camera::orbit_label;
use crate::prior::train::sheet::planar_to_image;
use crate::prior::Generator;
use crate::ssg::gcfsr::restore::restore_raw;
use crate::ssg::gcfsr::Gcfsr;
use crate::ssg::invert::engine::render_views;

/// Name of the stage.
pub const NAME: &str = "synthesize";

/// The stage, in round `round` of the loop (it reads the `ssg` stage of the same round).
pub struct Synthesize {
    /// Round of the closed loop.
    pub round: usize,
}

/// The tuned generator and latent of the artifact of the `ssg` stage of round `round`, on `device`.
pub fn subject_generator(
    ctx: &StageContext,
    artifact: &InvertedGenerator,
    round: usize,
    device: &Device,
) -> anyhow::Result<(Generator, Tensor<3>)> {
    let path = match &artifact.tuned {
        Some(t) => stage_dir(ctx.run_dir, &round_name(super::ssg::NAME, round)).join(t),
        None => artifact.base.clone(),
    };
    let g = Generator::load(&path, device)?;
    let [rows, wd] = artifact.latent_shape;
    let ws = Tensor::<3>::from_data(TensorData::new(artifact.latent.clone(), [1, rows, wd]), device);
    Ok((g, ws))
}

/// The refiner at `path`, which must restore to the generator's output side `res` (one line naming the file if not).
pub fn checked_refiner(path: &std::path::Path, res: usize, device: &Device) -> anyhow::Result<Gcfsr> {
    let r = Gcfsr::load(path, device)?;
    if r.config.out_size != res {
        let msg = format!("the refiner works at {}², the generator's views are {res}²", r.config.out_size);
        return Err(crate::error::input_error(path, msg));
    }
    Ok(r)
}

fn to_rgb(image: Tensor<4>, res: usize) -> RgbImage {
    let unit = image.detach().add_scalar(1.0).mul_scalar(0.5);
    planar_to_image(&unit.try_into_vec_as::<f32>().expect("f32 image"), res)
}

fn to_mask(mask: Tensor<4>, res: usize) -> GrayImage {
    let [_, _, r, _] = mask.dims();
    let m = mask.detach().try_into_vec_as::<f32>().expect("f32 mask");
    GrayImage::from_fn(res as u32, res as u32, |x, y| {
        let (sx, sy) = (x as usize * r / res, y as usize * r / res);
        Luma([(m[sy * r + sx].clamp(0.0, 1.0) * 255.0).round() as u8])
    })
}

impl Stage for Synthesize {
    fn name(&self) -> &str {
        NAME
    }

    fn run(&mut self, ctx: &mut StageContext) -> anyhow::Result<StageOutcome> {
        let name = round_name(NAME, self.round);
        let dir = stage_dir(ctx.run_dir, &name);
        if is_done(ctx.run_dir, &name) {
            ctx.resources.pseudo_views = Some(PseudoViews::load(&dir)?);
            return Ok(StageOutcome::Completed);
        }
        let avatar = ctx.resources.avatar.clone().ok_or_else(|| anyhow::anyhow!("synthesize needs an avatar"))?;
        let artifact =
            ctx.resources.generator.clone().ok_or_else(|| anyhow::anyhow!("synthesize needs the ssg stage first"))?;
        let cfg = ctx.config.avatarback.clone();
        let device = avatar.head.device().clone();
        let (g, ws) = subject_generator(ctx, &artifact, self.round, &device)?;
        let res = g.output_resolution();
        let refiner = cfg.refiner.as_ref().map(|p| checked_refiner(p, res, &device)).transpose()?;
        let t0 = artifact.settings["timestep"].as_u64().unwrap_or(0) as usize;
        let (pivot, radius) = (glam::Vec3::from(g.settings.avg_camera_pivot), g.settings.avg_camera_radius);
        let mut views = Vec::new();
        for (az, el) in cfg.synthesize.angles() {
            let label = orbit_label(az.to_radians(), el.to_radians(), pivot, radius);
            let c = Tensor::<2>::from_data(TensorData::new(label.to_vec(), [1, 25]), &device);
            let out = render_views(&g, ws.clone(), c);
            let image = match &refiner {
                Some(r) => restore_raw(r, out.image_raw, res)?,
                None => out.image,
            };
            let camera = label_camera(&avatar, &cfg.frame, t0, &label, res as u32)
                .ok_or_else(|| anyhow::anyhow!("synthesize: singular camera at azimuth {az}"))?;
            views.push(PseudoView {
                image: to_rgb(image, res),
                mask: to_mask(out.image_mask, res),
                camera,
                timestep: t0,
                azimuth_deg: az,
                pitch_deg: el,
            });
        }
        let pseudo = PseudoViews { views };
        std::fs::create_dir_all(&dir)?;
        pseudo.save(&dir)?;
        let frames: Vec<RgbImage> = pseudo.views.iter().map(|v| v.image.clone()).collect();
        crate::files::write_png(&dir.join("pseudo_views.png"), &contact_sheet(&frames, frames.len().min(9) as u32))?;
        let summary = serde_json::json!({ "views": pseudo.views.len(), "refiner": cfg.refiner, "round": self.round });
        mark_done(ctx.run_dir, &name, &summary)?;
        ctx.resources.pseudo_views = Some(pseudo);
        Ok(StageOutcome::Completed)
    }
}
