//! The `refine` stage: continues the avatar's training on the real views (GaussianAvatars' losses) plus the pseudo
//! back views through ASA (weight 0.01, s, r, t trained with Adam from lr 0.005 annealed to 0) and the head
//! regulariser 0.5·‖φ − φ_orig‖² on the fine-tuned head parameters, through the shared resumable training loop.
//! The learnt alignment is written as the stage's `Alignment` artifact.

use super::config::RefineConfig;
use crate::asa::{AlignedPseudoViewLoss, HeadRegulariser};
use crate::avatar::config::TrainConfig;
use crate::avatar::terms::{LossTerm, LrSchedule};
use crate::avatar::train::{background_color, Recipe, Trainer};
use crate::pipeline::artifacts::Alignment;
use crate::pipeline::stage::{stage_dir, Stage, StageContext, StageOutcome};
use crate::pipeline::terms::{build_terms, PseudoViewLoss};
use crate::pipeline::training::{run_training_stage, TrainingSpec};

/// Name of the stage.
pub const NAME: &str = "refine";

/// The stage.
pub struct Refine;

/// The training recipe of the refinement: the run's, for `cfg.iterations` more iterations, at the full SH degree,
/// with the head fine-tuned and no densification or opacity reset.
pub fn refine_recipe(train: &TrainConfig, cfg: &RefineConfig) -> TrainConfig {
    let mut t = train.clone();
    t.iterations = cfg.iterations.max(1);
    t.position_lr_max_steps = t.iterations;
    t.sh_increase_interval = 1;
    t.densify_from_iter = u64::MAX / 2;
    t.densify_until_iter = 0;
    t.opacity_reset_interval = u64::MAX / 2;
    t.finetune_head = true;
    t
}

fn terms(
    ctx: &StageContext,
    cfg: &RefineConfig,
    device: &burn::prelude::Device,
) -> anyhow::Result<Vec<Box<dyn LossTerm>>> {
    let avatar = ctx.resources.avatar.as_ref().ok_or_else(|| anyhow::anyhow!("refine needs an avatar"))?;
    let pseudo =
        ctx.resources.pseudo_views.as_ref().ok_or_else(|| anyhow::anyhow!("refine needs the synthesize stage"))?;
    let mut terms = build_terms(&ctx.config.extra_losses, &ctx.resources)
        .map_err(|e| crate::error::input_error("config", e.to_string()))?;
    let views = pseudo.to_views(device, background_color(ctx.config.train.white_background));
    if cfg.asa {
        let schedule = LrSchedule::Cosine { lr: cfg.asa_lr, min_lr: 0.0, steps: cfg.iterations.max(1) };
        terms.push(Box::new(AlignedPseudoViewLoss::new(
            cfg.pseudo_weight,
            views,
            Alignment::identity(),
            schedule,
            device,
        )));
    } else {
        terms.push(Box::new(PseudoViewLoss::from_views(cfg.pseudo_weight, views)));
    }
    terms.push(Box::new(HeadRegulariser::new(cfg.head_weight, avatar.head_values())));
    Ok(terms)
}

/// The alignment the trainer's ASA term holds (the identity without ASA).
fn alignment_of(trainer: &Trainer) -> Alignment {
    let term = trainer.terms().iter().find(|t| t.name() == "aligned_pseudo_views");
    term.map_or_else(Alignment::identity, |t| crate::asa::term::alignment_of(t.parameters()))
}

impl Stage for Refine {
    fn name(&self) -> &'static str {
        NAME
    }

    fn run(&mut self, ctx: &mut StageContext) -> anyhow::Result<StageOutcome> {
        let cfg = ctx.config.avatarback.refine.clone();
        let avatar = ctx.resources.avatar.clone().ok_or_else(|| anyhow::anyhow!("refine needs an avatar"))?;
        let device = avatar.head.device().clone();
        let train = refine_recipe(&ctx.config.train, &cfg);
        let recipe = Recipe { train: &train, render: &ctx.config.render };
        let rng = Trainer::seeded_rng(ctx.config.seed ^ 0xa5a5);
        let terms = terms(ctx, &cfg, &device)?;
        let subject = ctx.subject;
        let trainer = Trainer::new(avatar, recipe, subject.train.clone(), subject.extent, terms, rng)?;
        let spec = TrainingSpec {
            stage: NAME,
            eval_views: &subject.val,
            eval_interval: ctx.config.eval.interval,
            checkpoint: ctx.config.checkpoint,
        };
        let trained = run_training_stage(ctx, &spec, trainer, serde_json::json!({ "asa": cfg.asa }))?;
        if trained.outcome == StageOutcome::Completed {
            let alignment = alignment_of(&trained.trainer);
            alignment.save(&stage_dir(ctx.run_dir, NAME))?;
            ctx.resources.alignment = Some(alignment);
            ctx.resources.history = Some(trained.history());
            ctx.resources.avatar = Some(trained.trainer.avatar);
        }
        Ok(trained.outcome)
    }
}
