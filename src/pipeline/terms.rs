//! The registry of extra loss terms: builds the `[[extra_losses]]` of a config into [`LossTerm`]s, handing each
//! kind the resources earlier stages produced (pseudo views, an alignment), not only its TOML options.
//!
//! Kinds: `alpha_coverage` (the avatar's mask term), `opacity` (the opacity regulariser against floaters,
//! `avatar::opacity_term`), `pseudo_views` (L1 against the pseudo views of an earlier
//! stage, one view per iteration in a fixed cycle), `aligned_pseudo_views` (the same through ASA's learnable
//! similarity, which the term trains; options `lr` (0.005), `min_lr` (0), `anneal_steps` (3000): Adam with cosine
//! annealing, starting from an earlier stage's alignment or the identity) and `head_regulariser` (‖φ − φ_orig‖² on
//! the fine-tuned head parameters, φ_orig = the avatar's values when the term is built). Both pseudo-view kinds take
//! `supersample` (1–8, default 1): the avatar drawn that many times finer and averaged down to the views' pixels,
//! as `refine` draws it (`[avatarback] supersample`). New kinds register in [`build_term`].

use burn::prelude::*;

use super::artifacts::PseudoViews;
use super::resources::Resources;
use crate::asa::{AlignedPseudoViewLoss, HeadRegulariser};
use crate::avatar::config::LossTermSpec;
use crate::avatar::opacity_term::OpacityRegulariser;
use crate::avatar::terms::{AlphaCoverage, LossTerm, LrSchedule, StepContext};
use crate::avatar::train::{background_color, View};
use crate::metrics::l1_loss;
use crate::tensor_ops::box_downsample;

/// Kinds this build knows.
pub const KNOWN_TERMS: [&str; 5] =
    ["alpha_coverage", "opacity", "pseudo_views", "aligned_pseudo_views", "head_regulariser"];

/// Why a loss term cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TermError {
    /// No such kind.
    #[error("unknown loss term kind {kind:?} (known: {known})")]
    UnknownKind {
        /// The kind in the config.
        kind: String,
        /// The registered kinds.
        known: String,
    },
    /// The weight is NaN or infinite.
    #[error("loss term {0:?}: weight must be finite")]
    NonFiniteWeight(String),
    /// An option is unknown or has the wrong type.
    #[error("{0}")]
    BadOption(String),
    /// The term needs something an earlier stage makes.
    #[error("loss term {kind:?} needs {what}, which no earlier stage of this run produced")]
    MissingResource {
        /// The kind.
        kind: String,
        /// What is missing.
        what: &'static str,
    },
}

/// Builds the terms named in the config.
pub fn build_terms(specs: &[LossTermSpec], resources: &Resources) -> Result<Vec<Box<dyn LossTerm>>, TermError> {
    specs.iter().map(|s| build_term(s, resources)).collect()
}

/// Builds one term from its spec; unknown kinds, bad options and missing resources are errors.
pub fn build_term(spec: &LossTermSpec, resources: &Resources) -> Result<Box<dyn LossTerm>, TermError> {
    if !spec.weight.is_finite() {
        return Err(TermError::NonFiniteWeight(spec.kind.clone()));
    }
    match spec.kind.as_str() {
        "alpha_coverage" => Ok(Box::new(AlphaCoverage::from_spec(spec).map_err(TermError::BadOption)?)),
        "opacity" => Ok(Box::new(OpacityRegulariser::from_spec(spec).map_err(TermError::BadOption)?)),
        "pseudo_views" => {
            let views = resources
                .pseudo_views
                .as_ref()
                .ok_or(TermError::MissingResource { kind: spec.kind.clone(), what: "pseudo views" })?;
            Ok(Box::new(PseudoViewLoss::new(spec, views, resources)?))
        }
        "aligned_pseudo_views" => aligned_pseudo_views(spec, resources),
        "head_regulariser" => {
            if let Some(k) = spec.options.keys().next() {
                return Err(TermError::BadOption(format!("head_regulariser: unknown option {k:?}")));
            }
            let avatar = resources
                .avatar
                .as_ref()
                .ok_or(TermError::MissingResource { kind: spec.kind.clone(), what: "an avatar" })?;
            Ok(Box::new(HeadRegulariser::new(spec.weight, avatar.head_values())))
        }
        other => Err(TermError::UnknownKind { kind: other.to_string(), known: KNOWN_TERMS.join(", ") }),
    }
}

fn float_option(spec: &LossTermSpec, key: &str, default: f64) -> Result<f64, TermError> {
    match spec.options.get(key) {
        None => Ok(default),
        Some(v) => {
            v.as_float().or_else(|| v.as_integer().map(|i| i as f64)).filter(|x| x.is_finite() && *x >= 0.0).ok_or_else(
                || TermError::BadOption(format!("{}: options.{key} must be a non-negative number", spec.kind)),
            )
        }
    }
}

/// The `supersample` option of the pseudo-view kinds: an integer 1–8, default 1.
fn supersample_option(spec: &LossTermSpec) -> Result<usize, TermError> {
    match spec.options.get("supersample") {
        None => Ok(1),
        Some(v) => v.as_integer().filter(|k| (1..=8).contains(k)).map(|k| k as usize).ok_or_else(|| {
            TermError::BadOption(format!("{}: options.supersample must be an integer from 1 to 8", spec.kind))
        }),
    }
}

