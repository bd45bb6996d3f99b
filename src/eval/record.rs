//! `metrics.json` of `eval`: every score of every avatar, with the conventions each number was computed under
//! (PSNR mode, SSIM variant, mask, LPIPS backbone, input range and weights hash, distribution features, image
//! counts), so a number can be put in a paper table with its exact definition beside it.

use super::distribution::{DistributionInfo, DistributionScores};
use super::splits::{AzimuthRecord, SplitRecord};
use crate::metrics::lpips::{InputRange, LpipsNet};

/// The published protocol whose headline numbers the report's tables show.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Protocol {
    /// GaussianAvatars' `train.py`: whole images over the background, PSNR as the mean of per-channel PSNRs, SSIM,
    /// LPIPS-AlexNet with \[0, 1\] inputs (the range quirk).
    Ga,
    /// SurFhead: images inside the foreground mask, the same PSNR and SSIM, LPIPS-VGG with \[0, 1\] inputs.
    Surfhead,
}

impl Protocol {
    /// Whether the headline scores are the masked ones.
    pub fn masked(self) -> bool {
        self == Protocol::Surfhead
    }

    /// The LPIPS backbone the protocol's papers used.
    pub fn lpips_net(self) -> LpipsNet {
        match self {
            Protocol::Ga => LpipsNet::Alex,
            Protocol::Surfhead => LpipsNet::Vgg,
        }
    }

    /// The LPIPS input range the protocol's code effectively used.
    pub fn lpips_range(self) -> InputRange {
        InputRange::ZeroOneQuirk
    }
}

/// How the scores were computed.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Conventions {
    /// The protocol of the headline numbers.
    pub protocol: Protocol,
    /// PSNR: both modes are recorded; the headline is the mean of per-channel PSNRs.
    pub psnr: String,
    /// SSIM variant.
    pub ssim: String,
    /// What "masked" means.
    pub mask: String,
    /// The LPIPS network, when weights were given.
    pub lpips: Option<LpipsInfo>,
    /// Background the avatars were rendered over and the ground truth composited on.
    pub background: String,
}

/// The LPIPS network used.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct LpipsInfo {
    /// Backbone.
    pub net: LpipsNet,
    /// The weights file.
    pub file: String,
    /// Its SHA-256.
    pub weights_sha256: String,
    /// Ranges recorded for every image (`neg1_1` and `zero_one_quirk`).
    pub ranges: Vec<InputRange>,
    /// The range of the headline numbers.
    pub headline_range: InputRange,
}

/// Everything measured on one avatar.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct VariantRecord {
    /// Key (`baseline`, `avatarback`, `avatar`, `ply`).
    pub key: String,
    /// Display name.
    pub label: String,
    /// The avatar file.
    pub source: String,
    /// Novel-view camera, training timesteps.
    pub val: Option<SplitRecord>,
    /// Held-out timesteps (self-reenactment).
    pub test: Option<SplitRecord>,
    /// Held-out back views against ground truth.
    pub back: Option<SplitRecord>,
    /// The back views grouped by azimuth.
    pub back_by_azimuth: Vec<AzimuthRecord>,
    /// Distribution metrics of the back renders against the reference set.
    pub distribution: Option<DistributionScores>,
}

/// `metrics.json`.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct EvalRecord {
    /// Program and version.
    pub tool: String,
    /// The run folder or PLY evaluated.
    pub source: String,
    /// The dataset the views came from.
    pub data: String,
    /// Conventions of every score.
    pub conventions: Conventions,
    /// One entry per avatar.
    pub variants: Vec<VariantRecord>,
    /// The distribution metrics' features and reference set (or why they were not computed).
    pub distribution: DistributionInfo,
    /// Judge packets written (empty when not asked for), with the judge's scores where it answered.
    pub judge: Vec<super::judge::JudgeEntry>,
    /// Things the reader of the numbers should know.
    pub warnings: Vec<String>,
}
