//! Tests of [`super::polar`] against nalgebra's SVD (f64): the polar factors over condition numbers 1 to 1e3, the
//! Newton convergence behind [`super::polar::NEWTON_STEPS`], reflections (special Procrustes), singular inputs, and
//! the autodiff gradient against central differences of the SVD reference.

use burn::prelude::*;
use nalgebra::Matrix3;
use rand::Rng;

use super::polar::{polar_decompose, polar_decompose_in, NEWTON_STEPS};
use super::test_support::{from_matrices, reference_polar, rng, to_matrices, with_singular_values};

/// `m` rounded to f32, so the reference sees exactly the tensor's input.
fn rounded(m: &Matrix3<f64>) -> Matrix3<f64> {
    m.map(|x| x as f32 as f64)
}

/// `count` matrices with condition number `kappa` (σ = s·(1, x, 1/κ), x between), random scale s in \[0.1, 10\].
fn conditioned(rng: &mut rand_chacha::ChaCha8Rng, kappa: f64, count: usize) -> Vec<Matrix3<f64>> {
    (0..count)
        .map(|_| {
            let scale = 10f64.powf(rng.random_range(-1.0..1.0));
            let mid = kappa.powf(-rng.random_range(0.0..1.0));
            rounded(&(with_singular_values(rng, [1.0, mid, 1.0 / kappa]) * scale))
        })
        .collect()
}

/// Largest |a − b| entry over two lists of matrices.
fn max_error(a: &[Matrix3<f64>], b: &[Matrix3<f64>]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs().max()).fold(0.0, f64::max)
}

/// Checks R ∈ SO(3) (to `tol`) and U symmetric (to `sym_tol` relative to its largest entry) for every pair.
fn assert_rotation_and_symmetric(r: &[Matrix3<f64>], u: &[Matrix3<f64>], tol: f64, sym_tol: f64) {
    for (k, (r, u)) in r.iter().zip(u).enumerate() {
        assert!((r.transpose() * r - Matrix3::identity()).abs().max() < tol, "{k}: RᵀR ≠ I: {r}");
        assert!((r.determinant() - 1.0).abs() < tol, "{k}: det R = {}", r.determinant());
        assert!((u - u.transpose()).abs().max() < sym_tol * u.abs().max(), "{k}: U not symmetric: {u}");
    }
}

#[test]
fn polar_factors_match_nalgebra_svd_up_to_condition_1e3() {
    let device = Device::flex();
    let mut rng = rng(11);
    for kappa in [1.0, 3.0, 10.0, 100.0, 1000.0] {
        let mats = conditioned(&mut rng, kappa, 200);
        let (r, u) = polar_decompose(from_matrices(&mats, &device));
        let (r, u) = (to_matrices(r), to_matrices(u));
        let (want_r, want_u): (Vec<_>, Vec<_>) = mats.iter().map(reference_polar).unzip();
        let err_r = max_error(&r, &want_r);
        let err_u = r.iter().zip(&u).zip(&want_u).map(|((_, u), w)| (u - w).abs().max() / w.abs().max());
        let err_u = err_u.fold(0.0, f64::max);
        eprintln!("kappa {kappa:>6}: max |R - R_svd| = {err_r:.2e}, max |U - U_svd|/|U| = {err_u:.2e}");
        // f32 rounding: the polar factor's sensitivity grows like 1/(σ₂ + σ₃) ≤ κ.
        let tol = 1e-6 + 1e-8 * kappa;
        assert!(err_r < tol, "kappa {kappa}: R error {err_r:.2e}");
        assert!(err_u < tol, "kappa {kappa}: U error {err_u:.2e}");
        assert_rotation_and_symmetric(&r, &u, 2e-6, tol);
    }
}

/// `count` matrices shaped like deformation-transfer Jacobians of condition number `kappa`: in-plane singular
/// values s·(1, 1/κ) and the normal's their geometric mean s/√κ (see [`super::transfer`]).
fn transfer_like(rng: &mut rand_chacha::ChaCha8Rng, kappa: f64, count: usize) -> Vec<Matrix3<f64>> {
    (0..count)
        .map(|_| {
            let scale = 10f64.powf(rng.random_range(-1.0..1.0));
            rounded(&(with_singular_values(rng, [1.0, kappa.sqrt().recip(), kappa.recip()]) * scale))
        })
        .collect()
}

/// Max |R − R_svd| of `mats` after 1..=12 Newton steps, printed as one table row.
fn error_by_steps(label: &str, mats: &[Matrix3<f64>]) -> Vec<f64> {
    let device = Device::flex();
    let want: Vec<_> = mats.iter().map(|m| reference_polar(m).0).collect();
    let t = from_matrices(mats, &device);
    let row: Vec<f64> =
        (1..=12).map(|steps| max_error(&to_matrices(polar_decompose_in(t.clone(), steps).0), &want)).collect();
    let cells: Vec<String> = row.iter().map(|e| format!("{e:.1e}")).collect();
    eprintln!("{label}: max |R - R_svd| after 1..12 Newton steps: {}", cells.join(" "));
    row
}

