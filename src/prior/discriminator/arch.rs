//! The discriminator's architecture: block resolutions and widths, conditioning sizes, minibatch-stddev and clamp
//! settings. It is either built from PanoHead's construction kwargs (StyleGAN2's channel rule) or read back from the
//! tensor shapes of a weights file plus the `D_kwargs` JSON in its metadata, for the settings shapes cannot tell.

use std::path::Path;

use anyhow::Result;
use serde_json::{json, Value};

use crate::error::input_error;
use crate::prior::weights::{metadata_json, WeightMap};

/// The class this port implements (PanoHead's `--disc_module MaskDualDiscriminatorV2`).
pub const CLASS_NAME: &str = "training.dual_discriminator.MaskDualDiscriminatorV2";

/// Resolution of the epilogue (`b4`), fixed by StyleGAN2.
pub const EPILOGUE_RESOLUTION: usize = 4;

/// Every size and setting of a PanoHead `MaskDualDiscriminatorV2`.
#[derive(Debug, Clone, PartialEq)]
pub struct DiscArchitecture {
    /// Side of the input image in pixels (512 released).
    pub img_resolution: usize,
    /// Channels of the image and of the raw image, each (3).
    pub img_channels: usize,
    /// Channels of the mask (1).
    pub seg_channels: usize,
    /// Size of the camera label (25).
    pub c_dim: usize,
    /// Width of the conditioning embedding `cmap` and of the epilogue's output (512 released).
    pub cmap_dim: usize,
    /// Resolutions of the blocks `b{res}`, highest first, down to 8.
    pub block_resolutions: Vec<usize>,
    /// Channels at each block resolution, then at the epilogue's resolution 4 (one more entry than blocks).
    pub channels: Vec<usize>,
    /// FC layers of the conditioning mapping after its embedding (8).
    pub mapping_layers: usize,
    /// Equalised-lr multiplier of those FC layers (0.01).
    pub mapping_lr_mul: f32,
    /// Largest minibatch-stddev group (4; the group is min(this, batch)).
    pub mbstd_group_size: usize,
    /// Feature channels the minibatch-stddev layer appends (1).
    pub mbstd_channels: usize,
    /// Clamp of the convolution outputs (256 released, `conv_clamp`); `None` = no clamp.
    pub conv_clamp: Option<f32>,
}

impl DiscArchitecture {
    /// The discriminator that `train.py` builds from these kwargs, with the other kwargs as released (c_dim 25,
    /// 3 + 3 + 1 input channels, 8 mapping layers, mbstd group 4, conv_clamp 256). `cmap_dim = None` takes the
    /// channels at resolution 4, as PanoHead does.
    pub fn from_kwargs(
        img_resolution: usize,
        channel_base: usize,
        channel_max: usize,
        cmap_dim: Option<usize>,
    ) -> Self {
        let log2 = img_resolution.max(8).trailing_zeros();
        let block_resolutions: Vec<usize> = (3..=log2).rev().map(|l| 1usize << l).collect();
        let width = |res: usize| (channel_base / res).min(channel_max);
        let mut channels: Vec<usize> = block_resolutions.iter().map(|&r| width(r)).collect();
        channels.push(width(EPILOGUE_RESOLUTION));
        Self {
            img_resolution,
            img_channels: 3,
            seg_channels: 1,
            c_dim: 25,
            cmap_dim: cmap_dim.unwrap_or(width(EPILOGUE_RESOLUTION)),
            block_resolutions,
            channels,
            mapping_layers: 8,
            mapping_lr_mul: 0.01,
            mbstd_group_size: 4,
            mbstd_channels: 1,
            conv_clamp: Some(256.0),
        }
    }

    /// The released PanoHead discriminator: 512 px, channel_base 32768, channel_max 512.
    pub fn released() -> Self {
        Self::from_kwargs(512, 32768, 512, None)
    }

    /// Channels of the D input: image, up-sampled raw image and mask (7).
    pub fn input_channels(&self) -> usize {
        2 * self.img_channels + self.seg_channels
    }

    /// Channels entering the epilogue (those at resolution 4).
    pub fn epilogue_channels(&self) -> usize {
        *self.channels.last().expect("channels has an entry for resolution 4")
    }