fn aligned_pseudo_views(spec: &LossTermSpec, resources: &Resources) -> Result<Box<dyn LossTerm>, TermError> {
    let known = ["lr", "min_lr", "anneal_steps", "white_background", "supersample"];
    if let Some(k) = spec.options.keys().find(|k| !known.contains(&k.as_str())) {
        return Err(TermError::BadOption(format!("aligned_pseudo_views: unknown option {k:?}")));
    }
    let pseudo = resources
        .pseudo_views
        .as_ref()
        .filter(|p| !p.views.is_empty())
        .ok_or(TermError::MissingResource { kind: spec.kind.clone(), what: "pseudo views" })?;
    let white = match spec.options.get("white_background") {
        None => true,
        Some(v) => {
            v.as_bool().ok_or(TermError::BadOption("aligned_pseudo_views: white_background is a bool".into()))?
        }
    };
    let schedule = LrSchedule::Cosine {
        lr: float_option(spec, "lr", 0.005)?,
        min_lr: float_option(spec, "min_lr", 0.0)?,
        steps: float_option(spec, "anneal_steps", 3000.0)? as u64,
    };
    let device = resources.avatar.as_ref().map_or_else(Device::flex, |a| a.head.device().clone());
    let views = pseudo.to_views(&device, background_color(white));
    let start = resources.alignment.unwrap_or_default();
    let term = AlignedPseudoViewLoss::new(spec.weight, views, start, schedule, &device);
    Ok(Box::new(term.with_supersample(supersample_option(spec)?)))
}

/// L1 between the avatar rendered at a pseudo view's camera (and timestep) and the pseudo image; iteration k uses
/// view (k − 1) mod n, so the term is deterministic and resumes exactly.
pub struct PseudoViewLoss {
    weight: f64,
    views: Vec<View>,
    supersample: usize,
}

impl PseudoViewLoss {
    /// A term over prepared training views.
    pub fn from_views(weight: f64, views: Vec<View>) -> Self {
        Self { weight, views, supersample: 1 }
    }

    /// The same term rendering the avatar `k` times finer than each pseudo view and box-filtering it down to the
    /// view's pixels (`k` = 1: at the view's own resolution).
    pub fn with_supersample(mut self, k: usize) -> Self {
        self.supersample = k.max(1);
        self
    }

    fn new(spec: &LossTermSpec, pseudo: &PseudoViews, resources: &Resources) -> Result<Self, TermError> {
        if let Some(k) = spec.options.keys().find(|k| !["white_background", "supersample"].contains(&k.as_str())) {
            return Err(TermError::BadOption(format!("pseudo_views: unknown option {k:?}")));
        }
        let white = match spec.options.get("white_background") {
            None => true,
            Some(v) => v.as_bool().ok_or(TermError::BadOption("pseudo_views: white_background is a bool".into()))?,
        };
        let device = match &resources.avatar {
            Some(a) => a.head.device().clone(),
            None => Device::flex(),
        };
        if pseudo.views.is_empty() {
            return Err(TermError::MissingResource { kind: spec.kind.clone(), what: "at least one pseudo view" });
        }
        let views = pseudo.to_views(&device, background_color(white));
        Ok(Self::from_views(spec.weight, views).with_supersample(supersample_option(spec)?))
    }
}

impl LossTerm for PseudoViewLoss {
    fn name(&self) -> &str {
        "pseudo_views"
    }

    fn weight(&self) -> f64 {
        self.weight
    }

    fn loss(&mut self, ctx: &StepContext, _params: &[Tensor<2>]) -> Option<Tensor<1>> {
        let view = &self.views[((ctx.step - 1) % self.views.len() as u64) as usize];
        let k = self.supersample;
        let out = ctx.render_counted_view(view.timestep, &view.camera.scaled(k as f32), self.weight);
        Some(l1_loss(box_downsample(out.rgb, k), view.image.clone().autodiff()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(kind: &str, options: &str) -> LossTermSpec {
        LossTermSpec { kind: kind.into(), weight: 0.1, options: toml::from_str(options).unwrap() }
    }

    #[test]
    fn kinds_options_and_resources_are_checked() {
        let none = Resources::default();
        assert_eq!(build_term(&spec("alpha_coverage", "two_sided = true"), &none).unwrap().name(), "alpha_coverage");
        let bad = build_term(&spec("alpha_coverage", "two_sided = \"yes\""), &none).err().unwrap();
        assert!(matches!(bad, TermError::BadOption(ref m) if m.contains("two_sided")), "{bad}");
        let unknown = build_term(&spec("alpha_coverage", "thresh = 0.1"), &none).err().unwrap();
        assert!(unknown.to_string().contains("thresh"), "{unknown}");
        let missing = build_term(&spec("pseudo_views", ""), &none).err().unwrap();
        assert!(matches!(missing, TermError::MissingResource { what: "pseudo views", .. }), "{missing}");
        let kind = build_term(&spec("teleport", ""), &none).err().unwrap();
        assert!(kind.to_string().contains("alpha_coverage, opacity, pseudo_views, aligned_pseudo_views"), "{kind}");
        let missing = build_term(&spec("aligned_pseudo_views", "lr = 0.01"), &none).err().unwrap();
        assert!(matches!(missing, TermError::MissingResource { what: "pseudo views", .. }), "{missing}");
        let missing = build_term(&spec("head_regulariser", ""), &none).err().unwrap();
        assert!(matches!(missing, TermError::MissingResource { what: "an avatar", .. }), "{missing}");
        for (options, ok) in
            [("", Some(1)), ("supersample = 4", Some(4)), ("supersample = 0", None), ("supersample = 2.5", None)]
        {
            let got = supersample_option(&spec("pseudo_views", options)).ok();
            assert_eq!(got, ok, "pseudo_views options {options:?}");
        }
        let nan = LossTermSpec { weight: f64::NAN, ..spec("alpha_coverage", "") };
        assert!(matches!(build_term(&nan, &none), Err(TermError::NonFiniteWeight(_))));
    }
}
