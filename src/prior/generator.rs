//! The PanoHead tri-plane generator as one burn [`Module`]: mapping, camera self-adaptation, backbone, renderer,
//! background, raw ToRGB and super-resolution, with PanoHead's `mapping` / `synthesis` entry points.
//!
//! Every learnable tensor is a burn `Param`, so inversion can optimise w and all weights in one autodiff graph; the
//! buffers (`w_avg`, `noise_const`, resampling filters) are plain tensors. [`Generator::load`] builds the modules from
//! a safetensors file after checking it against the architecture its shapes imply (see [`super::weights`]).

use std::path::Path;

use anyhow::Result;
use burn::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::background::{background_features, composite};
use super::config::{NoiseMode, RenderSettings, Sampling};
use super::decoder::Decoder;
use super::layers::{Loader, ToRgb};
use super::mapping::{apply_delta_c, Mapping};
use super::renderer::{render, RenderJob};
use super::superres::SuperResolution;
use super::synthesis::SynthesisNetwork;
use super::weights::{Architecture, WeightMap};

/// The generator.
#[derive(Module, Debug)]
pub struct Generator {
    /// z, c → ws (`backbone.mapping`).
    pub mapping: Mapping,
    /// Camera self-adaptation z, c → δc (`t_mapping`), when the file has one.
    pub t_mapping: Option<Mapping>,
    /// ws → tri-grid [N, 3·C·D, H, W] (`backbone.synthesis`).
    pub backbone: SynthesisNetwork,
    /// ws → background feature image (`bcg_synthesis`), when the file has one.
    pub background: Option<SynthesisNetwork>,
    /// Mean tri-grid feature → density and colour features (`decoder`).
    pub decoder: Decoder,
    /// Rendered features + last w → raw RGB (`torgb`); without it the raw image is the first three feature
    /// channels.
    pub torgb: Option<ToRgb>,
    /// Raw image and features, styled by the last w → the super-resolved image (`superresolution`).
    pub superres: SuperResolution,
    /// The sizes read from the weights file.
    #[module(skip)]
    pub arch: Architecture,
    /// Rendering and sampling settings from the file's metadata (PanoHead's defaults otherwise).
    #[module(skip)]
    pub settings: RenderSettings,
}

/// Options of one `synthesis` call.
#[derive(Debug, Clone)]
pub struct SynthesisOptions {
    /// Noise of the backbone and background (the SR uses the settings' `sr_noise_mode`).
    pub noise: NoiseMode,
    /// Jittered (PanoHead at inference) or fixed ray samples.
    pub sampling: Sampling,
    /// Neural rendering resolution; `None` = the file's setting.
    pub neural_rendering_resolution: Option<usize>,
    /// Whether to return the tri-grid.
    pub return_planes: bool,
    /// Seed of the stochastic sampler.
    pub seed: u64,
}

impl Default for SynthesisOptions {
    fn default() -> Self {
        Self {
            noise: NoiseMode::Const,
            sampling: Sampling::Deterministic,
            neural_rendering_resolution: None,
            return_planes: false,
            seed: 0,
        }
    }
}

/// What `synthesis` returns (PanoHead's dictionary).
#[derive(Debug, Clone)]
pub struct SynthesisOutput {
    /// Super-resolved image [N, 3, R, R], nominally in [−1, 1].
    pub image: Tensor<4>,
    /// Raw RGB at the neural rendering resolution [N, 3, r, r].
    pub image_raw: Tensor<4>,
    /// Expected depth [N, 1, r, r].
    pub image_depth: Tensor<4>,
    /// Σw·1.002 − 0.001 [N, 1, r, r].
    pub image_mask: Tensor<4>,
    /// The tri-grid [N, 288, H, W] when requested.
    pub planes: Option<Tensor<4>>,
}

impl Generator {
    /// Loads a generator from a safetensors file (PanoHead key names, optional `param.` prefix).
    pub fn load(path: &Path, device: &Device) -> Result<Self> {
        let weights = WeightMap::load(path)?;
        Self::from_weights(&weights, path, device)
    }

    /// Builds the generator from parsed weights; `path` names the source in errors.
    pub fn from_weights(weights: &WeightMap, path: &Path, device: &Device) -> Result<Self> {
        let arch = Architecture::from_shapes(weights, path)?;
        arch.check(path)?;
        weights.validate(&arch.keys(), path)?;
        let settings = RenderSettings::from_metadata(&weights.metadata);
        Self::build(weights, arch, settings, device)
    }

    /// Builds the generator for a known architecture from (validated) weights.
    pub fn build(weights: &WeightMap, arch: Architecture, settings: RenderSettings, device: &Device) -> Result<Self> {
        let l = Loader { weights, device };
        let num_ws = arch.backbone.num_ws();
        let mapping = Mapping::load(
            &l,
            "backbone.mapping",
            arch.mapping_layers,
            arch.c_dim > 0,
            arch.mapping_lr_mul,
            false,
            num_ws,
        )?;
        let t_mapping = match arch.t_mapping {
            Some((_, layers, _)) => Some(Mapping::load(&l, "t_mapping", layers, arch.c_dim > 0, 1.0, true, 1)?),
            None => None,
        };
        let backbone = SynthesisNetwork::load(&l, "backbone.synthesis", &arch.backbone)?;
        let background = match &arch.background {
            Some(b) => Some(SynthesisNetwork::load(&l, "bcg_synthesis", b)?),
            None => None,
        };
        let decoder = Decoder::load(&l, settings.decoder_lr_mul)?;
        let torgb = if arch.torgb_raw { Some(ToRgb::load(&l, "torgb", None)?) } else { None };
        let superres = SuperResolution::load(
            &l,
            &arch.sr_blocks,
            arch.sr_input_resolution,
            settings.sr_conv_clamp,
            settings.sr_antialias,
        )?;
        Ok(Self { mapping, t_mapping, backbone, background, decoder, torgb, superres, arch, settings })
    }

