//! GCFSR's architecture: the kind (controllable or blind), the output size, the style width and the channel table.
//!
//! The released models and the reference fixtures differ only in these numbers, and every one of them shows in a
//! tensor shape, so [`GcfsrConfig::from_shapes`] reads them off a `state_dict` instead of trusting a table.
//! [`GcfsrConfig::keys`] lists every (name, shape) that configuration's `state_dict` holds, which makes loading
//! strict (a missing, extra or mis-shaped tensor is an error) and drives the random initialisation. The kind cannot
//! be told from the shapes (both classes have the same tensors), so it comes from the file's metadata or the caller.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::Result;

use crate::error::input_error;

/// Which of GCFSR's two networks a set of weights belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GcfsrKind {
    /// `GCFSR`: conditioned on `in_size` = down-sampling factor / 64.
    Controllable,
    /// `GCFSR_blind`: `in_size` fixed to 1 inside the network.
    Blind,
}

impl GcfsrKind {
    /// The name written to and read from file metadata (`controllable` or `blind`).
    pub fn as_str(self) -> &'static str {
        match self {
            GcfsrKind::Controllable => "controllable",
            GcfsrKind::Blind => "blind",
        }
    }

    /// Parses a metadata value: `controllable` / `blind`, or GCFSR's class names `GCFSR` / `GCFSR_blind`.
    pub fn parse(s: &str) -> Option<Self> {
        match s.trim() {
            "controllable" | "GCFSR" => Some(GcfsrKind::Controllable),
            "blind" | "GCFSR_blind" => Some(GcfsrKind::Blind),
            _ => None,
        }
    }

    /// The kind stated in safetensors metadata: a `kind` entry, or the `class` of a JSON `config` entry (as the
    /// reference fixtures write it).
    pub fn from_metadata(meta: &std::collections::HashMap<String, String>) -> Option<Self> {
        if let Some(kind) = meta.get("kind").and_then(|k| Self::parse(k)) {
            return Some(kind);
        }
        let config: serde_json::Value = serde_json::from_str(meta.get("config")?).ok()?;
        Self::parse(config.get("class")?.as_str()?)
    }
}

/// The numbers that fix a GCFSR network.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct GcfsrConfig {
    /// Controllable or blind.
    pub kind: GcfsrKind,
    /// Side S of the input and output images (a power of two, at least 16).
    pub out_size: usize,
    /// Width F of one style code.
    pub num_style_feat: usize,
    /// Width of the features at each resolution 4, 8, 16, …, S.
    pub channels: BTreeMap<usize, usize>,
}

impl GcfsrConfig {
    /// L = log2 S.
    pub fn log_size(&self) -> usize {
        self.out_size.trailing_zeros() as usize
    }

    /// Number of style codes, 2L − 6.
    pub fn num_latent(&self) -> usize {
        2 * self.log_size() - 6
    }

    /// Number of StyleConv layers (and noise inputs), 2L − 7.
    pub fn num_layers(&self) -> usize {
        2 * self.log_size() - 7
    }

    /// Width at resolution `res` (0 when the table lacks it; [`GcfsrConfig::check`] rejects such tables).
    pub fn width(&self, res: usize) -> usize {
        self.channels.get(&res).copied().unwrap_or(0)
    }

    /// The encoder's resolutions S, S/2, …, 16: one condition level each.
    pub fn encoder_resolutions(&self) -> Vec<usize> {
        (4..=self.log_size()).rev().map(|l| 1 << l).collect()
    }

    /// The up-sampling decoder blocks' resolutions 32, 64, …, S.
    pub fn decoder_resolutions(&self) -> Vec<usize> {
        (5..=self.log_size()).map(|l| 1 << l).collect()
    }

    /// Side of the noise image of StyleConv layer `n`: 16, then 32, 32, 64, 64, …, S, S.
    pub fn noise_resolution(&self, n: usize) -> usize {
        1 << (4 + n.div_ceil(2))
    }

