//! What can be wrong with the arguments of a GCFSR forward pass: the image size, `in_size` and the noise list.
//! These are checked before any computation so that a mismatch is an error naming the argument, not a panic deep
//! inside a convolution. Problems with weight files are [`crate::error::InputError`]s instead.

/// A forward-pass argument that does not fit the network.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum GcfsrError {
    /// The image is not [batch, 3, S, S].
    #[error("input image has shape {got:?}; this GCFSR takes [batch, 3, {size}, {size}]")]
    InputShape {
        /// The shape given.
        got: [usize; 4],
        /// The network's out_size S.
        size: usize,
    },
    /// The controllable network was called without its condition.
    #[error("the controllable GCFSR needs in_size, [batch, 1] values of scale / 64")]
    MissingInSize,
    /// The blind network was given a condition it does not take.
    #[error("GCFSR_blind fixes in_size to 1 and takes none")]
    UnexpectedInSize,
    /// `in_size` is not [batch, 1] (or [1, 1], shared by the batch).
    #[error("in_size has shape {got:?}; expected [{batch}, 1] or [1, 1]")]
    InSizeShape {
        /// The shape given.
        got: [usize; 2],
        /// The batch size of the image.
        batch: usize,
    },
    /// The explicit noise list has the wrong length.
    #[error("{got} noise images given; this GCFSR has {want} StyleConv layers")]
    NoiseCount {
        /// Number given.
        got: usize,
        /// Number of StyleConv layers.
        want: usize,
    },
    /// One explicit noise image has the wrong shape.
    #[error("noise {index} has shape {got:?}; expected [{batch}, 1, {size}, {size}] (or batch 1)")]
    NoiseShape {
        /// Which StyleConv layer.
        index: usize,
        /// The shape given.
        got: [usize; 4],
        /// The batch size of the image.
        batch: usize,
        /// The layer's resolution.
        size: usize,
    },
}
