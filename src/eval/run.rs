//! The order of an evaluation: read the avatars and the networks, score the capture's splits, render the back set
//! and compare its distribution, draw the figures, then write the record and the reports into a temporary folder
//! that replaces the output folder only when everything succeeded.

use std::path::{Path, PathBuf};

use burn::prelude::*;

use super::distribution::{self, DistributionInfo, Features};
use super::judge::{write_judge_packets, JudgeRender};
use super::record::{Conventions, EvalRecord, LpipsInfo, Protocol, VariantRecord};
use super::scores::Rgb;
use super::splits::{by_azimuth, score_split};
use super::variants::{load_external, load_run, Variant};
use super::views::{back_azimuths, dataset_timesteps, orbit_renders};
use crate::avatar::config::EvalConfig;
use crate::data::{Dataset, Split};
use crate::error::input_error;
use crate::metrics::fid::{FeatureSet, FidError, InceptionV3};
use crate::metrics::lpips::{InputRange, Lpips};

/// What to evaluate and how.
#[derive(Debug, Clone)]
pub struct EvalOptions {
    /// A run folder of `fit`.
    pub run: Option<PathBuf>,
    /// An avatar made elsewhere (with `data`): a GaussianAvatars export folder (or its `point_cloud.ply`), or any
    /// 3DGS PLY.
    pub ply: Option<PathBuf>,
    /// The head model a GaussianAvatars export is bound to (default: the procedural head).
    pub head_model: Option<PathBuf>,
    /// The dataset (default: the run's).
    pub data: Option<PathBuf>,
    /// A folder of real back-of-head images for the distribution metrics (default: the capture's back views).
    pub reference_back: Option<PathBuf>,
    /// Converted LPIPS weights.
    pub lpips: Option<PathBuf>,
    /// Converted FID Inception weights.
    pub inception: Option<PathBuf>,
    /// Protocol of the headline numbers.
    pub protocol: Protocol,
    /// Output folder (default: `<run>/eval`).
    pub out: Option<PathBuf>,
    /// Azimuth step of the back set, degrees.
    pub back_step_deg: f32,
    /// Size of the back-set renders (default: the run's turntable size).
    pub resolution: Option<u32>,
    /// Seed of KID's subsets (NumPy `RandomState`, as clean-fid and torch-fidelity draw them).
    pub kid_seed: u32,
    /// Write judge packets: the model their requests name and the render size.
    pub judge: Option<(String, u32)>,
    /// Compute device.
    pub device: Device,
    /// Show progress bars.
    pub progress: bool,
}

/// The avatars, the dataset, the background, the orbit settings and where the run folder is (if any).
struct Inputs {
    variants: Vec<Variant>,
    data: PathBuf,
    white: bool,
    orbit: EvalConfig,
    run: Option<PathBuf>,
}

fn read_inputs(opts: &EvalOptions) -> anyhow::Result<Inputs> {
    match (&opts.run, &opts.ply) {
        (Some(run), None) => {
            let r = load_run(run, opts.data.as_deref(), &opts.device)?;
            let (white, orbit) = (r.config.train.white_background, r.config.eval.clone());
            Ok(Inputs { variants: r.variants, data: r.data, white, orbit, run: Some(run.clone()) })
        }
        (None, Some(ply)) => {
            let data =
                opts.data.clone().ok_or_else(|| input_error(ply, "--ply needs --data (the dataset to score on)"))?;
            let orbit = crate::avatar::FitConfig::demo().eval;
            let head = match &opts.head_model {
                Some(p) => crate::head::HeadModel::load_flame(p, &opts.device)?,
                None => crate::head::HeadModel::procedural(&opts.device),
            };
            Ok(Inputs { variants: vec![load_external(ply, head)?], data, white: true, orbit, run: None })
        }
        _ => Err(input_error("eval", "give exactly one of --run RUN_DIR or --ply FILE")),
    }
}

