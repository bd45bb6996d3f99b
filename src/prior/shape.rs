//! The size of a generator to train: a PanoHead-architecture generator scaled to what two CPU cores can train
//! (a small tri-grid, a narrow backbone, a low neural rendering resolution with one ×2 super-resolution step).
//!
//! [`PriorShape::architecture`] and [`PriorShape::settings`] give the same [`Architecture`] and [`RenderSettings`]
//! a converted PanoHead file carries, and [`PriorShape::random_generator`] builds it with StyleGAN2's
//! initialisation, so a trained prior is saved and loaded exactly like PanoHead's weights. Unlike the released
//! model it is unconditional (no camera label in the mapping, no camera self-adaptation), has no background
//! network (views are composited onto white) and its cameras orbit the generator origin.

use burn::prelude::*;

use super::config::{NoiseMode, RenderSettings};
use super::generator::Generator;
use super::weights::{Architecture, SrBlockArch, SynthesisArch, WeightMap};

/// Sizes of a trainable generator.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PriorShape {
    /// Size of z and of w.
    pub latent_dim: usize,
    /// FC layers of the mapping network.
    pub mapping_layers: usize,
    /// Side of each tri-grid plane.
    pub trigrid_resolution: usize,
    /// StyleGAN2's channel rule for the backbone: min(channel_base / res, channel_max).
    pub channel_base: usize,
    /// Widest backbone block.
    pub channel_max: usize,
    /// Features per tri-grid plane (the decoder's input).
    pub plane_features: usize,
    /// Depth of the tri-grid (PanoHead: 3).
    pub triplane_depth: usize,
    /// Hidden width of the decoder.
    pub decoder_hidden: usize,
    /// Colour features the decoder renders (the super-resolution input channels).
    pub render_features: usize,
    /// Channels of the two super-resolution blocks.
    pub sr_channels: [usize; 2],
    /// Side of the ray-marched image.
    pub neural_rendering_resolution: usize,
    /// Coarse and fine samples per ray.
    pub samples_per_ray: [usize; 2],
    /// Near and far depth of the coarse samples (camera radius 2.7).
    pub ray_range: [f32; 2],
}

impl Default for PriorShape {
    fn default() -> Self {
        Self {
            latent_dim: 128,
            mapping_layers: 2,
            trigrid_resolution: 64,
            channel_base: 4096,
            channel_max: 128,
            plane_features: 16,
            triplane_depth: 3,
            decoder_hidden: 64,
            render_features: 32,
            sr_channels: [64, 32],
            neural_rendering_resolution: 32,
            samples_per_ray: [24, 24],
            ray_range: [2.25, 3.15],
        }
    }
}

impl PriorShape {
    /// Side of the super-resolved image (twice the neural rendering resolution).
    pub fn image_resolution(&self) -> usize {
        2 * self.neural_rendering_resolution
    }

    /// The generator's architecture.
    pub fn architecture(&self) -> Architecture {
        let r = self.neural_rendering_resolution;
        Architecture {
            z_dim: self.latent_dim,
            c_dim: 0,
            w_dim: self.latent_dim,
            embed_features: 0,
            mapping_layers: self.mapping_layers,
            mapping_lr_mul: 0.01,
            backbone: SynthesisArch::from_rule(
                self.trigrid_resolution,
                self.channel_base,
                self.channel_max,
                3 * self.plane_features * self.triplane_depth,
            ),
            background: None,
            sr_blocks: vec![
                SrBlockArch { in_channels: self.render_features, out_channels: self.sr_channels[0], resolution: r },
                SrBlockArch { in_channels: self.sr_channels[0], out_channels: self.sr_channels[1], resolution: 2 * r },
            ],
            sr_input_resolution: r,
            decoder_in: self.plane_features,
            decoder_hidden: self.decoder_hidden,
            decoder_out: 1 + self.render_features,
            torgb_raw: true,
            t_mapping: None,
        }
    }

    /// Rendering settings: PanoHead's, with this shape's sampling, white compositing, cameras about the origin,
    /// no fp16 clamp and the raw image kept separate from the super-resolution's skip connection.
    pub fn settings(&self) -> RenderSettings {
        RenderSettings {
            depth_resolution: self.samples_per_ray[0],
            depth_resolution_importance: self.samples_per_ray[1],
            ray_start: self.ray_range[0],
            ray_end: self.ray_range[1],
            white_back: true,
            sr_noise_mode: NoiseMode::None,
            sr_conv_clamp: None,
            sr_inplace_alias: false,
            neural_rendering_resolution: self.neural_rendering_resolution,
            avg_camera_pivot: [0.0, 0.0, 0.0],
            ..RenderSettings::default()
        }
    }

    /// A generator of this shape with StyleGAN2's initialisation from `seed`.
    pub fn random_generator(&self, seed: u64, device: &Device) -> anyhow::Result<Generator> {
        let arch = self.architecture();
        let weights = WeightMap::random(&arch, seed);
        Generator::build(&weights, arch, self.settings(), device)
    }
}
