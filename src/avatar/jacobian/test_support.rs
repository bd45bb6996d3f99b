//! Shared pieces of the unit tests: seeded random matrices and rotations in f64 (nalgebra, the independent
//! reference), conversions between nalgebra matrices and \[N,3,3\] tensors, and the SVD-based polar decomposition
//! and closest rotation the tensor code is checked against.

use burn::prelude::*;
use nalgebra::{Matrix3, Rotation3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A seeded generator, so every test run sees the same numbers.
pub fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

/// A matrix with entries uniform in \[-1, 1\].
pub fn random_matrix(rng: &mut ChaCha8Rng) -> Matrix3<f64> {
    Matrix3::from_fn(|_, _| rng.random_range(-1.0..1.0))
}

/// A unit vector, uniform on the sphere.
pub fn random_axis(rng: &mut ChaCha8Rng) -> Vector3<f64> {
    loop {
        let v = Vector3::from_fn(|_, _| rng.random_range(-1.0..1.0));
        if v.norm() > 0.1 && v.norm() <= 1.0 {
            return v.normalize();
        }
    }
}

/// A rotation about a random axis by an angle uniform in \[0, max_angle\].
pub fn random_rotation(rng: &mut ChaCha8Rng, max_angle: f64) -> Rotation3<f64> {
    let angle = rng.random_range(0.0..max_angle);
    Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(random_axis(rng)), angle)
}

/// W · diag(σ) · Vᵀ with random rotations W, V: a matrix with exactly the singular values σ (det > 0).
pub fn with_singular_values(rng: &mut ChaCha8Rng, sigma: [f64; 3]) -> Matrix3<f64> {
    let w = random_rotation(rng, std::f64::consts::PI).into_inner();
    let v = random_rotation(rng, std::f64::consts::PI).into_inner();
    w * Matrix3::from_diagonal(&Vector3::from(sigma)) * v.transpose()
}

/// Matrices \[N,3,3\] (f32, row-major) from nalgebra matrices.
pub fn from_matrices(mats: &[Matrix3<f64>], device: &Device) -> Tensor<3> {
    let flat: Vec<f32> = mats.iter().flat_map(|m| (0..9).map(move |k| m[(k / 3, k % 3)] as f32)).collect();
    Tensor::from_data(TensorData::new(flat, [mats.len(), 3, 3]), device)
}

/// nalgebra matrices from \[N,3,3\] tensors.
pub fn to_matrices(t: Tensor<3>) -> Vec<Matrix3<f64>> {
    let flat = t.try_into_vec_as::<f32>().unwrap();
    flat.chunks(9).map(|c| Matrix3::from_fn(|i, j| c[i * 3 + j] as f64)).collect()
}

/// Rows \[N,3\] (f32) from nalgebra vectors.
pub fn from_vectors(vs: &[Vector3<f64>], device: &Device) -> Tensor<2> {
    let flat: Vec<f32> = vs.iter().flat_map(|v| v.iter().map(|&x| x as f32).collect::<Vec<_>>()).collect();
    Tensor::from_data(TensorData::new(flat, [vs.len(), 3]), device)
}

/// nalgebra vectors from \[N,3\] tensors.
pub fn to_vectors(t: Tensor<2>) -> Vec<Vector3<f64>> {
    let flat = t.try_into_vec_as::<f32>().unwrap();
    flat.chunks(3).map(|c| Vector3::new(c[0] as f64, c[1] as f64, c[2] as f64)).collect()
}

/// The closest proper rotation to `m` and Rᵀm, from nalgebra's SVD: R = W·diag(1, 1, det(W Vᵀ))·Vᵀ (what
/// `roma.special_procrustes` computes).
pub fn reference_polar(m: &Matrix3<f64>) -> (Matrix3<f64>, Matrix3<f64>) {
    let svd = m.svd(true, true);
    let (mut w, v_t) = (svd.u.unwrap(), svd.v_t.unwrap());
    // nalgebra sorts singular values in decreasing order; flip the last one if W Vᵀ is a reflection.
    let order = sorted_indices(&svd.singular_values);
    if (w * v_t).determinant() < 0.0 {
        let smallest = order[2];
        let flipped = -w.column(smallest);
        w.set_column(smallest, &flipped);
    }
    let r = w * v_t;
    (r, r.transpose() * m)
}

/// Indices of the singular values, largest first.
fn sorted_indices(s: &Vector3<f64>) -> [usize; 3] {
    let mut idx = [0, 1, 2];
    idx.sort_by(|&a, &b| s[b].total_cmp(&s[a]));
    idx
}
