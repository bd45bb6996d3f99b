//! Peak signal-to-noise ratio with both of GaussianAvatars' conventions (docs/evaluation.md §1).
//!
//! GA's paper numbers average three per-channel PSNRs (its training script flattens a CHW image per channel); its
//! batch metrics script computes one PSNR over the whole image. Both clamp the images to [0, 1] first.

/// How the mean squared error is pooled over the channels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PsnrMode {
    /// Mean of the per-channel PSNRs (GA/SurFhead parity; ≥ the whole-image value).
    #[default]
    MeanOfChannels,
    /// One PSNR from the MSE over all channels and pixels.
    WholeImage,
}

/// Smallest MSE used, so that identical images score a finite 100 dB instead of infinity.
const MIN_MSE: f64 = 1e-10;

/// PSNR in dB of interleaved images `a` and `b` (`channels` values per pixel, any layout order of pixels).
///
/// # Panics
/// When the slices differ in length or are not a whole number of pixels (a programming error, not bad input).
pub fn psnr(a: &[f32], b: &[f32], channels: usize, mode: PsnrMode) -> f64 {
    assert_eq!(a.len(), b.len(), "psnr: images differ in size");
    assert!(channels > 0 && a.len().is_multiple_of(channels), "psnr: not a whole number of pixels");
    let per_channel = per_channel_sse(a, b, channels);
    let pixels = (a.len() / channels) as f64;
    match mode {
        PsnrMode::MeanOfChannels => {
            per_channel.iter().map(|sse| psnr_from_mse(sse / pixels)).sum::<f64>() / channels as f64
        }
        PsnrMode::WholeImage => psnr_from_mse(per_channel.iter().sum::<f64>() / a.len() as f64),
    }
}

/// Sum of squared differences per channel after clamping both images to [0, 1].
fn per_channel_sse(a: &[f32], b: &[f32], channels: usize) -> Vec<f64> {
    let mut sse = vec![0.0f64; channels];
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        let d = x.clamp(0.0, 1.0) as f64 - y.clamp(0.0, 1.0) as f64;
        sse[i % channels] += d * d;
    }
    sse
}

/// 20·log10(1/√MSE) = −10·log10(MSE) for data range 1.
fn psnr_from_mse(mse: f64) -> f64 {
    -10.0 * mse.max(MIN_MSE).log10()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn uniform_error_gives_the_closed_form() {
        // Every value off by 0.1: MSE 0.01 → 20 dB in both modes.
        let a = vec![0.5f32; 30];
        let b = vec![0.6f32; 30];
        for mode in [PsnrMode::MeanOfChannels, PsnrMode::WholeImage] {
            assert!((psnr(&a, &b, 3, mode) - 20.0).abs() < 1e-5);
        }
    }

    #[test]
    fn mean_of_channels_exceeds_whole_image() {
        // Error only in the red channel: MSE_r = 0.01, others 0.
        let a = vec![0.5f32; 6];
        let b = vec![0.6, 0.5, 0.5, 0.6, 0.5, 0.5];
        let whole = psnr(&a, &b, 3, PsnrMode::WholeImage);
        let mean = psnr(&a, &b, 3, PsnrMode::MeanOfChannels);
        assert!((whole - (-10.0 * (0.01f64 / 3.0).log10())).abs() < 1e-4, "{whole}");
        assert!((mean - (20.0 + 100.0 + 100.0) / 3.0).abs() < 1e-4, "{mean}");
    }

    #[test]
    fn values_are_clamped_before_comparison() {
        let a = vec![1.7f32, -0.3, 0.5];
        let b = vec![1.0f32, 0.0, 0.5];
        assert!((psnr(&a, &b, 3, PsnrMode::WholeImage) - 100.0).abs() < 1e-9);
    }
}