/// Evaluates, writes the output folder and returns its record.
pub fn evaluate(opts: &EvalOptions) -> anyhow::Result<EvalRecord> {
    let inputs = read_inputs(opts)?;
    if !inputs.data.join(Split::Train.file_name()).is_file() {
        return Err(input_error(&inputs.data, "not a dataset folder (no transforms_train.json)"));
    }
    let out = match (&opts.out, &inputs.run) {
        (Some(o), _) => o.clone(),
        (None, Some(run)) => run.join("eval"),
        (None, None) => return Err(input_error("eval", "--ply needs --out")),
    };
    let lpips = opts
        .lpips
        .as_deref()
        .map(|p| Lpips::load(p, &opts.device))
        .transpose()
        .map_err(crate::error::InputError::from)?;
    let inception = opts
        .inception
        .as_deref()
        .map(|p| InceptionV3::load(p, &opts.device))
        .transpose()
        .map_err(FidError::into_anyhow)?;
    let mut warnings = Vec::new();
    if let Some(l) = &lpips {
        if l.net() != opts.protocol.lpips_net() {
            warnings.push(format!(
                "the {:?} protocol's papers used LPIPS-{:?}; these LPIPS numbers are {:?}",
                opts.protocol,
                opts.protocol.lpips_net(),
                l.net()
            ));
        }
    }
    let background = Tensor::<1>::from_floats(crate::avatar::train::background_color(inputs.white), &opts.device);
    let bar = crate::progress::bar(opts.progress, "eval", inputs.variants.len() as u64 * 4, 0);
    let mut records = Vec::new();
    for v in &inputs.variants {
        let split = |s: Split| {
            bar.set_message(format!("{} {}", v.key, s.file_name()));
            let r = score_split(v, &inputs.data, s, inputs.white, &background, lpips.as_ref());
            bar.inc(1);
            r
        };
        let (val, test, back) = (split(Split::Val)?, split(Split::Test)?, split(Split::Back)?);
        let back_by_azimuth = back.as_ref().map(by_azimuth).unwrap_or_default();
        let source = v.source.display().to_string();
        records.push(VariantRecord {
            key: v.key.clone(),
            label: v.label.clone(),
            source,
            val,
            test,
            back,
            back_by_azimuth,
            distribution: None,
        });
    }
    bar.set_message("back set");
    let info = score_distributions(opts, &inputs, &background, lpips.as_ref(), inception.as_ref(), &mut records)?;
    bar.finish_and_clear();
    let conventions = conventions(opts.protocol, lpips.as_ref(), opts.lpips.as_deref(), inputs.white);
    let record = EvalRecord {
        tool: format!("avatarback eval {}", env!("CARGO_PKG_VERSION")),
        source: opts.run.as_ref().or(opts.ply.as_ref()).expect("run or ply").display().to_string(),
        data: inputs.data.display().to_string(),
        conventions,
        variants: records,
        distribution: info,
        judge: Vec::new(),
        warnings,
    };
    let t0 = Dataset::open(&inputs.data, Split::Train)?.timesteps().into_iter().min().unwrap_or(0);
    crate::files::write_dir_atomically(&out, |tmp| {
        let mut record = record;
        if let Some((model, resolution)) = &opts.judge {
            let render = JudgeRender {
                resolution: *resolution,
                orbit: &inputs.orbit,
                background: crate::avatar::train::background_color(inputs.white),
                timestep: t0,
                model: model.clone(),
            };
            record.judge = write_judge_packets(tmp, &out, &inputs.variants, &inputs.data, &render, &opts.device)?;
        }
        super::report::write_outputs(tmp, &record, &inputs.variants, &inputs.data, inputs.run.as_deref(), &background)?;
        Ok(record)
    })
}

fn conventions(protocol: Protocol, lpips: Option<&Lpips>, file: Option<&Path>, white: bool) -> Conventions {
    Conventions {
        protocol,
        psnr:
            "images clamped to [0, 1]; psnr_mean_of_channels = mean of the three per-channel PSNRs (GaussianAvatars' \
               train.py, the headline); psnr_whole_image = one MSE over the image; dataset value = mean over images"
                .into(),
        ssim: "3DGS: 11x11 Gaussian window, sigma 1.5, zero padding, C1 = 0.01^2, C2 = 0.03^2, RGB".into(),
        mask: "masked = both images multiplied by the capture's foreground mask (background black)".into(),
        lpips: lpips.zip(file).map(|(l, f)| LpipsInfo {
            net: l.net(),
            file: f.display().to_string(),
            weights_sha256: l.weights_sha256().to_string(),
            ranges: vec![InputRange::Neg1To1, InputRange::ZeroOneQuirk],
            headline_range: protocol.lpips_range(),
        }),
        background: if white { "white".into() } else { "black".into() },
    }
}

