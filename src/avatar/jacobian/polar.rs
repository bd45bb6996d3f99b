//! Polar decomposition J = R·U of batched 3×3 Jacobians, differentiable, for Jacobian blend skinning
//! (docs/avatar.md §10 item 3; SurFhead uses `roma.special_procrustes`, the closest proper rotation).
//!
//! First a Gram–Schmidt step J = Q_r·T (Q_r a rotation, T upper triangular, orthogonalised twice). The polar
//! factor of J is Q_r times that of T, and T's determinant t₀₀t₁₁t₂₂ and its cofactors carry (almost) no cancellation, so even
//! a badly conditioned J keeps the right sign of det J, which the plain cofactor determinant loses in f32 once
//! |det J| drops to ~1e-7·‖J‖³. The orthogonal factor of T comes from Higham's scaled Newton iteration
//! X ← ½(γX + (γX)⁻ᵀ), X₀ = T, with the Frobenius scaling γ = (‖X⁻¹‖_F/‖X‖_F)^{1/2}, for a fixed [`NEWTON_STEPS`]
//! steps (the tests measure the error against nalgebra's SVD: the f32 floor after 5 steps up to condition number
//! 1e5). γ only speeds the iteration up and does not change its limit, so it is detached from the autodiff graph;
//! the gradient flows through the QR and the steps. The result Q keeps the sign of det J. For det J > 0 — every
//! deformation-transfer Jacobian of a non-degenerate posed triangle, see [`super::transfer`] — R = Q and U = RᵀJ is
//! the symmetric positive definite stretch (symmetric to rounding; U is not re-symmetrised, so J = R·U holds).
//!
//! For det J < 0, Q is a reflection; the closest proper rotation is R = Q·(I − 2vvᵀ), v the unit eigenvector of the
//! smallest eigenvalue of H = QᵀJ (the right singular vector of the smallest singular value), exactly
//! special_procrustes. v is found without an eigensolver: adj H = det H·H⁻¹ has v as its dominant eigenvector
//! (eigenvalue ratio σ₃/σ₂), and [`SQUARINGS`] normalised squarings of adj H converge to the projector vvᵀ; v is
//! its largest column, normalised. Then U = RᵀJ is symmetric with the smallest eigenvalue negated (−σ₃). When
//! σ₂ = σ₃ the closest rotation is not unique and R is one of them.
//!
//! A singular J (|det J| ≤ [`SINGULAR_RATIO`]·‖J‖_F³, including J = 0 from a fully degenerate triangle) has no
//! unique polar factor and no inverse for the iteration: there R = I and U = J, so J = R·U still holds, exactly.

use burn::prelude::*;

use super::matrix3::{adjugate3, column, det3, diagonal, dot, frobenius_sq, from_columns, identity_like};
use crate::avatar::binding::{cross, normalize};

/// Newton steps; measured: 5 reach the f32 floor up to condition number 1e5 (see the tests), 7 leave margin.
pub const NEWTON_STEPS: usize = 5;

/// Normalised squarings of adj H for the det J < 0 case (σ₃/σ₂ raised to the power 2^SQUARINGS).
pub const SQUARINGS: usize = 10;

/// |det J| at or below this times ‖J‖_F³ counts as singular.
pub const SINGULAR_RATIO: f32 = 1e-12;

/// J = R·U \[N,3,3\] each: R a proper rotation (det +1), U = RᵀJ. For det J > 0 R is the orthogonal polar factor
/// and U symmetric positive definite; for det J < 0 R is the closest rotation (special Procrustes) and U symmetric
/// with one negative eigenvalue; for a singular J, R = I and U = J. Differentiable (see the module notes).
pub fn polar_decompose(j: Tensor<3>) -> (Tensor<3>, Tensor<3>) {
    polar_decompose_in(j, NEWTON_STEPS)
}

/// [`polar_decompose`] with `steps` Newton steps.
pub(crate) fn polar_decompose_in(j: Tensor<3>, steps: usize) -> (Tensor<3>, Tensor<3>) {
    let n = j.dims()[0];
    let qr = gram_schmidt(j.clone());
    let singular = singular_rows(&j, &qr.t).expand([n, 3, 3]);
    let eye = identity_like(&j);
    let (basis, t) = (qr.q.mask_where(singular.clone(), eye.clone()), qr.t.mask_where(singular.clone(), eye.clone()));
    let q = basis.matmul(newton_iterations(t, steps));
    let r = proper_rotation(q, j.clone().mask_where(singular, eye));
    let u = r.clone().transpose().matmul(j);
    (r, u)
}

