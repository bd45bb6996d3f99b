//! The Fréchet distance between two feature sets (FID when the features are pool3):
//! ‖μa − μb‖² + tr Σa + tr Σb − 2 tr (Σa Σb)^½, in f64, with sample covariances (divisor N − 1) as
//! `pytorch_fid.fid_score.calculate_activation_statistics` computes them.
//!
//! The trace of the square root is computed exactly, without a matrix square root of the non-symmetric ΣaΣb
//! (scipy's `sqrtm`, which leaves a small artefact when Σ is singular). With centred data A (na × d) and B (nb × d),
//! Σa = AᵀA/(na − 1) and Σb = BᵀB/(nb − 1), so the non-zero eigenvalues of ΣaΣb are the squared singular values
//! of A·Bᵀ/√((na − 1)(nb − 1)), and tr (ΣaΣb)^½ is the nuclear norm of that na × nb matrix
//! ([`TraceSqrtMethod::SampleSvd`]): exact and cheap when N ≪ d, the usual case here. With many samples the d × d
//! route is cheaper ([`TraceSqrtMethod::FeatureEigen`]): Σa = VΛVᵀ, L = VΛ^½, and the eigenvalues of the
//! symmetric LᵀΣbL (those of Σa^½ Σb Σa^½) give Σ √max(λ, 0). [`TraceSqrtMethod::Auto`] picks by operation count.
//! Linear algebra is nalgebra's (SVD and symmetric eigendecomposition) with products from [`super::linalg`].
//!
//! With N < d both covariances are singular: the value is still well defined, but biased upward and N-dependent,
//! so always report N (and prefer KID for small sets).

use nalgebra::{DMatrix, SymmetricEigen};

use super::error::FidError;
use super::features::{check_pair, FeatureSet};
use super::linalg::{a_bt, ab, at_b};

/// How tr (ΣaΣb)^½ is computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TraceSqrtMethod {
    /// The cheaper of the two exact routes for the sizes at hand.
    Auto,
    /// Nuclear norm of the na × nb cross product of the centred data (singular values).
    SampleSvd,
    /// Eigenvalues of Σa^½ Σb Σa^½ through two d × d symmetric eigendecompositions.
    FeatureEigen,
}

/// A Fréchet distance with its parts and sample counts.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Fid {
    /// ‖μa − μb‖² + tr Σa + tr Σb − 2 tr (ΣaΣb)^½.
    pub value: f64,
    /// ‖μa − μb‖².
    pub mu_diff_sq: f64,
    /// tr Σa.
    pub trace_sigma_a: f64,
    /// tr Σb.
    pub trace_sigma_b: f64,
    /// tr (ΣaΣb)^½.
    pub trace_sqrt: f64,
    /// Samples in A.
    pub n_a: usize,
    /// Samples in B.
    pub n_b: usize,
    /// Feature dimension.
    pub dim: usize,
    /// The route taken for the trace term (never `Auto`).
    pub method: TraceSqrtMethod,
}

impl std::fmt::Display for Fid {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{:.6} (N={} vs N={}, d={}; ‖Δμ‖² {:.6}, tr Σa {:.6}, tr Σb {:.6}, tr √(ΣaΣb) {:.6})",
            self.value,
            self.n_a,
            self.n_b,
            self.dim,
            self.mu_diff_sq,
            self.trace_sigma_a,
            self.trace_sigma_b,
            self.trace_sqrt
        )
    }
}

/// The Fréchet distance of two feature sets (at least 2 samples each), trace route chosen automatically.
pub fn frechet_distance(a: &FeatureSet, b: &FeatureSet) -> Result<Fid, FidError> {
    frechet_distance_with(a, b, TraceSqrtMethod::Auto)
}