    /// The conditioning label as the mapping sees it (× c_scale, or zeros when conditioning is off).
    fn conditioning(&self, c: Tensor<2>) -> Tensor<2> {
        if self.settings.c_gen_conditioning_zero {
            c.zeros_like()
        } else {
            c.mul_scalar(self.settings.c_scale)
        }
    }

    /// z [N, z_dim], c [N, 25] → ws [N, num_ws, w_dim], truncated (ψ, cutoff rows; all rows when `None`).
    pub fn mapping(&self, z: Tensor<2>, c: Tensor<2>, psi: f32, cutoff: Option<usize>) -> Tensor<3> {
        self.mapping.forward(z, self.conditioning(c), psi, cutoff)
    }

    /// The camera self-adaptation δc [N, 3] (zeros without a `t_mapping`).
    pub fn delta_c(&self, z: Tensor<2>, c: Tensor<2>, psi: f32, cutoff: Option<usize>) -> Tensor<2> {
        let n = z.dims()[0];
        match &self.t_mapping {
            Some(t) => {
                let d = t.forward(z, self.conditioning(c), psi, cutoff);
                let k = d.dims()[2];
                d.reshape([n, k])
            }
            None => Tensor::zeros([n, 3], &z.device()),
        }
    }

    /// c with δc added to its translation entries 3, 7, 11.
    pub fn adapt_camera(&self, z: Tensor<2>, c: Tensor<2>, psi: f32, cutoff: Option<usize>) -> Tensor<2> {
        let delta = self.delta_c(z, c.clone(), psi, cutoff);
        apply_delta_c(c, delta)
    }

    /// The tri-grid [N, 288, H, W] of ws.
    pub fn planes(&self, ws: Tensor<3>, noise: NoiseMode) -> Tensor<4> {
        self.backbone.forward(ws, noise)
    }

    /// Renders ws [N, num_ws, w_dim] from the cameras c [N, 25].
    pub fn synthesis(&self, ws: Tensor<3>, c: Tensor<2>, opts: &SynthesisOptions) -> SynthesisOutput {
        let planes = self.planes(ws.clone(), opts.noise);
        self.render_planes(planes, ws, c, opts)
    }

    /// [`Generator::synthesis`] from precomputed planes (several views of one w share one backbone pass).
    pub fn render_planes(
        &self,
        planes: Tensor<4>,
        ws: Tensor<3>,
        c: Tensor<2>,
        opts: &SynthesisOptions,
    ) -> SynthesisOutput {
        let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
        let res = opts.neural_rendering_resolution.unwrap_or(self.settings.neural_rendering_resolution);
        let [n, num_ws, wd] = ws.dims();
        let labels = labels_to_host(c);
        let planes = match (planes.dims()[0], labels.len()) {
            (1, k) if k > 1 => planes.repeat_dim(0, k),
            _ => planes,
        };
        let job = RenderJob { settings: &self.settings, sampling: opts.sampling, resolution: res };
        let out = render(planes.clone(), &self.decoder, &labels, &job, &mut rng);
        let ch = out.features.dims()[2];
        let features = out.features.swap_dims(1, 2).reshape([n, ch, res, res]);
        let weights = out.weights.reshape([n, 1, res, res]);
        let depth = out.depth.reshape([n, 1, res, res]);
        let features = match &self.background {
            Some(bcg) => {
                let b = background_features(bcg, ws.clone(), res, opts.noise, self.settings.sr_antialias);
                composite(features, weights.clone(), b)
            }
            None => features,
        };
        let last = ws.clone().narrow(1, num_ws - 1, 1).reshape([n, wd]);
        let image_raw = match &self.torgb {
            Some(t) => t.forward(features.clone(), last),
            None => features.clone().narrow(1, 0, 3),
        };
        let sr = self.superres.forward(
            image_raw.clone(),
            features,
            ws,
            self.settings.sr_noise_mode,
            self.settings.sr_inplace_alias,
        );
        let (image, image_raw) = (sr.image, sr.aliased_raw.unwrap_or(image_raw));
        let image_mask = weights.mul_scalar(1.0 + 2.0 * 0.001).sub_scalar(0.001);
        SynthesisOutput {
            image,
            image_raw,
            image_depth: depth,
            image_mask,
            planes: opts.return_planes.then_some(planes),
        }
    }

    /// Side of the generator's output image: the last super-resolution block's, else the neural rendering's.
    pub fn output_resolution(&self) -> usize {
        self.arch.sr_blocks.last().map_or(self.settings.neural_rendering_resolution, |b| b.resolution)
    }

    /// Number of learnable parameters.
    pub fn parameter_count(&self) -> usize {
        self.num_params()
    }
}

/// Camera labels [N, 25] → host rows.
pub fn labels_to_host(c: Tensor<2>) -> Vec<Vec<f32>> {
    let [n, d] = c.dims();
    let v = c.into_data().convert::<f32>().try_into_vec::<f32>().expect("f32 labels");
    (0..n).map(|i| v[i * d..(i + 1) * d].to_vec()).collect()
}
