//! The `reconstruct` stage: the baseline avatar (GaussianAvatars or SurFhead, as `[avatar]` says) trained on the
//! frontal views, through the shared training loop of [`super::training`].

use super::stage::{Stage, StageContext, StageOutcome};
use super::terms::build_terms;
use super::training::{run_training_stage, TrainingSpec};
use crate::avatar::hull::{seed_avatar, Seeding};
use crate::avatar::model::Avatar;
use crate::avatar::train::Trainer;

/// The GaussianAvatars reconstruction stage.
pub struct Reconstruct;

/// Name of the stage.
pub const NAME: &str = "reconstruct";

impl Stage for Reconstruct {
    fn name(&self) -> &str {
        NAME
    }

    fn run(&mut self, ctx: &mut StageContext) -> anyhow::Result<StageOutcome> {
        let trainer = new_trainer(ctx)?;
        let spec = TrainingSpec {
            stage: NAME,
            eval_views: &ctx.subject.val,
            eval_interval: ctx.config.eval.interval,
            checkpoint: ctx.config.checkpoint,
        };
        let trained = run_training_stage(ctx, &spec, trainer, serde_json::json!({}))?;
        if trained.outcome == StageOutcome::Completed {
            ctx.resources.history = Some(trained.history());
            ctx.resources.baseline = Some(trained.trainer.avatar.clone());
            ctx.resources.avatar = Some(trained.trainer.avatar);
        }
        Ok(trained.outcome)
    }
}

/// A trainer at iteration 0 for this run (same seed, same initialisation every time, so a checkpoint fits it).
pub fn new_trainer(ctx: &StageContext) -> anyhow::Result<Trainer> {
    let cfg = ctx.config;
    let subject = ctx.subject;
    let mut rng = Trainer::seeded_rng(cfg.seed);
    let avatar = match &ctx.resources.avatar {
        Some(a) => a.clone(),
        None => {
            let mut avatar = Avatar::with_kind(
                cfg.avatar.kind(),
                subject.head.clone(),
                &subject.flame,
                cfg.train.sh_degree,
                &mut rng,
            )
            .map_err(|e| {
                anyhow::anyhow!("cannot initialise the avatar: {e} (datasets tracked with FLAME need --head-model)")
            })?;
            match seed_avatar(&mut avatar, subject, &cfg.train.hull, cfg.seed)
                .map_err(|e| anyhow::anyhow!("[train.hull]: {e}"))?
            {
                Seeding::Skipped(why) => eprintln!("warning: [train.hull]: {why}"),
                Seeding::Seeded(points) if ctx.progress => {
                    eprintln!("reconstruct: {} primitives seeded on the masks' visual hull", points.len());
                }
                _ => {}
            }
            avatar
        }
    };
    if avatar.kind() != cfg.avatar.kind() {
        return Err(crate::error::input_error(
            "--init-from",
            format!("holds a {} avatar but the config trains {}", avatar.kind().label(), cfg.avatar.kind().label()),
        ));
    }
    let terms = build_terms(&cfg.extra_losses, &ctx.resources)
        .map_err(|e| crate::error::input_error("config", e.to_string()))?;
    let recipe = crate::avatar::train::Recipe { train: &cfg.train, render: &cfg.render };
    Trainer::new(avatar, recipe, subject.train.clone(), subject.extent, terms, rng).map_err(anyhow::Error::from)
}