/// J = Q_r·T with Q_r a rotation and T upper triangular.
struct Qr {
    q: Tensor<3>,
    t: Tensor<3>,
}

/// Gram–Schmidt of the columns (each projection done twice, for orthogonality in f32); q₂ = q₀ × q₁ so that
/// det Q_r = +1 and the sign of det J sits in t₂₂. T = Q_rᵀJ with its (rounding-level) lower part set to zero.
fn gram_schmidt(j: Tensor<3>) -> Qr {
    let (c0, c1) = (column(&j, 0), column(&j, 1));
    let q0 = normalize(c0);
    let reject = |v: Tensor<2>| v.clone() - q0.clone() * dot(q0.clone(), v);
    let q1 = normalize(reject(reject(c1)));
    let q2 = normalize(cross(q0.clone(), q1.clone()));
    let q = from_columns([q0, q1, q2]);
    let upper = Tensor::<2>::from_data([[1.0, 1.0, 1.0], [0.0, 1.0, 1.0], [0.0, 0.0, 1.0]], &j.device());
    let t = q.clone().transpose().matmul(j) * upper.unsqueeze::<3>();
    Qr { q, t }
}

/// Rows with |det J| = |t₀₀t₁₁t₂₂| ≤ [`SINGULAR_RATIO`]·‖J‖_F³, \[N,1,1\].
fn singular_rows(j: &Tensor<3>, t: &Tensor<3>) -> Tensor<3, Bool> {
    let n = j.dims()[0];
    let d = diagonal(t.clone());
    let entry = |i: usize| d.clone().slice(s![.., i..i + 1]);
    let det = (entry(0) * entry(1) * entry(2)).reshape([n, 1, 1]).abs();
    let norm_sq = frobenius_sq(j.clone());
    let bound = (norm_sq.clone() * norm_sq.sqrt()).mul_scalar(SINGULAR_RATIO);
    det.lower_equal(bound)
}

/// The orthogonal polar factor of non-singular matrices: `steps` scaled Newton steps from X₀ = j.
fn newton_iterations(j: Tensor<3>, steps: usize) -> Tensor<3> {
    (0..steps).fold(j, |x, _| newton_step(x))
}

/// One step X ← ½(γX + X⁻ᵀ/γ), γ = (‖X⁻¹‖_F/‖X‖_F)^{1/2} (detached).
fn newton_step(x: Tensor<3>) -> Tensor<3> {
    let n = x.dims()[0];
    let det = det3(x.clone()).reshape([n, 1, 1]);
    let inv_t = adjugate3(x.clone()).transpose() / det;
    let ratio = frobenius_sq(inv_t.clone()) / frobenius_sq(x.clone());
    let gamma = ratio.sqrt().sqrt().detach();
    (x * gamma.clone() + inv_t / gamma).mul_scalar(0.5)
}

/// Q where det Q > 0, else the closest rotation Q·(I − 2vvᵀ) to `j` (see the module notes).
fn proper_rotation(q: Tensor<3>, j: Tensor<3>) -> Tensor<3> {
    let n = q.dims()[0];
    let reflection = det3(q.clone()).reshape([n, 1, 1]).lower_elem(0.0).expand([n, 3, 3]);
    let qt_j = q.clone().transpose().matmul(j);
    let h = (qt_j.clone() + qt_j.transpose()).mul_scalar(0.5);
    let v = smallest_eigenvector(h).reshape([n, 3, 1]);
    let householder = identity_like(&q) - v.clone().matmul(v.transpose()).mul_scalar(2.0);
    let flipped = q.clone().matmul(householder);
    q.mask_where(reflection, flipped)
}

/// Unit eigenvector \[N,3\] of the smallest eigenvalue of symmetric positive definite matrices `h` \[N,3,3\]: the
/// largest column of the limit of normalised squarings of adj h (sign arbitrary).
fn smallest_eigenvector(h: Tensor<3>) -> Tensor<2> {
    let n = h.dims()[0];
    let start = normalised(adjugate3(h));
    let projector = (0..SQUARINGS).fold(start, |p, _| normalised(p.clone().matmul(p)));
    let best = diagonal(projector.clone()).argmax(1).reshape([n, 1, 1]).repeat_dim(1, 3);
    normalize(projector.gather(2, best).reshape([n, 3]))
}

/// Each matrix divided by its Frobenius norm (floored so a zero matrix stays finite).
fn normalised(m: Tensor<3>) -> Tensor<3> {
    let norm = frobenius_sq(m.clone()).clamp_min(1e-30).sqrt();
    m / norm
}
