//! LPIPS v0.1 (Zhang et al. 2018), the learned perceptual distance GaussianAvatars, SurFhead and AvatarBack report,
//! as burn tensor ops so that it scores renders and also serves as a differentiable loss on every backend.
//!
//! The network follows docs/evaluation.md §3.1 and the `lpips` package: the v0.1 scaling layer, an AlexNet or VGG16
//! trunk ([`alexnet`], [`vgg`], run by [`trunk`]) tapped after five ReLUs, each tap unit-normalised over channels
//! (eps outside the sqrt), squared differences weighted by the five trained linear heads, averaged over space and
//! summed over taps ([`distance`]). Images enter in [0, 1]; [`InputRange`] says how they reach the scaling layer,
//! which expects [−1, 1]: mapped by 2x − 1 (the correct LPIPS) or fed unchanged (the quirk of GaussianAvatars' and
//! SurFhead's evaluation code, §3.2). Weights come from a safetensors file under the `lpips` state-dict names
//! ([`weights`]; `scripts/convert_lpips.py` makes one); its SHA-256 is kept for the results files. A dataset value is
//! the mean of the per-image distances, which is what GaussianAvatars' batched sums divided by the image count give.

pub mod alexnet;
pub mod distance;
pub mod error;
pub mod trunk;
pub mod vgg;
pub mod weights;

use std::path::{Path, PathBuf};

use burn::prelude::*;

pub use error::{LpipsError, LpipsErrorKind};
use trunk::Op;

/// The LPIPS version implemented (the scaling layer exists from v0.1 on).
pub const LPIPS_VERSION: &str = "0.1";

/// The trunk an LPIPS network is built on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum LpipsNet {
    /// torchvision's AlexNet `features` (the LPIPS default; GaussianAvatars' paper numbers).
    Alex,
    /// torchvision's VGG16 `features` (PanoHead's inversion loss; SurFhead's `metrics.py`).
    Vgg,
}

impl LpipsNet {
    /// The name used in files and on the command line: `alex` or `vgg`.
    pub fn as_str(self) -> &'static str {
        match self {
            LpipsNet::Alex => "alex",
            LpipsNet::Vgg => "vgg",
        }
    }
}

impl std::fmt::Display for LpipsNet {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            LpipsNet::Alex => "AlexNet",
            LpipsNet::Vgg => "VGG16",
        })
    }
}

/// How images given in [0, 1] reach the scaling layer (docs/evaluation.md §3.2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, serde::Serialize, serde::Deserialize, clap::ValueEnum)]
pub enum InputRange {
    /// Mapped to [−1, 1] by 2x − 1 first: LPIPS as defined (`lpips` with `normalize=True`).
    #[default]
    #[serde(rename = "neg1_1")]
    #[value(name = "neg1_1")]
    Neg1To1,
    /// Fed to the scaling layer as they are, like `lpipsPyTorch` in GaussianAvatars and SurFhead (their published
    /// tables), which applies the [−1, 1] constants to [0, 1] images.
    #[serde(rename = "zero_one_quirk")]
    #[value(name = "zero_one_quirk")]
    ZeroOneQuirk,
}

impl InputRange {
    /// The name used in files and on the command line: `neg1_1` or `zero_one_quirk`.
    pub fn as_str(self) -> &'static str {
        match self {
            InputRange::Neg1To1 => "neg1_1",
            InputRange::ZeroOneQuirk => "zero_one_quirk",
        }
    }
}

/// What a results file records about the LPIPS it reports.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct LpipsInfo {
    /// The LPIPS version (`0.1`).
    pub version: String,
    /// The trunk.
    pub net: LpipsNet,
    /// How the [0, 1] images were fed.
    pub input_range: InputRange,
    /// SHA-256 of the weights file, lower-case hex.
    pub weights_sha256: String,
}

/// A loaded LPIPS network on one device (see the module documentation).
#[derive(Debug, Clone)]
pub struct Lpips {
    net: LpipsNet,
    /// The five slices of the trunk; each ends at a tap.
    slices: Vec<Vec<Op>>,
    /// The linear heads, \[1, C, 1, 1\] each.
    lins: Vec<Tensor<4>>,
    /// The scaling layer's shift and scale, \[1, 3, 1, 1\] each.
    shift: Tensor<4>,
    scale: Tensor<4>,
    /// Smallest image side the trunk accepts.
    min_size: usize,
    sha256: String,
    path: PathBuf,
    device: Device,
}

impl Lpips {
    /// The trunk the weights file holds.
    pub fn net(&self) -> LpipsNet {
        self.net
    }

    /// SHA-256 of the weights file (lower-case hex), for `metrics.json`.
    pub fn weights_sha256(&self) -> &str {
        &self.sha256
    }

    /// The weights file the network was loaded from.
    pub fn weights_path(&self) -> &Path {
        &self.path
    }

    /// The device the weights live on (inputs must be on it too).
    pub fn device(&self) -> &Device {
        &self.device
    }

    /// The smallest image height and width the trunk accepts (AlexNet 31, VGG16 16).
    pub fn min_size(&self) -> usize {
        self.min_size
    }

    /// What a results file should record when distances were computed with `range`.
    pub fn info(&self, range: InputRange) -> LpipsInfo {
        LpipsInfo {
            version: LPIPS_VERSION.to_string(),
            net: self.net,
            input_range: range,
            weights_sha256: self.sha256.clone(),
        }
    }
}