    /// Channels out of `final_down2` (C\[4\]/2 for the controllable model, C\[4\] for the blind one).
    pub fn style_map_channels(&self) -> usize {
        match self.kind {
            GcfsrKind::Controllable => self.width(4) / 2,
            GcfsrKind::Blind => self.width(4),
        }
    }

    /// Side of the unused `noises.noise{n}` buffer: StyleGAN2's resolution of layer n, 2^((n + 5) / 2).
    pub fn noise_buffer_resolution(n: usize) -> usize {
        1 << ((n + 5) / 2)
    }

    /// Checks that the numbers describe a network GCFSR can build; `path` names the source in the error.
    pub fn check(&self, path: &Path) -> Result<()> {
        if !self.out_size.is_power_of_two() || self.out_size < 16 {
            return Err(input_error(path, format!("out_size {} is not a power of two of at least 16", self.out_size)));
        }
        if self.num_style_feat == 0 {
            return Err(input_error(path, "num_style_feat is 0"));
        }
        if let Some(res) = (2..=self.log_size()).map(|l| 1usize << l).find(|r| self.width(*r) == 0) {
            return Err(input_error(path, format!("no channel width for resolution {res}")));
        }
        if self.style_map_channels() == 0 {
            return Err(input_error(
                path,
                format!("width {} at resolution 4 leaves final_down2 no channel", self.width(4)),
            ));
        }
        Ok(())
    }

    /// Reads the configuration off `state_dict` shapes (`shape_of(name)`), for a network of `kind`.
    ///
    /// L follows from the number of `conv_body_down.*` layers, the widths from the output channels of the encoder
    /// convolutions and `final_down1/2`, and F from `final_linear`'s outputs over 2L − 6 style codes. The controllable
    /// model only shows C\[4\]/2; C\[4\] is then taken as twice that, which builds the same network.
    pub fn from_shapes(kind: GcfsrKind, shape_of: &dyn Fn(&str) -> Option<Vec<usize>>, path: &Path) -> Result<Self> {
        let out_channels = |name: &str, rank: usize| -> Result<usize> {
            match shape_of(name) {
                Some(s) if s.len() == rank && s[0] > 0 => Ok(s[0]),
                Some(s) => Err(input_error(path, format!("tensor {name} has shape {s:?}, not a rank-{rank} weight"))),
                None => Err(input_error(path, format!("missing tensor {name} (needed to read the architecture)"))),
            }
        };
        let downs = (0..).take_while(|i| shape_of(&format!("conv_body_down.{i}.1.weight")).is_some()).count();
        let log_size = downs + 4;
        if log_size >= usize::BITS as usize {
            return Err(input_error(path, format!("{downs} encoder layers is not a plausible GCFSR")));
        }
        let out_size = 1usize << log_size;
        let mut channels = BTreeMap::new();
        channels.insert(out_size, out_channels("conv_body_first.0.weight", 4)?);
        for i in 0..downs {
            channels.insert(out_size >> (i + 1), out_channels(&format!("conv_body_down.{i}.1.weight"), 4)?);
        }
        channels.insert(8, out_channels("final_down1.1.weight", 4)?);
        let style_map = out_channels("final_down2.1.weight", 4)?;
        channels.insert(4, if kind == GcfsrKind::Controllable { 2 * style_map } else { style_map });
        let linear_out = out_channels("final_linear.weight", 2)?;
        let num_latent = 2 * log_size - 6;
        if !linear_out.is_multiple_of(num_latent) {
            return Err(input_error(
                path,
                format!("final_linear has {linear_out} outputs, not a multiple of the {num_latent} style codes"),
            ));
        }
        let config = Self { kind, out_size, num_style_feat: linear_out / num_latent, channels };
        config.check(path)?;
        Ok(config)
    }

    /// Every tensor of this configuration's `state_dict`: (name, shape), with GCFSR's names and PyTorch shapes.
    pub fn keys(&self) -> Vec<(String, Vec<usize>)> {
        let mut keys = Vec::new();
        self.encoder_keys(&mut keys);
        self.decoder_keys(&mut keys);
        for n in 0..self.num_layers() {
            let r = Self::noise_buffer_resolution(n);
            keys.push((format!("noises.noise{n}"), vec![1, 1, r, r]));
        }
        keys
    }