    /// Reads the architecture of a weights file from its shapes and its `D_kwargs` metadata; `path` names the file
    /// in errors. The tensors themselves are checked afterwards against [`DiscArchitecture::keys`].
    pub fn from_weights(w: &WeightMap, path: &Path) -> Result<Self> {
        let kwargs = metadata_json(w, "D_kwargs").unwrap_or(Value::Null);
        check_class(&kwargs, w, path)?;
        let shape = |name: &str| -> Result<Vec<usize>> {
            w.shape(name).map(<[usize]>::to_vec).ok_or_else(|| input_error(path, format!("missing tensor {name}")))
        };
        let block_resolutions = block_resolutions(w, path)?;
        let mut channels = Vec::with_capacity(block_resolutions.len() + 1);
        for &res in &block_resolutions {
            channels.push(dim(&shape(&format!("b{res}.conv0.weight"))?, 0, path)?);
        }
        let conv = shape("b4.conv.weight")?;
        let c4 = dim(&conv, 0, path)?;
        channels.push(c4);
        let embed = shape("mapping.embed.weight")?;
        let get_usize = |v: &Value, default: usize| v.as_u64().map_or(default, |x| x as usize);
        Ok(Self {
            img_resolution: block_resolutions[0],
            img_channels: get_usize(&kwargs["img_channels"], 3),
            seg_channels: get_usize(&kwargs["seg_channels"], 1),
            c_dim: dim(&embed, 1, path)?,
            cmap_dim: dim(&shape("b4.out.weight")?, 0, path)?,
            block_resolutions,
            channels,
            mapping_layers: (0..).take_while(|i| w.has(&format!("mapping.fc{i}.weight"))).count(),
            mapping_lr_mul: kwargs["mapping_kwargs"]["lr_multiplier"].as_f64().unwrap_or(0.01) as f32,
            mbstd_group_size: get_usize(&kwargs["epilogue_kwargs"]["mbstd_group_size"], 4),
            mbstd_channels: dim(&conv, 1, path)?.saturating_sub(c4),
            conv_clamp: match kwargs.get("conv_clamp") {
                None => Some(256.0),
                Some(v) => v.as_f64().map(|c| c as f32),
            },
        })
    }

    /// The `D_kwargs` JSON this architecture round-trips through (written into exported files).
    pub fn kwargs_json(&self) -> Value {
        json!({
            "class_name": CLASS_NAME,
            "c_dim": self.c_dim,
            "img_resolution": self.img_resolution,
            "img_channels": self.img_channels,
            "seg_channels": self.seg_channels,
            "cmap_dim": self.cmap_dim,
            "architecture": "resnet",
            "conv_clamp": self.conv_clamp,
            "mapping_kwargs": { "num_layers": self.mapping_layers, "lr_multiplier": self.mapping_lr_mul },
            "epilogue_kwargs": { "mbstd_group_size": self.mbstd_group_size, "mbstd_num_channels": self.mbstd_channels },
        })
    }
}

/// Refuses other discriminator classes and architectures named in the metadata (a V1 file would also fail the key
/// check, with a less telling message).
fn check_class(kwargs: &Value, w: &WeightMap, path: &Path) -> Result<()> {
    let class = kwargs["class_name"].as_str().map(str::to_string).or_else(|| w.metadata.get("class_name").cloned());
    if let Some(class) = class {
        if class.trim_matches('"') != CLASS_NAME {
            return Err(input_error(path, format!("discriminator class {class} is not {CLASS_NAME}")));
        }
    }
    if let Some(a) = kwargs["architecture"].as_str() {
        if a != "resnet" {
            return Err(input_error(path, format!("discriminator architecture '{a}' is not 'resnet'")));
        }
    }
    Ok(())
}

/// The `b{res}` blocks of the file (every `b{res}.conv0.weight`), highest first; they must halve down to 8.
fn block_resolutions(w: &WeightMap, path: &Path) -> Result<Vec<usize>> {
    let mut res: Vec<usize> =
        w.tensors.keys().filter_map(|k| k.strip_prefix('b')?.strip_suffix(".conv0.weight")?.parse().ok()).collect();
    res.sort_unstable_by(|a, b| b.cmp(a));
    let halving = res.windows(2).all(|p| p[1] * 2 == p[0]);
    if res.is_empty() || !halving || res.last() != Some(&8) || !res[0].is_power_of_two() {
        return Err(input_error(path, format!("discriminator blocks b{res:?} do not halve from a power of two to 8")));
    }
    Ok(res)
}

/// Dimension `i` of a shape, or an error naming the file.
fn dim(shape: &[usize], i: usize, path: &Path) -> Result<usize> {
    shape.get(i).copied().ok_or_else(|| input_error(path, format!("tensor of shape {shape:?} lacks dimension {i}")))
}
