//! FID and KID as pytorch-fid, torch-fidelity and clean-fid compute them: the 2048-d pool3 features of the FID
//! Inception-v3 ([`inception`]), the Fréchet distance of their Gaussian statistics ([`stats`]) and the kernel
//! distance over random subsets ([`kid()`]).
//!
//! The pipeline: images in [0, 1] → [`preprocess()`] (pytorch-fid's bilinear resize to 299², `align_corners=False`,
//! no antialiasing, then 2x − 1) → [`InceptionV3::pool3`] or [`InceptionV3::features_rgb`] → a [`FeatureSet`] per
//! image set → [`frechet_distance`] and [`kid()`]. Everything after the network is f64. The weights are the user's
//! (pytorch-fid's `pt_inception-2015-12-05-6726825d.pth`, converted by `scripts/convert_inception.py`); no
//! registry ships them, and every result should record [`InceptionV3::weights_sha256`], the preprocessing and N.
//! With N < 2048 per side the covariances are singular and FID is biased and N-dependent: report N, and treat KID
//! (unbiased) as the primary number for small sets. See docs/evaluation.md §4.

pub mod error;
pub mod features;
pub mod inception;
pub mod kid;
pub mod linalg;
pub mod numpy_rng;
pub mod preprocess;
pub mod stats;

pub use error::FidError;
pub use features::FeatureSet;
pub use inception::{InceptionV3, InceptionWeights, Stages, FEATURE_DIM};
pub use kid::{kid, kid_full_unbiased, subset_mmd2, Kid, KidOptions, KidStyle};
pub use preprocess::{preprocess, INPUT_SIZE};
pub use stats::{frechet_distance, frechet_distance_with, Fid, TraceSqrtMethod};