    fn encoder_keys(&self, keys: &mut Vec<(String, Vec<usize>)>) {
        let s = self.out_size;
        let (c, f) = (|r| self.width(r), self.num_style_feat);
        let mut push = |name: String, shape: Vec<usize>| keys.push((name, shape));
        push("conv_body_first.0.weight".into(), vec![c(s), 3, 3, 3]);
        push("conv_body_first.1.bias".into(), vec![c(s)]);
        for (i, r) in self.encoder_resolutions().into_iter().skip(1).enumerate() {
            push(format!("conv_body_down.{i}.1.weight"), vec![c(r), c(2 * r), 3, 3]);
            push(format!("conv_body_down.{i}.2.bias"), vec![c(r)]);
        }
        for (j, r) in self.encoder_resolutions().into_iter().enumerate() {
            for which in ["condition_scale1", "condition_scale2"] {
                push(format!("{which}.{j}.weight"), vec![c(r), 1]);
                push(format!("{which}.{j}.bias"), vec![c(r)]);
            }
            push(format!("condition_shift.{j}.0.weight"), vec![c(r), c(r), 3, 3]);
            push(format!("condition_shift.{j}.0.bias"), vec![c(r)]);
        }
        let d = self.style_map_channels();
        push("final_down1.1.weight".into(), vec![c(8), c(16), 3, 3]);
        push("final_down1.2.bias".into(), vec![c(8)]);
        push("final_down2.1.weight".into(), vec![d, c(8), 3, 3]);
        push("final_down2.2.bias".into(), vec![d]);
        push("final_linear.weight".into(), vec![f * self.num_latent(), d * 16]);
        push("final_linear.bias".into(), vec![f * self.num_latent()]);
    }

    fn decoder_keys(&self, keys: &mut Vec<(String, Vec<usize>)>) {
        let (c, f) = (|r| self.width(r), self.num_style_feat);
        keys.push(("final_conv.0.weight".into(), vec![c(16), c(16), 3, 3]));
        keys.push(("final_conv.1.bias".into(), vec![c(16)]));
        style_conv_keys(keys, "style_conv1", c(16), c(16), f);
        to_rgb_keys(keys, "to_rgb1", c(16), f);
        for (k, r) in self.decoder_resolutions().into_iter().enumerate() {
            style_conv_keys(keys, &format!("style_convs.{}", 2 * k), c(r / 2), c(r), f);
            style_conv_keys(keys, &format!("style_convs.{}", 2 * k + 1), c(r), c(r), f);
            to_rgb_keys(keys, &format!("to_rgbs.{k}"), c(r), f);
        }
    }
}

fn modulated_conv_keys(
    keys: &mut Vec<(String, Vec<usize>)>,
    prefix: &str,
    cin: usize,
    cout: usize,
    k: usize,
    f: usize,
) {
    keys.push((format!("{prefix}.weight"), vec![1, cout, cin, k, k]));
    keys.push((format!("{prefix}.modulation.weight"), vec![cin, f]));
    keys.push((format!("{prefix}.modulation.bias"), vec![cin]));
}

fn style_conv_keys(keys: &mut Vec<(String, Vec<usize>)>, prefix: &str, cin: usize, cout: usize, f: usize) {
    modulated_conv_keys(keys, &format!("{prefix}.modulated_conv"), cin, cout, 3, f);
    keys.push((format!("{prefix}.weight"), vec![1]));
    keys.push((format!("{prefix}.activate.bias"), vec![cout]));
}

fn to_rgb_keys(keys: &mut Vec<(String, Vec<usize>)>, prefix: &str, cin: usize, f: usize) {
    modulated_conv_keys(keys, &format!("{prefix}.modulated_conv"), cin, 3, 1, f);
    keys.push((format!("{prefix}.bias"), vec![1, 3, 1, 1]));
}
