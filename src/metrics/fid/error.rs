//! What can go wrong in the FID/KID pipeline: a weights file that is not the FID Inception, an image or feature set
//! of the wrong shape, and statistics that cannot be computed (too few samples, KID subsets larger than the sets).
//!
//! Every message is one line naming the file, tensor, image or argument at fault. At the command line a weights
//! problem is the user's input, so [`FidError::into_anyhow`] turns it into an [`InputError`] (exit code 2).

use std::path::PathBuf;

use crate::error::InputError;

/// A failure of the Inception network, its weights, or the FID/KID statistics.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FidError {
    /// The weights file cannot be read or is not the FID Inception-v3 (`msg` names the tensor at fault).
    #[error("{}: {msg}", .path.display())]
    Weights {
        /// The weights file.
        path: PathBuf,
        /// What is wrong, naming the tensor when one is at fault.
        msg: String,
    },
    /// An input image does not have the stated size or has no pixels.
    #[error("image {index}: {msg}")]
    Image {
        /// Position of the image in the list given.
        index: usize,
        /// What is wrong.
        msg: String,
    },
    /// A feature set is malformed (ragged rows, no rows, a non-finite value).
    #[error("feature set {which}: {msg}")]
    Features {
        /// Which set (`A`, `B`, or a description).
        which: String,
        /// What is wrong.
        msg: String,
    },
    /// The two feature sets have different dimensions.
    #[error("the feature sets have different dimensions: {a} (A) and {b} (B)")]
    DimensionMismatch {
        /// Dimension of set A.
        a: usize,
        /// Dimension of set B.
        b: usize,
    },
    /// A feature set has fewer samples than the statistic needs.
    #[error("feature set {which} has {n} samples; {needed} are needed")]
    TooFewSamples {
        /// Which set.
        which: String,
        /// How many it has.
        n: usize,
        /// How many are needed.
        needed: usize,
    },
    /// A fixed KID subset size larger than a feature set (torch-fidelity refuses this too).
    #[error(
        "KID subset size {subset_size} is larger than a feature set (A has {n_a}, B has {n_b}); use a smaller \
         subset size or the clean-fid rule m = min(n_a, n_b, {subset_size})"
    )]
    SubsetTooLarge {
        /// The requested subset size.
        subset_size: usize,
        /// Samples in A.
        n_a: usize,
        /// Samples in B.
        n_b: usize,
    },
    /// KID options that cannot work (no subsets, subset size below 2).
    #[error("KID options: {0}")]
    KidOptions(String),
}

impl FidError {
    /// A weights-file error about `path`.
    pub fn weights(path: impl Into<PathBuf>, msg: impl Into<String>) -> Self {
        Self::Weights { path: path.into(), msg: msg.into() }
    }

    /// A feature-set error about set `which`.
    pub fn features(which: &str, msg: impl Into<String>) -> Self {
        Self::Features { which: which.to_string(), msg: msg.into() }
    }

    /// The error for the command line: a weights problem becomes an [`InputError`] naming the file (exit code 2),
    /// everything else stays a [`FidError`].
    pub fn into_anyhow(self) -> anyhow::Error {
        match self {
            Self::Weights { path, msg } => InputError::new(path, msg).into(),
            other => anyhow::Error::new(other),
        }
    }
}
