//! The PanoHead-style tri-plane generator (the 3D-aware GAN prior that supplies AvatarBack's pseudo back views).
//!
//! A faithful port of PanoHead's `TriPlaneGenerator` as burn modules that loads PanoHead's own weights by their
//! `state_dict` names: the mapping network with camera conditioning and truncation ([`mapping`]), the StyleGAN2
//! "skip" backbone that writes a 3 × 32 × 3 tri-grid ([`synthesis`], [`layers`]), our differentiable tri-grid sampler
//! ([`trigrid`]), the OSG decoder ([`decoder`]), the importance renderer in a stochastic and a deterministic mode
//! ([`renderer`]), the background network ([`background`]), the raw ToRGB and the super-resolution stage
//! ([`superres`]). [`generator::Generator`] ties them into PanoHead's `mapping` / `synthesis`; [`weights`] reads,
//! validates and writes the safetensors file, [`named`] reaches every tensor by its PanoHead name, [`camera`] holds
//! PanoHead's camera conventions. Everything runs on the CPU backends and on wgpu inside one autodiff graph, so
//! inversion can optimise w and all weights together. For training, [`shape`] sizes a generator for two CPU cores,
//! [`train`] fits it to the procedural population as an auto-decoder, [`discriminator`] ports PanoHead's dual
//! discriminator and [`gan_loss`] its GAN losses (logistic loss, R1 with lazy regularisation, blur fade).
//!
//! Five hand-written ops make the CPU backends fast where composed burn ops were slow (docs/generator.md §18.1):
//! [`softplus`] (also WGSL), the tri-grid sampler's CPU arm, [`im2col`] columns under the dense convolutions,
//! the decoder MLP ([`mlp`]) and the modulated convolution's epilogue ([`epilogue`]); `host_op` holds what
//! their CPU arms share.

pub mod adam_step;
pub mod background;
pub mod bench;
pub mod camera;
pub mod colprod;
pub mod composite;
pub mod config;
pub mod decoder;
pub mod demod;
pub mod discriminator;
pub mod epilogue;
pub mod fir;
pub mod gan_loss;
pub mod generator;
mod host_gemm;
mod host_op;
pub mod im2col;
pub mod layers;
pub mod mapping;
pub mod mlp;
pub mod named;
pub mod optim;
pub mod overlap_add;
pub mod renderer;
pub mod resize;
pub mod shape;
pub mod softplus;
pub mod superres;
pub mod synthesis;
pub mod train;
pub mod trigrid;
pub mod weights;

pub use config::{NoiseMode, RenderSettings, Sampling};
pub use generator::{Generator, SynthesisOptions, SynthesisOutput};
pub use weights::{Architecture, WeightMap};