/// Renders every avatar's back set and compares it with the reference set in the best feature space available.
fn score_distributions(
    opts: &EvalOptions,
    inputs: &Inputs,
    background: &Tensor<1>,
    lpips: Option<&Lpips>,
    inception: Option<&InceptionV3>,
    records: &mut [VariantRecord],
) -> anyhow::Result<DistributionInfo> {
    let azimuths = back_azimuths(opts.back_step_deg);
    let timesteps = dataset_timesteps(&inputs.data)?;
    let resolution = opts.resolution.unwrap_or(inputs.orbit.turntable_resolution);
    let mut info = DistributionInfo {
        features: "none".into(),
        note: String::new(),
        weights: None,
        reference: None,
        azimuths_deg: azimuths.clone(),
        timesteps: timesteps.clone(),
        resolution,
        kid: (100, 0, opts.kid_seed),
    };
    let (features, weights) = match (inception, lpips) {
        (Some(net), _) => (Features::Inception(net), opts.inception.clone()),
        (None, Some(l)) if distribution::substitute_available(Some(l)) => (Features::AlexConv5(l), opts.lpips.clone()),
        _ => {
            info.note =
                "not computed: give --inception (FID/KID) or AlexNet --lpips weights (the named substitute)".into();
            return Ok(info);
        }
    };
    let reference = reference_set(opts, &inputs.data, inputs.white)?;
    let Some((ref_name, reference)) = reference else {
        info.note = "not computed: no reference back images (give --reference-back DIR)".into();
        return Ok(info);
    };
    let sha = match &features {
        Features::Inception(n) => n.weights_sha256().to_string(),
        Features::AlexConv5(l) => l.weights_sha256().to_string(),
    };
    info.features = match features {
        Features::Inception(_) => "fid_inception".into(),
        Features::AlexConv5(_) => "substitute_alexnet_conv5".into(),
    };
    info.note = match features {
        Features::Inception(_) => "pytorch-fid preprocessing (bilinear to 299, 2x-1); with few images FID is biased \
                                   upwards and depends on N: KID is the primary number"
            .into(),
        Features::AlexConv5(_) => "FD/KD in AlexNet-conv5 space (GAP 256-d, 224x224 bilinear, ImageNet normalisation \
                                   via LPIPS's scaling layer): NOT comparable with Inception FID/KID values"
            .into(),
    };
    info.weights = weights.map(|w| (w.display().to_string(), sha));
    let ref_features = features.extract(&reference, &opts.device)?;
    info.reference = Some((ref_name, reference.len()));
    for (v, rec) in inputs.variants.iter().zip(records.iter_mut()) {
        let renders: Vec<Rgb> = orbit_renders(v, &azimuths, &timesteps, resolution, &inputs.orbit, background);
        let f: FeatureSet = features.extract(&renders, &opts.device)?;
        let scores = distribution::distances(&features, &f, &ref_features, opts.kid_seed)?;
        info.kid.1 = f.len().min(ref_features.len()).min(1000);
        rec.distribution = Some(scores);
    }
    Ok(info)
}

/// The reference back images: the given folder, else the capture's held-out back views (masked images over the
/// background); `None` when there are neither.
fn reference_set(opts: &EvalOptions, data: &Path, white: bool) -> anyhow::Result<Option<(String, Vec<Rgb>)>> {
    if let Some(dir) = &opts.reference_back {
        let images = distribution::reference_images(dir)?.into_iter().map(|(_, img)| img).collect();
        return Ok(Some((dir.display().to_string(), images)));
    }
    if !data.join(Split::Back.file_name()).is_file() {
        return Ok(None);
    }
    let back = Dataset::open(data, Split::Back)?;
    let images =
        (0..back.len()).map(|i| Ok(super::splits::ground_truth(&back, i, white)?.0)).collect::<anyhow::Result<_>>()?;
    Ok(Some((format!("{} (transforms_back.json)", data.display()), images)))
}
