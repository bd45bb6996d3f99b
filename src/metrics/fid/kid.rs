//! Kernel Inception Distance (Bińkowski et al. 2018): the unbiased MMD² between two feature sets under the
//! cubic polynomial kernel k(x, y) = (xᵀy/d + 1)³, averaged over random equal-size subsets, in f64.
//!
//! One subset pair X, Y of m rows each scores (Σ_{i≠j} k(xᵢ,xⱼ) + Σ_{i≠j} k(yᵢ,yⱼ))/(m(m − 1)) − 2 Σ k(xᵢ,yⱼ)/m²,
//! the formula of torch-fidelity's `kernel_mmd` and clean-fid's `kernel_distance`. The two differ only in how
//! subsets are drawn, and both draw with NumPy's Mersenne Twister, reproduced in [`super::numpy_rng`], so the
//! same seed gives the same subsets and the same mean as theirs:
//! * [`KidStyle::TorchFidelity`] (the default: 100 subsets of 1000, seed 2020): `RandomState(seed)`, A's subset
//!   then B's, and a refusal when a set has fewer rows than the subset size;
//! * [`KidStyle::CleanFid`]: m = min(n_a, n_b, subset size), B's subset drawn before A's.
//!
//! [`kid_full_unbiased`] is the same estimator on the whole sets (sizes may differ), with no randomness. Kernel
//! values come from Gram matrices ([`super::linalg`]); when the three full Gram matrices are
//! small they are computed once and the subsets are summed from them.

use nalgebra::DMatrix;

use super::error::FidError;
use super::features::{check_pair, FeatureSet};
use super::linalg::a_bt;
use super::numpy_rng::NumpyRandomState;

/// Full Gram matrices are precomputed when they hold at most this many entries together (128 MiB of f64).
const PRECOMPUTE_LIMIT: usize = 1 << 24;
/// Rows per block when kernel sums are accumulated without storing the Gram matrix.
const BLOCK: usize = 256;

/// Whose subset convention to follow.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum KidStyle {
    /// torch-fidelity 0.4: fixed subset size (refused when larger than a set), A drawn before B.
    TorchFidelity,
    /// clean-fid 0.1: m = min(n_a, n_b, subset size), B drawn before A.
    CleanFid,
}

/// How KID subsets are drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct KidOptions {
    /// Number of subset pairs.
    pub subsets: usize,
    /// Subset size (torch-fidelity), or its upper bound (clean-fid).
    pub subset_size: usize,
    /// Seed of NumPy's `RandomState`.
    pub seed: u32,
    /// Subset-size rule and draw order.
    pub style: KidStyle,
}

impl KidOptions {
    /// torch-fidelity's defaults: 100 subsets of 1000, seed 2020.
    pub fn torch_fidelity() -> Self {
        Self { subsets: 100, subset_size: 1000, seed: 2020, style: KidStyle::TorchFidelity }
    }

    /// clean-fid's defaults (100 subsets, m = min(n_a, n_b, 1000)), seeded with 2020.
    pub fn clean_fid() -> Self {
        Self { subsets: 100, subset_size: 1000, seed: 2020, style: KidStyle::CleanFid }
    }
}

impl Default for KidOptions {
    fn default() -> Self {
        Self::torch_fidelity()
    }
}

/// A KID estimate: mean and spread over the subsets, with everything needed to reproduce it.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Kid {
    /// Mean of the subset MMD² values.
    pub mean: f64,
    /// Their standard deviation (population, ddof 0, as torch-fidelity reports it).
    pub std: f64,
    /// Number of subsets.
    pub subsets: usize,
    /// The subset size used.
    pub subset_size: usize,
    /// The seed.
    pub seed: u32,
    /// The convention followed.
    pub style: KidStyle,
    /// Samples in A.
    pub n_a: usize,
    /// Samples in B.
    pub n_b: usize,
    /// Every subset's MMD².
    pub subset_values: Vec<f64>,
}

/// KID over random subsets as `options` says.
pub fn kid(a: &FeatureSet, b: &FeatureSet, options: &KidOptions) -> Result<Kid, FidError> {
    check_pair(a, b, 2)?;
    let (na, nb) = (a.len(), b.len());
    if options.subsets == 0 {
        return Err(FidError::KidOptions("the number of subsets must be at least 1".into()));
    }
    if options.subset_size < 2 {
        return Err(FidError::KidOptions(format!("subset size {} is below 2", options.subset_size)));
    }
    let m = match options.style {
        KidStyle::TorchFidelity if na < options.subset_size || nb < options.subset_size => {
            return Err(FidError::SubsetTooLarge { subset_size: options.subset_size, n_a: na, n_b: nb })
        }
        KidStyle::TorchFidelity => options.subset_size,
        KidStyle::CleanFid => na.min(nb).min(options.subset_size),
    };
    let kernel = Kernel::new(a, b, na * na + nb * nb + na * nb <= PRECOMPUTE_LIMIT);
    let mut rng = NumpyRandomState::new(options.seed);
    let subset_values: Vec<f64> = (0..options.subsets)
        .map(|_| {
            let (ia, ib) = match options.style {
                KidStyle::TorchFidelity => {
                    let ia = rng.choice_without_replacement(na, m);
                    (ia, rng.choice_without_replacement(nb, m))
                }
                KidStyle::CleanFid => {
                    let ib = rng.choice_without_replacement(nb, m);
                    (rng.choice_without_replacement(na, m), ib)
                }
            };
            kernel.subset_mmd2(&ia, &ib)
        })
        .collect();
    let (mean, std) = mean_and_std(&subset_values);
    Ok(Kid {
        mean,
        std,
        subsets: options.subsets,
        subset_size: m,
        seed: options.seed,
        style: options.style,
        n_a: na,
        n_b: nb,
        subset_values,
    })
}

