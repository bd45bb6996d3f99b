//! The generator's architecture: every size (w_dim, channels, resolutions, super-resolution layout), either the
//! released PanoHead configuration or read from the tensor shapes and metadata of a weights file.

use std::path::Path;

use anyhow::Result;

use super::{metadata_json, WeightMap};
use crate::error::input_error;

/// One StyleGAN2 synthesis network: block resolutions (4, 8, …) and their channel counts.
#[derive(Debug, Clone, PartialEq)]
pub struct SynthesisArch {
    /// Block resolutions 4, 8, … up to the output resolution.
    pub resolutions: Vec<usize>,
    /// Feature channels of each block (its conv1 outputs).
    pub channels: Vec<usize>,
    /// Channels of the output image (288 for the released backbone's tri-grid, 32 for its background).
    pub img_channels: usize,
}

impl SynthesisArch {
    /// StyleGAN2's channel rule min(channel_base / res, channel_max) for blocks 4 … `resolution`.
    pub fn from_rule(resolution: usize, channel_base: usize, channel_max: usize, img_channels: usize) -> Self {
        let resolutions: Vec<usize> = (2..=resolution.trailing_zeros()).map(|l| 1usize << l).collect();
        let channels = resolutions.iter().map(|r| (channel_base / r).min(channel_max)).collect();
        Self { resolutions, channels, img_channels }
    }

    /// Number of w vectors consumed: one per conv layer plus the last ToRGB.
    pub fn num_ws(&self) -> usize {
        1 + 2 * (self.resolutions.len() - 1) + 1
    }

    /// Output resolution.
    pub fn resolution(&self) -> usize {
        *self.resolutions.last().expect("at least one block")
    }
}

/// One super-resolution block: input/output channels and output resolution.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SrBlockArch {
    /// Channels into conv0.
    pub in_channels: usize,
    /// Channels out of conv0 and conv1 (and into the ToRGB).
    pub out_channels: usize,
    /// Output side in pixels.
    pub resolution: usize,
}

/// Everything about the generator's shapes, read from a weights file or built for a known configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct Architecture {
    /// Size of the latent z (512 released).
    pub z_dim: usize,
    /// Size of the camera label (25: cam2world 4×4 + intrinsics 3×3); 0 = unconditional.
    pub c_dim: usize,
    /// Size of w (512 released).
    pub w_dim: usize,
    /// Width of the camera-label embedding (0 without conditioning).
    pub embed_features: usize,
    /// FC layers of the backbone's mapping network.
    pub mapping_layers: usize,
    /// Equalised-lr multiplier of the mapping layers (`mapping_kwargs.lr_multiplier`, 0.01 released).
    pub mapping_lr_mul: f32,
    /// The tri-grid backbone (`backbone.synthesis`).
    pub backbone: SynthesisArch,
    /// The background network (`bcg_synthesis`), if the file has one.
    pub background: Option<SynthesisArch>,
    /// The super-resolution blocks, in order.
    pub sr_blocks: Vec<SrBlockArch>,
    /// Resolution the super-resolution input is resized to (blocks at a higher resolution up-sample).
    pub sr_input_resolution: usize,
    /// Decoder input: features per tri-grid plane (32 released).
    pub decoder_in: usize,
    /// Hidden width of the decoder (64 released).
    pub decoder_hidden: usize,
    /// Decoder outputs: density + colour features (33 released).
    pub decoder_out: usize,
    /// Whether the file has the raw-image ToRGB `torgb`.
    pub torgb_raw: bool,
    /// t_mapping (camera self-adaptation): (embed features, layers, output dim).
    pub t_mapping: Option<(usize, usize, usize)>,
}

impl Architecture {
    /// The released PanoHead configuration (docs/generator.md §1).
    pub fn released() -> Self {
        Self {
            z_dim: 512,
            c_dim: 25,
            w_dim: 512,
            embed_features: 512,
            mapping_layers: 2,
            mapping_lr_mul: 0.01,
            backbone: SynthesisArch::from_rule(256, 32768, 512, 288),
            background: Some(SynthesisArch::from_rule(128, 16384, 512, 32)),
            sr_blocks: vec![
                SrBlockArch { in_channels: 32, out_channels: 256, resolution: 256 },
                SrBlockArch { in_channels: 256, out_channels: 128, resolution: 512 },
            ],
            sr_input_resolution: 128,
            decoder_in: 32,
            decoder_hidden: 64,
            decoder_out: 33,
            torgb_raw: true,
            t_mapping: Some((3, 2, 3)),
        }
    }

