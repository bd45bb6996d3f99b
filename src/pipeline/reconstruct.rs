//! The `reconstruct` stage: the baseline avatar (GaussianAvatars or SurFhead, as `[avatar]` says) trained on the
//! frontal views, through the shared training loop of [`super::training`].

use super::stage::{Stage, StageContext, StageOutcome};
use super::terms::build_terms;
use super::training::{run_training_stage, TrainingSpec};
use crate::avatar::hull::{hull_surface_points, HullConfig, MaskedView};
use crate::avatar::model::Avatar;
use crate::avatar::subject::Subject;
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
            seed_hull_gaussians(&mut avatar, subject, &cfg.train.hull, cfg.seed)?;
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

/// Adds the visual hull's Gaussians (`[train.hull]`) to a fresh avatar: the hull carved by the training views of
/// the first timestep and seen from them, bound at that timestep.
fn seed_hull_gaussians(avatar: &mut Avatar, subject: &Subject, hull: &HullConfig, seed: u64) -> anyhow::Result<()> {
    if hull.points == 0 {
        return Ok(());
    }
    if avatar.kind().is_surfhead() {
        eprintln!("warning: [train.hull] seeding is implemented for GaussianAvatars avatars only; the SurFhead avatar starts without seeds");
        return Ok(());
    }
    let Some(t0) = subject.train.iter().map(|v| v.timestep).min() else { return Ok(()) };
    // A dataset without fg_masks reads as all foreground, which would carve nothing and seed the grid's edge.
    if subject.train_masks.iter().all(|m| m.iter().all(|&x| x >= 1.0)) {
        eprintln!("warning: [train.hull] needs foreground masks (fg_masks/); the dataset has none, so no Gaussians are seeded");
        return Ok(());
    }
    let rgb: Vec<Vec<f32>> =
        subject.train.iter().map(|v| v.image.clone().try_into_vec_as::<f32>().expect("f32")).collect();
    let views: Vec<MaskedView> = subject
        .train
        .iter()
        .zip(&subject.train_masks)
        .zip(&rgb)
        .filter(|((v, _), _)| v.timestep == t0)
        .map(|((v, mask), rgb)| MaskedView { camera: &v.camera, mask, rgb })
        .collect();
    let params = avatar.head_params_at(&avatar.head_values(), t0);
    let head: Vec<glam::Vec3> =
        crate::head::vertices_to_host(avatar.head.forward(&params)).into_iter().map(glam::Vec3::from).collect();
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(seed ^ 0x4855_4c4c);
    let points = hull_surface_points(&views, &views, &head, hull, &mut rng);
    let seeds: Vec<_> = points.iter().map(|p| (p.position, p.colour)).collect();
    avatar
        .add_bound_points(&seeds, hull.voxel, t0)
        .map_err(|e| crate::error::input_error("[train.hull]", e.to_string()))
}
