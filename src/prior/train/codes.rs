//! The auto-decoder's per-subject latent codes and their sparse Adam.
//!
//! Each training subject owns one z. A step reads the codes of its batch, the generator maps them through its
//! mapping network, and the gradients come back to just those rows, so each row keeps its own Adam moments and step
//! count (a dense Adam would keep moving codes that were not in the batch on stale momentum). Codes start from a
//! seeded N(0, 1) draw, the distribution the mapping network sees when sampling, and live on the host.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::prior::weights::gaussian;

/// Latent codes with per-row Adam state.
#[derive(Debug, Clone, PartialEq)]
pub struct CodeBook {
    /// Size of one code.
    pub dim: usize,
    /// \[subjects · dim\] codes.
    pub values: Vec<f32>,
    /// First moments, like `values`.
    pub m: Vec<f32>,
    /// Second moments, like `values`.
    pub v: Vec<f32>,
    /// Adam steps taken by each row.
    pub steps: Vec<u32>,
}

impl CodeBook {
    /// `subjects` codes of size `dim` drawn from N(0, 1) with `seed`.
    pub fn new(subjects: usize, dim: usize, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xc0de_b00c);
        let values = (0..subjects * dim).map(|_| gaussian(&mut rng)).collect();
        Self { dim, values, m: vec![0.0; subjects * dim], v: vec![0.0; subjects * dim], steps: vec![0; subjects] }
    }

    /// Number of codes.
    pub fn len(&self) -> usize {
        self.steps.len()
    }

    /// Whether there are no codes.
    pub fn is_empty(&self) -> bool {
        self.steps.is_empty()
    }

    /// The codes of `rows`, concatenated.
    pub fn gather(&self, rows: &[usize]) -> Vec<f32> {
        rows.iter().flat_map(|&r| self.values[r * self.dim..(r + 1) * self.dim].iter().copied()).collect()
    }

    /// One Adam step on `rows` with their gradients (concatenated as in [`CodeBook::gather`]).
    pub fn adam_step(&mut self, rows: &[usize], grads: &[f32], lr: f32, [beta1, beta2]: [f32; 2]) {
        for (k, &r) in rows.iter().enumerate() {
            self.steps[r] += 1;
            let t = self.steps[r] as i32;
            let (bc1, bc2) = (1.0 - beta1.powi(t), 1.0 - beta2.powi(t));
            for j in 0..self.dim {
                let (i, g) = (r * self.dim + j, grads[k * self.dim + j]);
                self.m[i] = beta1 * self.m[i] + (1.0 - beta1) * g;
                self.v[i] = beta2 * self.v[i] + (1.0 - beta2) * g * g;
                self.values[i] -= lr * (self.m[i] / bc1) / ((self.v[i] / bc2).sqrt() + 1e-8);
            }
        }
    }

    /// The mean code.
    pub fn mean(&self) -> Vec<f32> {
        let mut mean = vec![0.0; self.dim];
        for row in self.values.chunks_exact(self.dim) {
            for (m, x) in mean.iter_mut().zip(row) {
                *m += x / self.len() as f32;
            }
        }
        mean
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_the_batch_rows_move() {
        let mut book = CodeBook::new(4, 3, 1);
        let before = book.clone();
        book.adam_step(&[2], &[1.0, -1.0, 0.5], 0.1, [0.9, 0.99]);
        for r in [0, 1, 3] {
            assert_eq!(book.gather(&[r]), before.gather(&[r]));
        }
        let (a, b) = (book.gather(&[2]), before.gather(&[2]));
        // Adam's first step moves each coordinate by lr against the gradient's sign.
        for (j, sign) in [1.0f32, -1.0, 1.0].iter().enumerate() {
            assert!((b[j] - a[j] - 0.1 * sign).abs() < 1e-5, "{} {}", a[j], b[j]);
        }
        assert_eq!(book.steps, vec![0, 0, 1, 0]);
    }
}
