//! GCFSR (He et al., "GCFSR: a Generative and Controllable Face Super Resolution Method Without Facial and GAN
//! Priors", CVPR 2022) as burn modules: the controllable `GCFSR` and `GCFSR_blind`, loaded from GCFSR's own
//! `state_dict` names, differentiable end to end.
//!
//! The network is a StyleGAN2-style encoder–decoder without a pretrained prior: an encoder down to 16² whose last
//! features also produce the style codes, and a decoder back to the input size whose second convolution at each
//! resolution is scaled and shifted by a condition computed in the encoder. The files follow the data flow:
//! [`config`] reads the architecture off the shapes, [`conv`] and [`modulated`] hold the blocks, [`model`] the
//! network, `encoder` / `decoder` / [`forward`] the forward pass, [`noise`] the StyleConv noise, [`io`] the
//! weight files, [`init`] random initialisation, [`params`] parameters by name, and [`imresize`](mod@imresize) / [`preprocess`]
//! the image preparation of GCFSR's inference scripts, [`restore`] a refiner applied to a generator's raw view; [`train`] trains a small one as the built-in refiner. The upstream code is `hejingwenhejingwen/GCFSR`
//! (`basicsr/archs/gcfsr_arch.py`), reimplemented here from its description in `tests/fixtures/gcfsr/README.md`.

pub mod config;
pub mod conv;
mod decoder;
mod encoder;
pub mod error;
pub mod forward;
pub mod imresize;
pub mod init;
pub mod io;
pub mod model;
pub mod modulated;
pub mod noise;
pub mod params;
pub mod preprocess;
pub mod restore;
pub mod train;

pub use config::{GcfsrConfig, GcfsrKind};
pub use error::GcfsrError;
pub use forward::{GcfsrOutput, Intermediates};
pub use imresize::{imresize, HwcImage};
pub use model::Gcfsr;
pub use noise::{draw_noise, GcfsrNoise};
