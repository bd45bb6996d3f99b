//! The opacity regulariser GaussianAvatars users add against semi-transparent floaters (`kind = "opacity"` in
//! `[[extra_losses]]`): over the primitives the iteration's camera sees, either the mean of 1 − σ(o) (`mode =
//! "towards_one"`, the default: every visible primitive is pushed to be opaque, so a stray one either earns its
//! place or is seen and corrected) or the mean binary entropy −σ log σ − (1 − σ) log(1 − σ) (`mode = "entropy"`:
//! opacities are pushed to 0 or 1, and the ones at 0 are then pruned by densification).

use burn::prelude::*;
use burn::tensor::activation::sigmoid;

use super::config::LossTermSpec;
use super::terms::{LossTerm, StepContext};

/// Which penalty.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OpacityMode {
    /// Mean of 1 − α.
    TowardsOne,
    /// Mean binary entropy of α.
    Entropy,
}

/// The opacity term.
#[derive(Debug, Clone)]
pub struct OpacityRegulariser {
    weight: f64,
    mode: OpacityMode,
}

impl OpacityRegulariser {
    /// Builds the term from its spec (`options.mode`: `"towards_one"` or `"entropy"`).
    pub fn from_spec(spec: &LossTermSpec) -> Result<Self, String> {
        if let Some(k) = spec.options.keys().find(|k| k.as_str() != "mode") {
            return Err(format!("opacity: unknown option {k:?}"));
        }
        let mode = match spec.options.get("mode").map(|v| v.as_str()) {
            None | Some(Some("towards_one")) => OpacityMode::TowardsOne,
            Some(Some("entropy")) => OpacityMode::Entropy,
            Some(_) => return Err("opacity: options.mode must be \"towards_one\" or \"entropy\"".into()),
        };
        Ok(Self { weight: spec.weight, mode })
    }

    /// The unweighted penalty of logit opacities `logits` over the primitives `visible` marks (1 or 0).
    pub fn penalty(&self, logits: Tensor<1>, visible: Tensor<1>) -> Tensor<1> {
        let count = visible.clone().sum().clamp_min(1.0);
        let alpha = sigmoid(logits);
        let per = match self.mode {
            OpacityMode::TowardsOne => alpha.neg().add_scalar(1.0),
            OpacityMode::Entropy => {
                let a = alpha.clamp(1e-6, 1.0 - 1e-6);
                let b = a.clone().neg().add_scalar(1.0);
                (a.clone() * a.log() + b.clone() * b.log()).neg()
            }
        };
        (per * visible).sum() / count
    }
}

impl LossTerm for OpacityRegulariser {
    fn name(&self) -> &str {
        "opacity"
    }

    fn weight(&self) -> f64 {
        self.weight
    }

    fn loss(&mut self, ctx: &StepContext, _params: &[Tensor<2>]) -> Option<Tensor<1>> {
        let visible = ctx.render.radii.clone().inner().greater_elem(0.0).float().autodiff();
        Some(self.penalty(ctx.posed.logit_opacities().clone(), visible))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn term(mode: &str) -> OpacityRegulariser {
        let spec: LossTermSpec =
            toml::from_str(&format!("kind = \"opacity\"\nweight = 0.1\noptions = {{ mode = \"{mode}\" }}")).unwrap();
        OpacityRegulariser::from_spec(&spec).unwrap()
    }

    /// The penalties equal their closed forms, count only visible primitives, and their gradients point the way
    /// the mode says (towards 1; away from ½ for the entropy).
    #[test]
    fn penalties_match_their_closed_forms_and_push_the_right_way() {
        let device = Device::flex().autodiff();
        let logits_v = [-2.0f32, 0.3, 1.5, 4.0];
        let visible = Tensor::<1>::from_floats([1.0, 1.0, 1.0, 0.0], &device);
        let sig = |x: f32| 1.0 / (1.0 + (-x).exp());
        for (mode, f) in [
            ("towards_one", (|a: f32| 1.0 - a) as fn(f32) -> f32),
            ("entropy", |a: f32| -(a * a.ln() + (1.0 - a) * (1.0 - a).ln())),
        ] {
            let logits = Tensor::<1>::from_floats(logits_v, &device).require_grad();
            let value = term(mode).penalty(logits.clone(), visible.clone());
            let expected = logits_v[..3].iter().map(|&x| f(sig(x))).sum::<f32>() / 3.0;
            assert!((value.clone().into_scalar::<f32>() - expected).abs() < 1e-6, "{mode}");
            let g = logits.grad(&value.backward()).unwrap().try_into_vec_as::<f32>().unwrap();
            assert_eq!(g[3], 0.0, "{mode}: an unseen primitive gets no gradient");
            if mode == "towards_one" {
                assert!(g[..3].iter().all(|&x| x < 0.0), "descent raises every visible opacity: {g:?}");
            } else {
                // Below ½ descent lowers the opacity, above ½ it raises it.
                assert!(g[0] > 0.0 && g[1] < 0.0 && g[2] < 0.0, "{g:?}");
            }
        }
        let bad: LossTermSpec = toml::from_str("kind = \"opacity\"\nweight = 0.1\noptions = { mode = \"x\" }").unwrap();
        assert!(OpacityRegulariser::from_spec(&bad).is_err());
    }
}