#[test]
fn newton_converges_within_the_fixed_step_count() {
    let mut rng = rng(12);
    let mut rows = Vec::new();
    for kappa in [1.0, 1e2, 1e3, 1e4, 1e5] {
        rows.push(error_by_steps(&format!("random mid, kappa {kappa:>6}"), &conditioned(&mut rng, kappa, 100)));
    }
    let transfer: Vec<Vec<f64>> = [1e2, 1e4, 1e6]
        .iter()
        .map(|&kappa| error_by_steps(&format!("transfer-like, kappa {kappa:>6}"), &transfer_like(&mut rng, kappa, 100)))
        .collect();
    // After NEWTON_STEPS the error sits at its f32 floor: no step count up to 12 does meaningfully better.
    for row in rows.iter().chain(&transfer) {
        let floor = row.iter().copied().fold(f64::INFINITY, f64::min);
        assert!(row[NEWTON_STEPS - 1] <= 1.5 * floor + 1e-6, "not converged after {NEWTON_STEPS} steps: {row:?}");
    }
    assert!(rows[0][NEWTON_STEPS - 1] < 1e-6 && rows[2][NEWTON_STEPS - 1] < 1e-5, "{rows:?}");
    assert!(rows[4][NEWTON_STEPS - 1] < 1e-3, "{rows:?}");
    assert!(transfer.iter().all(|row| row[NEWTON_STEPS - 1] < 1e-4), "{transfer:?}");
}

#[test]
fn reflections_give_the_closest_proper_rotation() {
    let device = Device::flex();
    let mut rng = rng(13);
    let flip = Matrix3::from_diagonal(&nalgebra::Vector3::new(1.0, 1.0, -1.0));
    let mut mats: Vec<_> = (0..200)
        .map(|_| {
            let s = [1.0, rng.random_range(0.5..0.9), rng.random_range(0.05..0.4)];
            rounded(&(with_singular_values(&mut rng, s) * flip))
        })
        .collect();
    let (r, u) = polar_decompose(from_matrices(&mats, &device));
    let (r, u) = (to_matrices(r), to_matrices(u));
    let want: Vec<_> = mats.iter().map(|m| reference_polar(m).0).collect();
    let err = max_error(&r, &want);
    eprintln!("det < 0: max |R - special_procrustes| = {err:.2e}");
    assert!(err < 2e-6, "{err}");
    assert_rotation_and_symmetric(&r, &u, 2e-6, 2e-6);
    // Ties: a pure reflection and −I. Any closest rotation will do; check it is one (tr RᵀJ at its maximum).
    mats = vec![flip, -Matrix3::identity()];
    let r = to_matrices(polar_decompose(from_matrices(&mats, &device)).0);
    for (m, r) in mats.iter().zip(&r) {
        let best = reference_polar(m).0;
        assert!(((r.transpose() * m).trace() - (best.transpose() * m).trace()).abs() < 1e-5, "{m} → {r}");
        assert!((r.transpose() * r - Matrix3::identity()).abs().max() < 1e-5 && (r.determinant() - 1.0).abs() < 1e-5);
    }
}

#[test]
fn singular_inputs_give_identity_rotation_and_finite_gradients() {
    let ad = Device::flex().autodiff();
    let mats = [
        Matrix3::zeros(),
        Matrix3::new(1.0, 2.0, 3.0, 2.0, 4.0, 6.0, -1.0, -2.0, -3.0),
        Matrix3::new(1.0, 0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0, 0.0),
    ];
    let j = from_matrices(&mats, &ad).require_grad();
    let (r, u) = polar_decompose(j.clone());
    let grads = (r.clone().sum() + u.clone().sum()).backward();
    for (k, (r, u)) in to_matrices(r).iter().zip(to_matrices(u)).enumerate() {
        assert_eq!(*r, Matrix3::identity(), "{k}");
        assert_eq!(u, mats[k], "{k}");
    }
    assert!(j.grad(&grads).unwrap().try_into_vec_as::<f32>().unwrap().iter().all(|g| g.is_finite()));
}

#[test]
fn gradient_matches_central_differences_of_the_svd_reference() {
    let ad = Device::flex().autodiff();
    let mut rng = rng(14);
    let flip = Matrix3::from_diagonal(&nalgebra::Vector3::new(1.0, 1.0, -1.0));
    let mut mats: Vec<_> = (0..4).map(|_| rounded(&with_singular_values(&mut rng, [1.5, 0.8, 0.3]))).collect();
    mats.push(rounded(&(with_singular_values(&mut rng, [1.2, 0.7, 0.2]) * flip)));
    let weights_r: Vec<_> = mats.iter().map(|_| Matrix3::from_fn(|_, _| rng.random_range(-1.0..1.0))).collect();
    let weights_u: Vec<_> = mats.iter().map(|_| Matrix3::from_fn(|_, _| rng.random_range(-1.0..1.0))).collect();
    // f(J) = Σ W_R ∘ R(J) + Σ W_U ∘ U(J), per matrix.
    let f = |m: &Matrix3<f64>, k: usize| {
        let (r, u) = reference_polar(m);
        r.component_mul(&weights_r[k]).sum() + u.component_mul(&weights_u[k]).sum()
    };
    let j = from_matrices(&mats, &ad).require_grad();
    let (r, u) = polar_decompose(j.clone());
    let loss = (r * from_matrices(&weights_r, &ad)).sum() + (u * from_matrices(&weights_u, &ad)).sum();
    let got = to_matrices(j.grad(&loss.backward()).unwrap());
    let h = 1e-6;
    for (k, m) in mats.iter().enumerate() {
        let want = Matrix3::from_fn(|a, b| {
            let mut e = Matrix3::zeros();
            e[(a, b)] = h;
            (f(&(m + e), k) - f(&(m - e), k)) / (2.0 * h)
        });
        let rel = (got[k] - want).norm() / want.norm();
        eprintln!("matrix {k} (det {:+.2}): |grad - fd| / |fd| = {rel:.1e}", m.determinant());
        assert!(rel < 1e-3, "matrix {k}: autodiff {} vs finite differences {want}", got[k]);
    }
}
