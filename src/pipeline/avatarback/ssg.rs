//! The `ssg` stage: the Subject-specific Generator. Inverts the generator prior on the hybrid set — real frontal
//! views of the subject plus renders of the current avatar at novel views — with every camera in the generator
//! frame, and hands the latent and the tuned generator to the next stage.
//!
//! Real views are reframed onto the generator's orbit (`ssg::invert::views::view_from_camera`); the avatar renders
//! are made directly at generator cameras placed around the head at the first training timestep. The inversion is
//! deterministic, so an interrupted stage simply runs again from the start; a completed one reloads its artifact.

use std::path::Path;

use burn::prelude::*;

use super::frames::{label_camera, world_to_generator};
use crate::avatar::train::View;
use crate::avatar::Avatar;
use crate::pipeline::artifacts::InvertedGenerator;
use crate::pipeline::stage::{is_done, mark_done, stage_dir, Stage, StageContext, StageOutcome};
use crate::prior::camera::orbit_label;
use crate::prior::Generator;
use crate::ssg::invert::outputs::write_inversion;
use crate::ssg::invert::views::{view_from_camera, Orbit};
use crate::ssg::invert::{invert, InversionStep, InversionView};
use crate::tensor_ops::box_downsample;

/// Name of the stage.
pub const NAME: &str = "ssg";

/// The stage, in round `round` of the loop (1 = the first inversion, on the baseline's renders).
pub struct Ssg {
    /// Round of the closed loop.
    pub round: usize,
}

impl Ssg {
    fn folder(&self) -> String {
        crate::pipeline::stage::round_name(NAME, self.round)
    }
}

/// Loads the configured prior on the autodiff twin of the avatar's device.
pub fn load_prior(path: &Path, avatar: &Avatar) -> anyhow::Result<Generator> {
    Generator::load(path, &avatar.head.device().clone().autodiff())
}

/// The generator's camera orbit.
fn orbit(g: &Generator) -> Orbit {
    Orbit { pivot: glam::Vec3::from(g.settings.avg_camera_pivot), radius: g.settings.avg_camera_radius }
}

fn interleaved(image: &Tensor<3>) -> Vec<f32> {
    image.clone().try_into_vec_as::<f32>().expect("f32 image")
}

/// The hybrid set: `real` views of timestep `t0` spread over the rig, then the avatar at the configured azimuths.
pub fn hybrid_views(ctx: &StageContext, avatar: &Avatar, g: &Generator, t0: usize) -> Vec<InversionView> {
    let mut out = real_views(ctx, avatar, g, t0);
    out.extend(avatar_views(ctx, avatar, g, t0));
    out
}

/// `ssg.real_views` real views of timestep `t0`, spread over the rig, resampled into the generator's framing.
pub fn real_views(ctx: &StageContext, avatar: &Avatar, g: &Generator, t0: usize) -> Vec<InversionView> {
    let cfg = &ctx.config.avatarback;
    let res = g.output_resolution();
    let to_gen = world_to_generator(avatar, &cfg.frame, t0);
    let frame_views: Vec<&View> = ctx.subject.train.iter().filter(|v| v.timestep == t0).collect();
    let n = cfg.ssg.real_views.min(frame_views.len());
    (0..n)
        .map(|i| {
            let v = frame_views[i * frame_views.len() / n.max(1)];
            view_from_camera(&v.name, &interleaved(&v.image), None, &v.camera, to_gen, orbit(g), res, [1.0; 3])
        })
        .collect()
}

/// Renders of the avatar at timestep `t0` from generator cameras at `ssg.hybrid_azimuths`, made
/// `ssg.hybrid_supersample` times finer and box-filtered to the generator's pixels.
fn avatar_views(ctx: &StageContext, avatar: &Avatar, g: &Generator, t0: usize) -> Vec<InversionView> {
    let cfg = &ctx.config.avatarback;
    let res = g.output_resolution();
    let to_gen = world_to_generator(avatar, &cfg.frame, t0);
    let mut out = Vec::new();
    let (pivot, radius) = (glam::Vec3::from(g.settings.avg_camera_pivot), g.settings.avg_camera_radius);
    let background = Tensor::<1>::ones([3], avatar.head.device());
    let opts = crate::pipeline::outputs::final_render_options(ctx.config);
    let posed = avatar.pose_current(t0);
    for &az in &cfg.ssg.hybrid_azimuths {
        let label = orbit_label(az.to_radians(), cfg.ssg.hybrid_elevation.to_radians(), pivot, radius);
        let Some(camera) = label_camera(avatar, &cfg.frame, t0, &label, res as u32) else { continue };
        let k = cfg.ssg.hybrid_supersample;
        let rgb = box_downsample(posed.render(&camera.scaled(k as f32), background.clone(), &opts, None).rgb, k);
        let name = format!("avatar {az}°");
        let mut view = view_from_camera(&name, &interleaved(&rgb), None, &camera, to_gen, orbit(g), res, [1.0; 3]);
        view.label = label;
        out.push(view);
    }
    out
}

impl Stage for Ssg {
    fn name(&self) -> &str {
        NAME
    }

    fn run(&mut self, ctx: &mut StageContext) -> anyhow::Result<StageOutcome> {
        let name = self.folder();
        let dir = stage_dir(ctx.run_dir, &name);
        if is_done(ctx.run_dir, &name) {
            ctx.resources.generator = Some(InvertedGenerator::load(&dir)?);
            return Ok(StageOutcome::Completed);
        }
        let avatar = ctx
            .resources
            .avatar
            .clone()
            .ok_or_else(|| anyhow::anyhow!("ssg needs an avatar: run reconstruct first"))?;
        let cfg = ctx.config.avatarback.clone();
        let g = load_prior(&cfg.prior, &avatar)?;
        let t0 = ctx.subject.train.iter().map(|v| v.timestep).min().unwrap_or(0);
        let views = hybrid_views(ctx, &avatar, &g, t0);
        anyhow::ensure!(!views.is_empty(), "ssg: no views to invert (real_views = 0 and no hybrid azimuths)");
        let inv_cfg = &cfg.ssg.invert;
        let bar = crate::progress::bar(ctx.progress, &name, (inv_cfg.latent.steps + inv_cfg.weights.steps) as u64, 0);
        let mut on_step = |s: &InversionStep| {
            bar.inc(1);
            bar.set_message(format!("stage {} loss {:.4}", s.stage, s.loss));
        };
        let inv = invert(g, &views, inv_cfg, &mut on_step)?;
        bar.finish_and_clear();
        std::fs::create_dir_all(&dir)?;
        write_inversion(&dir, &inv, &views)?;
        let [_, rows, wd] = inv.ws.dims();
        let artifact = InvertedGenerator {
            base: cfg.prior.clone(),
            tuned: Some("generator.safetensors".into()),
            latent: inv.ws.clone().try_into_vec_as::<f32>().expect("f32 latent"),
            latent_shape: [rows, wd],
            settings: serde_json::json!({ "timestep": t0, "views": views.len(), "round": self.round, "invert": inv_cfg }),
        };
        artifact.save(&dir)?;
        let final_loss = inv.per_view.iter().map(|(_, l)| l).sum::<f64>() / inv.per_view.len().max(1) as f64;
        let summary = serde_json::json!({ "views": views.len(), "mean_final_loss": final_loss, "round": self.round });
        mark_done(ctx.run_dir, &name, &summary)?;
        ctx.resources.generator = Some(artifact);
        Ok(StageOutcome::Completed)
    }
}
