//! The `refine` stage: continues the avatar's training on the real views (GaussianAvatars' losses) plus the pseudo
//! back views through ASA (weight 0.01, s, r, t trained with Adam from lr 0.005 annealed to 0) and the head
//! regulariser 0.5·‖φ − φ_orig‖² on the fine-tuned head parameters, through the shared resumable training loop.
//! The learnt alignment is written as the stage's `Alignment` artifact.

use super::config::{RefineConfig, RefineMode};
use super::frames::{follow_head, timesteps_of};
use super::joint::{JointInputs, JointPseudoViewLoss, PseudoCamera};
use super::synthesize::{checked_refiner, subject_generator};
use crate::asa::{AlignedPseudoViewLoss, HeadRegulariser};
use crate::avatar::config::TrainConfig;
use crate::avatar::terms::{LossTerm, LrSchedule};
use crate::avatar::train::View;
use crate::avatar::train::{background_color, Recipe, Trainer};
use crate::pipeline::artifacts::Alignment;
use crate::pipeline::stage::{round_name, stage_dir, Stage, StageContext, StageOutcome};
use crate::pipeline::terms::{build_terms, PseudoViewLoss};
use crate::pipeline::training::{run_training_stage, TrainingSpec};
use crate::prior::camera::orbit_label;

/// Name of the stage.
pub const NAME: &str = "refine";

/// The stage, in round `round` of the loop.
pub struct Refine {
    /// Round of the closed loop.
    pub round: usize,
}

/// The training recipe of the refinement: the run's, for `cfg.iterations` more iterations, at the full SH degree,
/// with the head fine-tuned, no opacity reset, and density control only up to `cfg.densify_until`.
pub fn refine_recipe(train: &TrainConfig, cfg: &RefineConfig) -> TrainConfig {
    let mut t = train.clone();
    t.iterations = cfg.iterations.max(1);
    t.position_lr_max_steps = t.iterations;
    t.sh_increase_interval = 1;
    // From 0, so the white-background opacity reset (at `densify_from_iter`) never fires.
    t.densify_from_iter = 0;
    t.densify_until_iter = cfg.densify_until;
    t.opacity_reset_interval = u64::MAX / 2;
    t.finetune_head = true;
    // The baseline has been through SurFhead's geometry-loss warm-up, so refinement keeps them on throughout.
    t.surfel.normal_from_iter = 0;
    t.surfel.dist_from_iter = 0;
    t
}

/// The loss terms: the config's extra terms, the pseudo views (through ASA, which starts from the alignment an
/// earlier round learnt, or the identity), and the head regulariser towards the baseline's head parameters.
fn terms(
    ctx: &StageContext,
    cfg: &RefineConfig,
    round: usize,
    device: &burn::prelude::Device,
) -> anyhow::Result<Vec<Box<dyn LossTerm>>> {
    let avatar = ctx.resources.avatar.as_ref().ok_or_else(|| anyhow::anyhow!("refine needs an avatar"))?;
    let pseudo =
        ctx.resources.pseudo_views.as_ref().ok_or_else(|| anyhow::anyhow!("refine needs the synthesize stage"))?;
    let mut terms = build_terms(&ctx.config.extra_losses, &ctx.resources)
        .map_err(|e| crate::error::input_error("config", e.to_string()))?;
    let start = ctx.resources.alignment.unwrap_or_else(Alignment::identity);
    let asa_schedule = LrSchedule::Cosine { lr: cfg.asa_lr, min_lr: 0.0, steps: cfg.iterations.max(1) };
    if cfg.mode == RefineMode::Joint {
        let inputs = joint_inputs(ctx, round, pseudo, start, device)?;
        let res = inputs.cameras.first().map_or(0, |c| c.camera.width as usize);
        let k = ctx.config.avatarback.supersample_for(res as u32);
        let term = JointPseudoViewLoss::new(cfg.pseudo_weight, cfg.joint, inputs, asa_schedule, res);
        terms.push(Box::new(term.with_supersample(k)));
        let original = ctx.resources.baseline.as_ref().unwrap_or(avatar);
        terms.push(Box::new(HeadRegulariser::new(cfg.head_weight, original.head_values())));
        return Ok(terms);
    }
    let views = pseudo.to_views(device, background_color(ctx.config.train.white_background));
    let views =
        if cfg.all_timesteps { at_every_timestep(avatar, &views, &timesteps_of(&ctx.subject.train)) } else { views };
    let k = ctx.config.avatarback.supersample_for(views.first().map_or(0, |v| v.camera.width));
    if cfg.asa {
        let term = AlignedPseudoViewLoss::new(cfg.pseudo_weight, views, start, asa_schedule, device);
        terms.push(Box::new(term.with_supersample(k)));
    } else {
        let term = PseudoViewLoss::from_views(cfg.pseudo_weight, views);
        terms.push(Box::new(term.with_supersample(k)));
    }
    let original = ctx.resources.baseline.as_ref().unwrap_or(avatar);
    terms.push(Box::new(HeadRegulariser::new(cfg.head_weight, original.head_values())));
    Ok(terms)
}