/// The unbiased MMD² of one pair of equal-size subsets, given by row indices (each at least 2 rows, no repeats
/// assumed).
pub fn subset_mmd2(a: &FeatureSet, b: &FeatureSet, idx_a: &[usize], idx_b: &[usize]) -> Result<f64, FidError> {
    check_pair(a, b, 2)?;
    if idx_a.len() != idx_b.len() || idx_a.len() < 2 {
        return Err(FidError::KidOptions(format!(
            "subsets of {} and {} rows; equal sizes ≥ 2 needed",
            idx_a.len(),
            idx_b.len()
        )));
    }
    if let Some(&i) = idx_a.iter().find(|&&i| i >= a.len()).or_else(|| idx_b.iter().find(|&&i| i >= b.len())) {
        return Err(FidError::KidOptions(format!("row index {i} is out of range")));
    }
    Ok(Kernel::new(a, b, false).subset_mmd2(idx_a, idx_b))
}

/// The unbiased MMD² of the whole sets, no subsets: Σ_{i≠j}k(aᵢ,aⱼ)/(m(m−1)) + Σ_{i≠j}k(bᵢ,bⱼ)/(n(n−1))
/// − 2 Σ k(aᵢ,bⱼ)/(mn).
pub fn kid_full_unbiased(a: &FeatureSet, b: &FeatureSet) -> Result<f64, FidError> {
    check_pair(a, b, 2)?;
    let (na, nb) = (a.len() as f64, b.len() as f64);
    let k = Kernel::new(a, b, false);
    let aa = kernel_sum(&k.a, &k.a, true, k.d);
    let bb = kernel_sum(&k.b, &k.b, true, k.d);
    let ab = kernel_sum(&k.a, &k.b, false, k.d);
    Ok(aa / (na * (na - 1.0)) + bb / (nb * (nb - 1.0)) - 2.0 * ab / (na * nb))
}

/// The kernel (xᵀy/d + 1)³.
fn poly(dot: f64, d: f64) -> f64 {
    let t = dot / d + 1.0;
    t * t * t
}

/// Both sets as f64 matrices (rows = samples), with the full kernel matrices when precomputed.
struct Kernel {
    a: DMatrix<f64>,
    b: DMatrix<f64>,
    d: f64,
    full: Option<[DMatrix<f64>; 3]>,
}

impl Kernel {
    fn new(a: &FeatureSet, b: &FeatureSet, precompute: bool) -> Self {
        let to_matrix = |s: &FeatureSet| DMatrix::from_fn(s.len(), s.dim(), |i, j| s.row(i)[j] as f64);
        let (am, bm, d) = (to_matrix(a), to_matrix(b), a.dim() as f64);
        let full = precompute.then(|| {
            let k = |x: &DMatrix<f64>, y: &DMatrix<f64>| a_bt(x, y).map(|g| poly(g, d));
            [k(&am, &am), k(&bm, &bm), k(&am, &bm)]
        });
        Self { a: am, b: bm, d, full }
    }

    /// MMD² of the subsets (rows `ia` of A, `ib` of B, equal sizes).
    fn subset_mmd2(&self, ia: &[usize], ib: &[usize]) -> f64 {
        let m = ia.len() as f64;
        let (xx, yy, xy) = match &self.full {
            Some([kaa, kbb, kab]) => {
                let off = |k: &DMatrix<f64>, idx: &[usize]| {
                    idx.iter().map(|&i| idx.iter().filter(|&&j| j != i).map(|&j| k[(i, j)]).sum::<f64>()).sum::<f64>()
                };
                let cross = ia.iter().map(|&i| ib.iter().map(|&j| kab[(i, j)]).sum::<f64>()).sum::<f64>();
                (off(kaa, ia), off(kbb, ib), cross)
            }
            None => {
                let (x, y) = (self.a.select_rows(ia), self.b.select_rows(ib));
                (kernel_sum(&x, &x, true, self.d), kernel_sum(&y, &y, true, self.d), kernel_sum(&x, &y, false, self.d))
            }
        };
        (xx + yy) / (m * (m - 1.0)) - 2.0 * xy / (m * m)
    }
}

/// Σ k(xᵢ, yⱼ) over all pairs, leaving out i = j when `skip_diagonal` (x and y the same set), accumulated in row
/// blocks so the Gram matrix is never stored whole.
fn kernel_sum(x: &DMatrix<f64>, y: &DMatrix<f64>, skip_diagonal: bool, d: f64) -> f64 {
    let mut total = 0.0;
    for r0 in (0..x.nrows()).step_by(BLOCK) {
        let len = BLOCK.min(x.nrows() - r0);
        let g = a_bt(&x.rows(r0, len).into_owned(), y);
        total += g.iter().map(|&v| poly(v, d)).sum::<f64>();
        if skip_diagonal {
            total -= (0..len).map(|i| poly(g[(i, r0 + i)], d)).sum::<f64>();
        }
    }
    total
}

/// Mean and population standard deviation.
fn mean_and_std(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / n;
    (mean, var.sqrt())
}
