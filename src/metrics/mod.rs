//! Image metrics: PSNR and SSIM as GaussianAvatars and 3DGS compute them, the differentiable D-SSIM training loss,
//! LPIPS v0.1 ([`lpips`], AlexNet or VGG16 with user-supplied weights, differentiable too), the distribution-level
//! FID and KID ([`fid`]: pytorch-fid's Inception-v3 pool3 features, Fréchet and kernel distances) and the VLM
//! judge's packets and scores ([`judge`]).
//!
//! The host functions (\[`psnr`\], \[`ssim`\]) score finished renders against ground truth for `metrics.json` and follow
//! docs/evaluation.md exactly (images clamped to [0, 1], PSNR as the mean of per-channel PSNRs or over the whole
//! image, SSIM with the 11×11 Gaussian window of σ 1.5, zero padding, C1 = 0.01², C2 = 0.03²). The tensor functions
//! ([`loss::ssim_tensor`], [`loss::dssim_loss`], [`loss::l1_loss`]) compute the same SSIM in burn tensor ops so the
//! training loss is differentiable on every backend.

pub mod fid;
pub mod judge;
pub mod loss;
pub mod lpips;
pub mod psnr;
pub mod ssim;
pub mod window;

pub use loss::{dssim_loss, l1_loss, ssim_tensor};
pub use psnr::{psnr, PsnrMode};
pub use ssim::ssim;

/// One image's PSNR and SSIM, as written to `metrics.json`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ImageScores {
    /// Peak signal-to-noise ratio in dB (mean of per-channel PSNRs).
    pub psnr: f64,
    /// Structural similarity (3DGS variant), in [−1, 1].
    pub ssim: f64,
}

/// Scores an interleaved `height × width × channels` render against its ground truth with GA's conventions.
pub fn score_image(render: &[f32], truth: &[f32], height: usize, width: usize, channels: usize) -> ImageScores {
    ImageScores {
        psnr: psnr(render, truth, channels, PsnrMode::MeanOfChannels),
        ssim: ssim(render, truth, height, width, channels),
    }
}

/// Mean of several images' scores (the dataset value of a split); `None` for an empty split.
pub fn mean_scores(scores: &[ImageScores]) -> Option<ImageScores> {
    if scores.is_empty() {
        return None;
    }
    let n = scores.len() as f64;
    Some(ImageScores {
        psnr: scores.iter().map(|s| s.psnr).sum::<f64>() / n,
        ssim: scores.iter().map(|s| s.ssim).sum::<f64>() / n,
    })
}
