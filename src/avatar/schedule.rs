//! GaussianAvatars' schedules: the log-linear decay of the position learning rate and the SH degree ramp.

/// lr(t) = exp((1 − τ)·ln lr₀ + τ·ln lr₁), τ = clip(t / max_steps, 0, 1) (GA `get_expon_lr_func` without delay).
pub fn expon_lr(step: u64, lr_init: f64, lr_final: f64, max_steps: u64) -> f64 {
    if lr_init == lr_final {
        return lr_init;
    }
    if lr_init <= 0.0 || lr_final <= 0.0 {
        return 0.0;
    }
    let tau = (step as f64 / max_steps.max(1) as f64).clamp(0.0, 1.0);
    ((1.0 - tau) * lr_init.ln() + tau * lr_final.ln()).exp()
}

/// Active SH degree at iteration `step` (1-based): +1 every `interval` iterations, up to `max_degree`.
pub fn sh_degree_at(step: u64, interval: u64, max_degree: u32) -> u32 {
    ((step / interval.max(1)) as u32).min(max_degree)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decay_hits_both_ends_and_the_geometric_middle() {
        assert!((expon_lr(0, 1e-2, 1e-4, 100) - 1e-2).abs() < 1e-12);
        assert!((expon_lr(100, 1e-2, 1e-4, 100) - 1e-4).abs() < 1e-12);
        assert!((expon_lr(500, 1e-2, 1e-4, 100) - 1e-4).abs() < 1e-12);
        assert!((expon_lr(50, 1e-2, 1e-4, 100) - 1e-3).abs() < 1e-12);
    }

    #[test]
    fn sh_ramp() {
        assert_eq!(sh_degree_at(999, 1000, 3), 0);
        assert_eq!(sh_degree_at(1000, 1000, 3), 1);
        assert_eq!(sh_degree_at(3000, 1000, 3), 3);
        assert_eq!(sh_degree_at(9000, 1000, 3), 3);
    }
}
