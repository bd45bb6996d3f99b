//! Distribution metrics of back-of-head renders against a reference set of back images: FID and KID in the FID
//! Inception's pool3 space when the user supplies its weights, otherwise a clearly named substitute (Fréchet and
//! kernel distances in AlexNet-conv5 space from the LPIPS weights), otherwise nothing — never a number labelled
//! FID that is not one.
//!
//! AvatarBack's protocol renders the avatar at azimuths 90°–270° over all timesteps and compares with real back
//! views. With a handful of images per side the Fréchet distance is biased upwards and depends on N; KID is
//! unbiased, so it is the primary number, and N is always recorded.

use std::path::{Path, PathBuf};

use burn::prelude::*;

use super::scores::Rgb;
use crate::error::input_error;
use crate::metrics::fid::{frechet_distance, kid, kid_full_unbiased, FeatureSet, FidError, InceptionV3, KidOptions};
use crate::metrics::lpips::{InputRange, Lpips, LpipsNet};

/// The feature space the distances are computed in.
pub enum Features<'a> {
    /// pytorch-fid's Inception-v3, 2048-d pool3: real FID and KID.
    Inception(&'a InceptionV3),
    /// LPIPS's AlexNet trunk, conv5 after ReLU, global average pool (256-d) of 224×224 bilinear resizes.
    AlexConv5(&'a Lpips),
}

impl Features<'_> {
    /// The name a number in this space carries in tables.
    pub fn labels(&self) -> (&'static str, &'static str) {
        match self {
            Features::Inception(_) => ("FID", "KID"),
            Features::AlexConv5(_) => ("FD_AlexNet-conv5", "KD_AlexNet-conv5"),
        }
    }

    /// Features of each image, one row each.
    pub fn extract(&self, images: &[Rgb], device: &Device) -> anyhow::Result<FeatureSet> {
        let rows: Vec<Vec<f32>> = images
            .iter()
            .map(|img| {
                let x = planar_batch(img, device);
                match self {
                    Features::Inception(net) => net.pool3(x).try_into_vec_as::<f32>().expect("f32 features"),
                    Features::AlexConv5(net) => alex_conv5(net, x),
                }
            })
            .collect();
        FeatureSet::from_rows(&rows).map_err(FidError::into_anyhow)
    }
}

/// What was compared, recorded once in `metrics.json`.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct DistributionInfo {
    /// `fid_inception`, `substitute_alexnet_conv5` or `none`.
    pub features: String,
    /// Why nothing was computed, or what makes the numbers incomparable with published ones.
    pub note: String,
    /// The weights file and its SHA-256.
    pub weights: Option<(String, String)>,
    /// The reference images: their folder (or the capture's back views) and how many.
    pub reference: Option<(String, usize)>,
    /// Azimuths (degrees) and timesteps of the renders.
    pub azimuths_deg: Vec<f32>,
    /// Timesteps rendered.
    pub timesteps: Vec<usize>,
    /// Render size (square).
    pub resolution: u32,
    /// KID subsets, subset size (clean-fid style: min(n_a, n_b, 1000)) and seed of NumPy's `RandomState`.
    pub kid: (usize, usize, u32),
}

/// One avatar's distances to the reference set.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct DistributionScores {
    /// Name of the Fréchet distance (`FID` or the substitute's).
    pub fd_label: String,
    /// Fréchet distance.
    pub fd: f64,
    /// Name of the kernel distance (`KID` or the substitute's).
    pub kd_label: String,
    /// KID: mean over subsets.
    pub kd_mean: f64,
    /// KID: standard deviation over subsets.
    pub kd_std: f64,
    /// KID on all images at once (no subsets).
    pub kd_full: f64,
    /// Renders compared.
    pub n_renders: usize,
    /// Reference images compared.
    pub n_reference: usize,
}

/// FD and KD of `renders` against `reference` in the space of `features`.
pub fn distances(
    features: &Features,
    renders: &FeatureSet,
    reference: &FeatureSet,
    seed: u32,
) -> anyhow::Result<DistributionScores> {
    let (fd_label, kd_label) = features.labels();
    let fid = frechet_distance(renders, reference).map_err(FidError::into_anyhow)?;
    let k = kid(renders, reference, &KidOptions { seed, ..KidOptions::clean_fid() }).map_err(FidError::into_anyhow)?;
    let full = kid_full_unbiased(renders, reference).map_err(FidError::into_anyhow)?;
    Ok(DistributionScores {
        fd_label: fd_label.into(),
        fd: fid.value,
        kd_label: kd_label.into(),
        kd_mean: k.mean,
        kd_std: k.std,
        kd_full: full,
        n_renders: renders.len(),
        n_reference: reference.len(),
    })
}

/// The images (PNG or JPEG) directly inside `dir`, in name order.
pub fn reference_images(dir: &Path) -> anyhow::Result<Vec<(PathBuf, Rgb)>> {
    let entries = std::fs::read_dir(dir).map_err(|e| input_error(dir, format!("cannot read the folder: {e}")))?;
    let mut paths: Vec<PathBuf> = entries
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            let ext = p.extension().map(|e| e.to_string_lossy().to_lowercase()).unwrap_or_default();
            matches!(ext.as_str(), "png" | "jpg" | "jpeg")
        })
        .collect();
    paths.sort();
    if paths.is_empty() {
        return Err(input_error(dir, "no PNG or JPEG images in the reference folder"));
    }
    paths
        .into_iter()
        .map(|p| {
            let img = image::open(&p).map_err(|e| input_error(&p, format!("not a readable image: {e}")))?.to_rgb8();
            let (w, h) = img.dimensions();
            let data = img.as_raw().iter().map(|&v| f32::from(v) / 255.0).collect();
            Ok((p, Rgb { data, height: h as usize, width: w as usize }))
        })
        .collect()
}

/// Whether the LPIPS weights can serve the substitute (only AlexNet's conv5 is defined as one).
pub fn substitute_available(lpips: Option<&Lpips>) -> bool {
    lpips.is_some_and(|l| l.net() == LpipsNet::Alex)
}

fn planar_batch(img: &Rgb, device: &Device) -> Tensor<4> {
    let hwc = Tensor::<3>::from_data(TensorData::new(img.data.clone(), [img.height, img.width, 3]), device);
    hwc.permute([2, 0, 1]).unsqueeze::<4>()
}

/// AlexNet conv5 (after ReLU) of a 224×224 bilinear resize, averaged over the feature map.
fn alex_conv5(net: &Lpips, x: Tensor<4>) -> Vec<f32> {
    let x = crate::prior::resize::resize_bilinear(x, 224, 224, false);
    let taps = net.tap_features(x, InputRange::Neg1To1);
    let conv5 = taps.last().expect("five taps").clone();
    let [_, c, h, w] = conv5.dims();
    conv5.reshape([c, h * w]).mean_dim(1).try_into_vec_as::<f32>().expect("f32 features")
}
