//! Scores of one rendered image against its ground truth, in every variant a paper table may need: PSNR in both
//! of GaussianAvatars' modes, the 3DGS SSIM and LPIPS in both input ranges, each over the whole image and inside
//! the capture's foreground mask.
//!
//! Masked scores multiply both images by the ground truth's foreground mask (background black), which is how
//! SurFhead scores faces; unmasked scores compare the images as composited over the run's background, as
//! GaussianAvatars does. Split values are means over the images of the split.

use crate::metrics::lpips::{InputRange, Lpips};
use crate::metrics::{psnr, ssim, PsnrMode};

/// LPIPS of one image in both input ranges.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LpipsPair {
    /// The correct LPIPS: images mapped to \[−1, 1\] first.
    pub neg1_1: f64,
    /// GaussianAvatars' and SurFhead's computation: \[0, 1\] images fed to the \[−1, 1\] scaling layer.
    pub zero_one_quirk: f64,
}

/// One image's scores (or a split's means).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ScoreSet {
    /// PSNR as the mean of the three per-channel PSNRs (GaussianAvatars' `train.py`; paper parity), dB.
    pub psnr_mean_of_channels: f64,
    /// PSNR of the whole image, dB.
    pub psnr_whole_image: f64,
    /// SSIM, 3DGS variant.
    pub ssim: f64,
    /// LPIPS, when weights were given.
    pub lpips: Option<LpipsPair>,
}

/// An image's scores over the whole image and inside the foreground mask.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MaskedPair {
    /// Both images as composited over the background.
    pub unmasked: ScoreSet,
    /// Both images multiplied by the ground truth's foreground mask.
    pub masked: ScoreSet,
}

/// An interleaved `height × width × 3` image in \[0, 1\] (values outside are clamped when scored).
#[derive(Debug, Clone)]
pub struct Rgb {
    /// Row-major RGB values.
    pub data: Vec<f32>,
    /// Height in pixels.
    pub height: usize,
    /// Width in pixels.
    pub width: usize,
}

impl Rgb {
    /// Clamped to \[0, 1\] (renders can overshoot; ground truth never does).
    pub fn clamped(mut self) -> Self {
        self.data.iter_mut().for_each(|v| *v = v.clamp(0.0, 1.0));
        self
    }

    /// Multiplied by a per-pixel mask.
    pub fn masked(&self, mask: &[f32]) -> Self {
        let data = self.data.iter().enumerate().map(|(k, &v)| v * mask[k / 3]).collect();
        Self { data, height: self.height, width: self.width }
    }

    /// As an 8-bit image.
    pub fn to_image(&self) -> image::RgbImage {
        crate::avatar::plot::to_rgb8(&self.data, self.width as u32, self.height as u32)
    }
}

/// Scores `render` against `truth` (same size), both clamped to \[0, 1\].
pub fn score(render: &Rgb, truth: &Rgb, lpips: Option<&Lpips>) -> ScoreSet {
    let (h, w) = (truth.height, truth.width);
    let lpips = lpips.map(|net| LpipsPair {
        neg1_1: net.distance_rgb(&render.data, &truth.data, h, w, InputRange::Neg1To1),
        zero_one_quirk: net.distance_rgb(&render.data, &truth.data, h, w, InputRange::ZeroOneQuirk),
    });
    ScoreSet {
        psnr_mean_of_channels: psnr(&render.data, &truth.data, 3, PsnrMode::MeanOfChannels),
        psnr_whole_image: psnr(&render.data, &truth.data, 3, PsnrMode::WholeImage),
        ssim: ssim(&render.data, &truth.data, h, w, 3),
        lpips,
    }
}

/// Scores over the whole image and inside `mask` (the ground truth's foreground, one value per pixel).
pub fn score_pair(render: &Rgb, truth: &Rgb, mask: &[f32], lpips: Option<&Lpips>) -> MaskedPair {
    MaskedPair {
        unmasked: score(render, truth, lpips),
        masked: score(&render.masked(mask), &truth.masked(mask), lpips),
    }
}

/// The mean of several score sets; `None` for none. LPIPS is averaged only when every set has it.
pub fn mean_set(sets: &[ScoreSet]) -> Option<ScoreSet> {
    if sets.is_empty() {
        return None;
    }
    let n = sets.len() as f64;
    let mean = |f: &dyn Fn(&ScoreSet) -> f64| sets.iter().map(f).sum::<f64>() / n;
    let lpips = sets.iter().map(|s| s.lpips).collect::<Option<Vec<_>>>().map(|all| LpipsPair {
        neg1_1: all.iter().map(|p| p.neg1_1).sum::<f64>() / n,
        zero_one_quirk: all.iter().map(|p| p.zero_one_quirk).sum::<f64>() / n,
    });
    Some(ScoreSet {
        psnr_mean_of_channels: mean(&|s| s.psnr_mean_of_channels),
        psnr_whole_image: mean(&|s| s.psnr_whole_image),
        ssim: mean(&|s| s.ssim),
        lpips,
    })
}

/// The mean of several masked pairs; `None` for none.
pub fn mean_pair(pairs: &[MaskedPair]) -> Option<MaskedPair> {
    let unmasked: Vec<ScoreSet> = pairs.iter().map(|p| p.unmasked).collect();
    let masked: Vec<ScoreSet> = pairs.iter().map(|p| p.masked).collect();
    Some(MaskedPair { unmasked: mean_set(&unmasked)?, masked: mean_set(&masked)? })
}