/// [`frechet_distance`] with the trace route given.
pub fn frechet_distance_with(a: &FeatureSet, b: &FeatureSet, method: TraceSqrtMethod) -> Result<Fid, FidError> {
    check_pair(a, b, 2)?;
    let (na, nb, d) = (a.len(), b.len(), a.dim());
    let (mu_a, ca) = centred(a);
    let (mu_b, cb) = centred(b);
    let mu_diff_sq = mu_a.iter().zip(&mu_b).map(|(x, y)| (x - y) * (x - y)).sum::<f64>();
    let trace_sigma_a = ca.norm_squared() / (na - 1) as f64;
    let trace_sigma_b = cb.norm_squared() / (nb - 1) as f64;
    let method = match method {
        TraceSqrtMethod::Auto => cheaper_method(na, nb, d),
        m => m,
    };
    let trace_sqrt = match method {
        TraceSqrtMethod::FeatureEigen => trace_sqrt_feature_space(&ca, &cb),
        _ => trace_sqrt_sample_space(&ca, &cb),
    };
    let value = mu_diff_sq + trace_sigma_a + trace_sigma_b - 2.0 * trace_sqrt;
    Ok(Fid { value, mu_diff_sq, trace_sigma_a, trace_sigma_b, trace_sqrt, n_a: na, n_b: nb, dim: d, method })
}

/// The route with the smaller operation count: na·nb·d for the cross product plus ~4·min²·max for its SVD,
/// against (na + nb)·d² for the covariances plus ~12·d³ for the eigendecompositions and products. The sample
/// route is also avoided when its matrix would exceed 2²⁷ entries (1 GiB).
pub fn cheaper_method(na: usize, nb: usize, d: usize) -> TraceSqrtMethod {
    let (na_f, nb_f, d_f) = (na as f64, nb as f64, d as f64);
    let (lo, hi) = (na_f.min(nb_f), na_f.max(nb_f));
    let sample = na_f * nb_f * d_f + 4.0 * lo * lo * hi;
    let feature = (na_f + nb_f) * d_f * d_f + 12.0 * d_f.powi(3);
    if sample <= feature && na_f * nb_f <= (1u64 << 27) as f64 {
        TraceSqrtMethod::SampleSvd
    } else {
        TraceSqrtMethod::FeatureEigen
    }
}

/// The mean (f64) and the centred data matrix n × d of a set.
fn centred(s: &FeatureSet) -> (Vec<f64>, DMatrix<f64>) {
    let (n, d) = (s.len(), s.dim());
    let mut mu = vec![0.0f64; d];
    for i in 0..n {
        for (m, &v) in mu.iter_mut().zip(s.row(i)) {
            *m += v as f64;
        }
    }
    mu.iter_mut().for_each(|m| *m /= n as f64);
    let data = s.as_slice();
    let c = DMatrix::from_fn(n, d, |i, j| data[i * d + j] as f64 - mu[j]);
    (mu, c)
}

/// Σ singular values of A·Bᵀ/√((na − 1)(nb − 1)).
fn trace_sqrt_sample_space(ca: &DMatrix<f64>, cb: &DMatrix<f64>) -> f64 {
    let scale = 1.0 / (((ca.nrows() - 1) * (cb.nrows() - 1)) as f64).sqrt();
    let m = a_bt(ca, cb) * scale;
    m.singular_values().iter().sum()
}

/// Σ √max(λ, 0) over the eigenvalues of LᵀΣbL, with Σa = LLᵀ from its eigendecomposition.
fn trace_sqrt_feature_space(ca: &DMatrix<f64>, cb: &DMatrix<f64>) -> f64 {
    let sigma_a = at_b(ca, ca) / (ca.nrows() - 1) as f64;
    let sigma_b = at_b(cb, cb) / (cb.nrows() - 1) as f64;
    let eig = SymmetricEigen::new(sigma_a);
    let mut l = eig.eigenvectors;
    for (j, &lambda) in eig.eigenvalues.iter().enumerate() {
        l.column_mut(j).scale_mut(lambda.max(0.0).sqrt());
    }
    let s = at_b(&l, &ab(&sigma_b, &l));
    let s = (&s + s.transpose()) * 0.5;
    s.symmetric_eigenvalues().iter().map(|&lambda| lambda.max(0.0).sqrt()).sum()
}
