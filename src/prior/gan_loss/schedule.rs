//! The schedules `StyleGAN2Loss.accumulate_gradients` derives from the number of images seen: the blur sigma of
//! D's image input, the generator's conditioning-swap probability, the density noise and the neural rendering
//! resolution. Computed in double precision, as PanoHead does in Python.

use super::config::GanLossConfig;

/// The schedule values at one point of training.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Schedule {
    /// Blur sigma in pixels: max(1 − nimg / (fade·1000), 0) · init (0 when the fade is 0).
    pub blur_sigma: f64,
    /// Probability of swapping the conditioning camera: (1 − α) + α·gpc_reg_prob, α = min(nimg / (fade·1000), 1).
    pub swapping_prob: f64,
    /// Density noise scale: max(1 − nimg / (fade·1000), 0).
    pub density_noise: f64,
    /// Neural rendering resolution: rint(initial·(1 − a) + final·a), or the initial value without a final one.
    pub neural_rendering_resolution: usize,
}

impl GanLossConfig {
    /// The schedule after `cur_nimg` training images.
    pub fn schedule(&self, cur_nimg: u64) -> Schedule {
        let nimg = cur_nimg as f64;
        let fade_out = |kimg: f64| if kimg > 0.0 { (1.0 - nimg / (kimg * 1e3)).max(0.0) } else { 0.0 };
        let fade_in = |kimg: f64| if kimg > 0.0 { (nimg / (kimg * 1e3)).min(1.0) } else { 1.0 };
        let alpha = fade_in(self.gpc_reg_fade_kimg);
        let nrr = match self.nrr_final {
            Some(last) => {
                let a = fade_in(self.nrr_fade_kimg);
                (self.nrr_initial as f64 * (1.0 - a) + last as f64 * a).round_ties_even() as usize
            }
            None => self.nrr_initial,
        };
        Schedule {
            blur_sigma: fade_out(self.blur_fade_kimg) * self.blur_init_sigma,
            swapping_prob: (1.0 - alpha) + alpha * self.gpc_reg_prob,
            density_noise: fade_out(self.density_noise_fade_kimg),
            neural_rendering_resolution: nrr,
        }
    }
}
