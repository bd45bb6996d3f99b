//! PanoHead's dual discriminator (`MaskDualDiscriminatorV2`) as burn modules that load PanoHead's own weights by
//! their `state_dict` names.
//!
//! The image, the up-sampled raw image and the mask form one 7-channel input ([`input`]) that goes through
//! StyleGAN2's residual blocks ([`block`], built from the equalised-lr convolutions of [`conv`] with the FIR
//! down-sampling of [`resample`] and the activations of [`activation`]) and the epilogue ([`epilogue`]: minibatch
//! stddev ([`mbstd`]), convolution, FC layers ([`dense`])), projected onto the camera conditioning ([`conditioning`]).
//! [`model::DualDiscriminator`] ties them together; [`arch`] and [`keys`] describe and strictly check the weights,
//! [`random`] initialises them as StyleGAN2 does, [`names`] and [`export`] map them back to PanoHead's names and to
//! safetensors. Beside the forward pass every layer has a hand-written, differentiable input gradient, which is how
//! the R1 penalty's double backward is done on burn's first-order autodiff (see [`model`]).

pub mod activation;
pub mod arch;
pub mod block;
pub mod conditioning;
pub mod conv;
pub mod dense;
pub mod epilogue;
pub mod export;
pub mod input;
pub mod keys;
pub mod mbstd;
pub mod model;
pub mod names;
pub mod random;
pub mod resample;

pub use arch::DiscArchitecture;
pub use input::DiscInput;
pub use model::{DiscTrace, DualDiscriminator};
pub use names::NamedTensor;