    /// Reads the architecture from tensor shapes; `path` names the file in errors.
    pub fn from_shapes(w: &WeightMap, path: &Path) -> Result<Self> {
        let need = |name: &str, rank: usize| -> Result<Vec<usize>> {
            match w.shape(name) {
                Some(s) if s.len() == rank => Ok(s.to_vec()),
                Some(s) => Err(input_error(path, format!("tensor {name} has shape {s:?}, expected rank {rank}"))),
                None => Err(input_error(path, format!("missing tensor {name}"))),
            }
        };
        let fc0 = need("backbone.mapping.fc0.weight", 2)?;
        let (c_dim, embed_features) = match w.shape("backbone.mapping.embed.weight") {
            Some(_) => {
                let e = need("backbone.mapping.embed.weight", 2)?;
                (e[1], e[0])
            }
            None => (0, 0),
        };
        let z_dim = fc0[1]
            .checked_sub(embed_features)
            .ok_or_else(|| input_error(path, "backbone.mapping.fc0.weight is narrower than the c embedding"))?;
        let mapping_layers = (0..).take_while(|i| w.has(&format!("backbone.mapping.fc{i}.weight"))).count();
        let w_dim = need(&format!("backbone.mapping.fc{}.weight", mapping_layers - 1), 2)?[0];
        let backbone = synthesis_from_shapes(w, "backbone.synthesis", path)?
            .ok_or_else(|| input_error(path, "missing tensor backbone.synthesis.b4.const"))?;
        let background = synthesis_from_shapes(w, "bcg_synthesis", path)?;
        let mut sr_blocks = Vec::new();
        for k in 0.. {
            let p = format!("superresolution.block{k}");
            if !w.has(&format!("{p}.conv0.weight")) {
                break;
            }
            let conv0 = need(&format!("{p}.conv0.weight"), 4)?;
            let noise = need(&format!("{p}.conv1.noise_const"), 2)?;
            sr_blocks.push(SrBlockArch { in_channels: conv0[1], out_channels: conv0[0], resolution: noise[0] });
        }
        if sr_blocks.is_empty() {
            return Err(input_error(path, "missing tensor superresolution.block0.conv0.weight"));
        }
        let meta_sr_input = metadata_json(w, "init_kwargs")
            .and_then(|v| v.get("sr_input_resolution").and_then(serde_json::Value::as_u64))
            .map(|x| x as usize);
        let sr_input_resolution = meta_sr_input.unwrap_or_else(|| sr_blocks[0].resolution.min(128));
        let dec0 = need("decoder.net.0.weight", 2)?;
        let dec2 = need("decoder.net.2.weight", 2)?;
        let t_mapping = if w.has("t_mapping.fc0.weight") {
            let e = need("t_mapping.embed.weight", 2)?;
            let layers = (0..).take_while(|i| w.has(&format!("t_mapping.fc{i}.weight"))).count();
            let out = need(&format!("t_mapping.fc{}.weight", layers - 1), 2)?[0];
            Some((e[0], layers, out))
        } else {
            None
        };
        let mapping_lr_mul = metadata_json(w, "init_kwargs")
            .and_then(|v| v.pointer("/mapping_kwargs/lr_multiplier").and_then(serde_json::Value::as_f64))
            .unwrap_or(0.01) as f32;
        Ok(Self {
            z_dim,
            c_dim,
            w_dim,
            embed_features,
            mapping_layers,
            mapping_lr_mul,
            backbone,
            background,
            sr_blocks,
            sr_input_resolution,
            decoder_in: dec0[1],
            decoder_hidden: dec0[0],
            decoder_out: dec2[0],
            torgb_raw: w.has("torgb.weight"),
            t_mapping,
        })
    }

    /// Tri-grid depth D (backbone channels = 3 planes × features × D).
    pub fn triplane_depth(&self) -> usize {
        self.backbone.img_channels / (3 * self.decoder_in)
    }

    /// Number of parameters (learnable tensors, buffers excluded).
    pub fn num_params(&self) -> usize {
        self.keys().iter().filter(|(n, _)| !is_buffer(n)).map(|(_, s)| s.iter().product::<usize>().max(1)).sum()
    }
}

/// Whether a state-dict entry is a buffer (not learnable): filters, noise constants, `w_avg`.
pub fn is_buffer(name: &str) -> bool {
    name.ends_with("resample_filter") || name.ends_with("noise_const") || name.ends_with("w_avg")
}

fn synthesis_from_shapes(w: &WeightMap, prefix: &str, path: &Path) -> Result<Option<SynthesisArch>> {
    let Some(c) = w.shape(&format!("{prefix}.b4.const")) else { return Ok(None) };
    if c.len() != 3 {
        return Err(input_error(path, format!("tensor {prefix}.b4.const has shape {c:?}, expected rank 3")));
    }
    let mut resolutions = Vec::new();
    let mut channels = Vec::new();
    let mut img_channels = 0;
    let mut res = 4;
    while let Some(s) = w.shape(&format!("{prefix}.b{res}.conv1.weight")) {
        resolutions.push(res);
        channels.push(s[0]);
        img_channels = w
            .shape(&format!("{prefix}.b{res}.torgb.weight"))
            .ok_or_else(|| input_error(path, format!("missing tensor {prefix}.b{res}.torgb.weight")))?[0];
        res *= 2;
    }
    if resolutions.is_empty() {
        return Err(input_error(path, format!("missing tensor {prefix}.b4.conv1.weight")));
    }
    Ok(Some(SynthesisArch { resolutions, channels, img_channels }))
}
