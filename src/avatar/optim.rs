//! Adam over plain tensors, one state per parameter tensor (PyTorch's update rule, GaussianAvatars' eps 1e-15).
//!
//! Gaussian tensors change size at densification (rows appended with zero moments, rows removed with their
//! moments), which burn's `Module` optimisers do not model; a hand-written state also makes checkpoints exact: a
//! group is its value, two moment tensors and a step count, all saved bit for bit.

use burn::prelude::*;

/// Adam hyper-parameters shared by all groups.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AdamConfig {
    /// First-moment decay β₁.
    pub beta1: f64,
    /// Second-moment decay β₂.
    pub beta2: f64,
    /// Denominator floor ε (GaussianAvatars: 1e-15).
    pub eps: f64,
}

impl Default for AdamConfig {
    fn default() -> Self {
        Self { beta1: 0.9, beta2: 0.999, eps: 1e-15 }
    }
}

/// One optimised tensor [rows, cols] with its Adam moments.
#[derive(Debug, Clone)]
pub struct ParamGroup {
    /// Name used in checkpoints and learning-rate tables.
    pub name: String,
    /// Current value (no autodiff association between steps).
    pub value: Tensor<2>,
    /// First moment, same shape as `value`.
    pub m: Tensor<2>,
    /// Second moment, same shape as `value`.
    pub v: Tensor<2>,
    /// Number of Adam steps taken (PyTorch keeps one count per parameter, unchanged by densification).
    pub step: u64,
}

impl ParamGroup {
    /// A fresh group with zero moments.
    pub fn new(name: impl Into<String>, value: Tensor<2>) -> Self {
        let m = value.zeros_like();
        let v = value.zeros_like();
        Self { name: name.into(), value, m, v, step: 0 }
    }

    /// Rows of the group.
    pub fn rows(&self) -> usize {
        self.value.dims()[0]
    }

    /// Columns of the group.
    pub fn cols(&self) -> usize {
        self.value.dims()[1]
    }

    /// One Adam step with learning rate `lr` from the gradient `grad` (same shape as the value).
    pub fn adam_step(&mut self, grad: Tensor<2>, lr: f64, cfg: &AdamConfig) {
        self.step += 1;
        let t = self.step as i32;
        let m = self.m.clone().mul_scalar(cfg.beta1) + grad.clone().mul_scalar(1.0 - cfg.beta1);
        let v = self.v.clone().mul_scalar(cfg.beta2) + (grad.clone() * grad).mul_scalar(1.0 - cfg.beta2);
        let bias1 = 1.0 - cfg.beta1.powi(t);
        let bias2 = 1.0 - cfg.beta2.powi(t);
        let denom = v.clone().sqrt().div_scalar(bias2.sqrt()).add_scalar(cfg.eps);
        let update = (m.clone() / denom).mul_scalar(lr / bias1);
        self.value = self.value.clone() - update;
        self.m = m;
        self.v = v;
    }

    /// Zeroes both moments (GaussianAvatars' opacity reset); the step count stays.
    pub fn reset_moments(&mut self) {
        self.m = self.m.zeros_like();
        self.v = self.v.zeros_like();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_step_moves_each_entry_by_the_learning_rate() {
        // With bias correction the first step is lr·g/|g| (eps negligible).
        let device = Device::flex();
        let value = Tensor::<2>::from_floats([[1.0, -2.0, 0.5]], &device);
        let mut g = ParamGroup::new("p", value);
        let grad = Tensor::<2>::from_floats([[3.0, -0.5, 0.0]], &device);
        g.adam_step(grad, 0.1, &AdamConfig::default());
        let v = g.value.try_into_vec_as::<f32>().unwrap();
        assert!((v[0] - 0.9).abs() < 1e-6 && (v[1] + 1.9).abs() < 1e-6 && (v[2] - 0.5).abs() < 1e-6, "{v:?}");
    }

    #[test]
    fn matches_a_scalar_reference_over_several_steps() {
        let device = Device::flex();
        let mut g = ParamGroup::new("p", Tensor::<2>::from_floats([[0.3]], &device));
        let cfg = AdamConfig { eps: 1e-8, ..Default::default() };
        let (mut p, mut m, mut v) = (0.3f64, 0.0f64, 0.0f64);
        for t in 1..=5 {
            let grad = 2.0 * p - 1.0; // d/dp of (p − 0.5)²
            g.adam_step(Tensor::<2>::from_floats([[grad as f32]], &device), 0.05, &cfg);
            m = 0.9 * m + 0.1 * grad;
            v = 0.999 * v + 0.001 * grad * grad;
            let m_hat = m / (1.0 - 0.9f64.powi(t));
            let denom = v.sqrt() / (1.0 - 0.999f64.powi(t)).sqrt() + 1e-8;
            p -= 0.05 * m_hat / denom;
        }
        let got = g.value.into_scalar::<f32>() as f64;
        assert!((got - p).abs() < 1e-5, "{got} vs {p}");
    }
}