/// Each pseudo view at every training timestep, its camera moved with the head's rigid pose (the generator frame
/// is the head's), in view-major order.
fn at_every_timestep(avatar: &crate::avatar::Avatar, views: &[View], timesteps: &[usize]) -> Vec<View> {
    views
        .iter()
        .flat_map(|v| {
            timesteps.iter().map(move |&t| View {
                camera: follow_head(avatar, &v.camera, v.timestep, t),
                timestep: t,
                name: format!("{} t{t}", v.name),
                image: v.image.clone(),
            })
        })
        .collect()
}

/// What the joint term renders with: the generator and latent of this round's `ssg`, the refiner, the pseudo
/// cameras of `synthesize` (their labels recomputed from their angles) and the inversion's real views as anchor.
fn joint_inputs(
    ctx: &StageContext,
    round: usize,
    pseudo: &crate::pipeline::artifacts::PseudoViews,
    start: Alignment,
    device: &burn::prelude::Device,
) -> anyhow::Result<JointInputs> {
    let cfg = &ctx.config.avatarback;
    let artifact = ctx.resources.generator.as_ref().ok_or_else(|| anyhow::anyhow!("joint refine needs ssg first"))?;
    let ad = device.clone().autodiff();
    let (generator, ws) = subject_generator(ctx, artifact, round, &ad)?;
    let res = generator.output_resolution();
    let refiner = cfg.refiner.as_ref().map(|p| checked_refiner(p, res, &ad)).transpose()?;
    let (pivot, radius) = (glam::Vec3::from(generator.settings.avg_camera_pivot), generator.settings.avg_camera_radius);
    let avatar = ctx.resources.avatar.as_ref().ok_or_else(|| anyhow::anyhow!("refine needs an avatar"))?;
    let all = timesteps_of(&ctx.subject.train);
    let cameras = pseudo
        .views
        .iter()
        .flat_map(|v| {
            let label = orbit_label(v.azimuth_deg.to_radians(), v.pitch_deg.to_radians(), pivot, radius);
            let timesteps = if cfg.refine.all_timesteps { all.clone() } else { vec![v.timestep] };
            timesteps.into_iter().map(move |t| PseudoCamera {
                label,
                camera: follow_head(avatar, &v.camera, v.timestep, t),
                timestep: t,
            })
        })
        .collect();
    let t0 = artifact.settings["timestep"].as_u64().unwrap_or(0) as usize;
    let anchors = super::ssg::real_views(ctx, avatar, &generator, t0);
    Ok(JointInputs { generator, ws, refiner, cameras, anchors, start })
}

/// The alignment the trainer's ASA term holds (the identity without ASA).
fn alignment_of(trainer: &Trainer) -> Alignment {
    let term = trainer.terms().iter().find(|t| ["aligned_pseudo_views", "joint_pseudo_views"].contains(&t.name()));
    term.map_or_else(Alignment::identity, |t| crate::asa::term::alignment_of(&t.parameters()[..3]))
}

impl Stage for Refine {
    fn name(&self) -> &str {
        NAME
    }

    fn run(&mut self, ctx: &mut StageContext) -> anyhow::Result<StageOutcome> {
        let cfg = ctx.config.avatarback.refine.clone();
        let avatar = ctx.resources.avatar.clone().ok_or_else(|| anyhow::anyhow!("refine needs an avatar"))?;
        let device = avatar.head.device().clone();
        let train = refine_recipe(&ctx.config.train, &cfg);
        let recipe = Recipe { train: &train, render: &ctx.config.render };
        let name = round_name(NAME, self.round);
        let rng = Trainer::seeded_rng(ctx.config.seed ^ 0xa5a5 ^ ((self.round as u64 - 1) << 20));
        let terms = terms(ctx, &cfg, self.round, &device)?;
        let subject = ctx.subject;
        let trainer = Trainer::new(avatar, recipe, subject.train.clone(), subject.extent, terms, rng)?;
        let spec = TrainingSpec {
            stage: &name,
            eval_views: &subject.val,
            eval_interval: ctx.config.eval.interval,
            checkpoint: ctx.config.checkpoint,
        };
        let trained = run_training_stage(
            ctx,
            &spec,
            trainer,
            serde_json::json!({ "asa": cfg.asa, "mode": cfg.mode, "round": self.round }),
        )?;
        if trained.outcome == StageOutcome::Completed {
            let alignment = alignment_of(&trained.trainer);
            alignment.save(&stage_dir(ctx.run_dir, &name))?;
            ctx.resources.alignment = Some(alignment);
            ctx.resources.history = Some(trained.history());
            ctx.resources.avatar = Some(trained.trainer.avatar);
        }
        Ok(trained.outcome)
    }
}
