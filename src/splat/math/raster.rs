//! Per-pixel compositing maths: the Gaussian power at a pixel, the 1/255 alpha cut-off (hard, or the C¹ band used
//! by finite-difference tests) and the early-stop rule on the transmittance.

use crate::splat::op::StopRule;

/// Alpha below which a splat is skipped at a pixel.
pub const ALPHA_THRESHOLD: f32 = 1.0 / 255.0;
/// Transmittance at which compositing stops.
pub const T_STOP: f32 = 1e-4;

/// The alpha a splat contributes at a pixel, with the hard or smooth 1/255 cut-off.
/// Returns `(alpha_used, d alpha_used / d alpha)`, or `None` when the splat is skipped.
#[inline]
pub fn cutoff(alpha: f32, band: f32) -> Option<(f32, f32)> {
    if band <= 0.0 {
        return if alpha >= ALPHA_THRESHOLD { Some((alpha, 1.0)) } else { None };
    }
    let lo = ALPHA_THRESHOLD - band;
    if !(alpha > lo) {
        return None;
    }
    let s = ((alpha - lo) / (2.0 * band)).min(1.0);
    let h = s * s * (3.0 - 2.0 * s);
    let dh = if s < 1.0 { 6.0 * s * (1.0 - s) / (2.0 * band) } else { 0.0 };
    Some((alpha * h, h + alpha * dh))
}

/// Whether compositing stops before a splat that would leave transmittance `t_next`.
#[inline]
pub fn stops(t_next: f32, rule: StopRule) -> bool {
    match rule {
        StopRule::Less => t_next < T_STOP,
        StopRule::LessEqual => t_next <= T_STOP,
    }
}

/// σ = ½(Qa dx² + Qc dy²) + Qb dx dy for the offset d = μ₂ − p.
#[inline]
pub fn gaussian_power(conic: [f32; 3], dx: f32, dy: f32) -> f32 {
    0.5 * (conic[0] * dx * dx + conic[2] * dy * dy) + conic[1] * dx * dy
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn smooth_cutoff_is_continuous_and_matches_hard_cutoff_far_from_the_band() {
        assert_eq!(cutoff(0.5, 0.0), Some((0.5, 1.0)));
        assert_eq!(cutoff(0.001, 0.0), None);
        let (a, _) = cutoff(0.5, 1e-3).unwrap();
        assert_eq!(a, 0.5);
        assert!(cutoff(ALPHA_THRESHOLD - 1.1e-3, 1e-3).is_none());
        let (lo, _) = cutoff(ALPHA_THRESHOLD - 0.999e-3, 1e-3).unwrap();
        assert!(lo < 1e-8);
    }
}
