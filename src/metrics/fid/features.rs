//! [`FeatureSet`]: the rows of features (2048-d pool3 activations for FID/KID) of one image set, as f32.
//!
//! The network hands its features back in f32, as pytorch-fid does; the statistics (`stats`,
//! `kid`) convert them to f64. A set is built from a flat row-major buffer, from rows, or from a burn
//! tensor, and can be extended batch by batch, so images can be scored in chunks without keeping them around.

use burn::prelude::*;

use super::error::FidError;

/// `n` feature vectors of dimension `dim`, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct FeatureSet {
    dim: usize,
    data: Vec<f32>,
}

impl FeatureSet {
    /// An empty set of `dim`-dimensional features.
    pub fn empty(dim: usize) -> Self {
        Self { dim, data: Vec::new() }
    }

    /// The set whose rows are consecutive `dim`-long runs of `data`.
    pub fn new(data: Vec<f32>, dim: usize) -> Result<Self, FidError> {
        if dim == 0 || !data.len().is_multiple_of(dim) {
            return Err(FidError::features("input", format!("{} values do not make rows of {dim}", data.len())));
        }
        Ok(Self { dim, data })
    }

    /// The set of the given rows, which must all have the same length (at least one row).
    pub fn from_rows(rows: &[Vec<f32>]) -> Result<Self, FidError> {
        let dim = rows.first().map(Vec::len).ok_or_else(|| FidError::features("input", "no rows"))?;
        if let Some((i, r)) = rows.iter().enumerate().find(|(_, r)| r.len() != dim) {
            return Err(FidError::features("input", format!("row {i} has {} values, row 0 has {dim}", r.len())));
        }
        Self::new(rows.concat(), dim)
    }

    /// The rows of a [n, dim] tensor (read back to the host).
    pub fn from_tensor(t: Tensor<2>) -> Self {
        let [_, dim] = t.dims();
        let data = t.try_into_vec_as::<f32>().expect("features read back from the device");
        Self { dim, data }
    }

    /// Appends the rows of `other`, which must have the same dimension.
    pub fn extend(&mut self, other: &FeatureSet) -> Result<(), FidError> {
        if other.dim != self.dim {
            return Err(FidError::DimensionMismatch { a: self.dim, b: other.dim });
        }
        self.data.extend_from_slice(&other.data);
        Ok(())
    }

    /// Number of rows (samples).
    pub fn len(&self) -> usize {
        self.data.len() / self.dim.max(1)
    }

    /// Whether there is no row.
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }

    /// Dimension of each row.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Row `i`.
    pub fn row(&self, i: usize) -> &[f32] {
        &self.data[i * self.dim..(i + 1) * self.dim]
    }

    /// All rows, flat and row-major.
    pub fn as_slice(&self) -> &[f32] {
        &self.data
    }

    /// The rows as separate vectors.
    pub fn to_rows(&self) -> Vec<Vec<f32>> {
        self.data.chunks_exact(self.dim.max(1)).map(<[f32]>::to_vec).collect()
    }

    /// The first non-finite value as (row, column), if any.
    pub fn first_non_finite(&self) -> Option<(usize, usize)> {
        self.data.iter().position(|v| !v.is_finite()).map(|i| (i / self.dim, i % self.dim))
    }
}

/// Checks a pair of sets for a statistic: equal dimensions, at least `min_n` rows each, finite values.
pub fn check_pair(a: &FeatureSet, b: &FeatureSet, min_n: usize) -> Result<(), FidError> {
    if a.dim() != b.dim() {
        return Err(FidError::DimensionMismatch { a: a.dim(), b: b.dim() });
    }
    for (which, s) in [("A", a), ("B", b)] {
        if s.len() < min_n {
            return Err(FidError::TooFewSamples { which: which.to_string(), n: s.len(), needed: min_n });
        }
        if let Some((r, c)) = s.first_non_finite() {
            return Err(FidError::features(which, format!("row {r}, column {c} is not finite")));
        }
    }
    Ok(())
}
