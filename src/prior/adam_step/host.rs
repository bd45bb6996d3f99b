//! The host kernel of one Adam update: for every element, the two moments and the parameter in one pass.

use rayon::prelude::*;

/// Elements per parallel block; tensors smaller than two blocks are updated on the calling thread.
const BLOCK: usize = 1 << 15;

/// The constants of one update: the moment decays, ε, the learning rate and the two bias corrections of this step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdamHyper {
    /// β₁, the first moment's decay.
    pub beta1: f32,
    /// β₂, the second moment's decay.
    pub beta2: f32,
    /// ε added to the root of the corrected second moment.
    pub eps: f32,
    /// The learning rate.
    pub lr: f32,
    /// 1 − β₁ᵗ.
    pub correction1: f32,
    /// 1 − β₂ᵗ.
    pub correction2: f32,
}

/// The inputs of one update, all of one length.
#[derive(Debug, Clone, Copy)]
pub struct AdamInputs<'a> {
    /// The parameter.
    pub x: &'a [f32],
    /// Its gradient.
    pub g: &'a [f32],
    /// The first moment.
    pub m: &'a [f32],
    /// The second moment.
    pub v: &'a [f32],
}

/// The updated (parameter, first moment, second moment):
/// m′ = β₁m + (1 − β₁)g, v′ = β₂v + (1 − β₂)g², x′ = x − lr·(m′/c₁)/(√(v′/c₂) + ε), in that order of f32 operations.
///
/// # Panics
/// If the four inputs differ in length.
pub fn step(inputs: AdamInputs<'_>, h: AdamHyper) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let n = inputs.x.len();
    assert!(
        inputs.g.len() == n && inputs.m.len() == n && inputs.v.len() == n,
        "Adam: parameter, gradient and moments differ in length"
    );
    let (mut x, mut m, mut v) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    let run = |(i, ((x, m), v)): (usize, OutBlocks<'_>)| update_block(inputs, i * BLOCK, h, x, m, v);
    if n >= 2 * BLOCK {
        x.par_chunks_mut(BLOCK).zip(m.par_chunks_mut(BLOCK)).zip(v.par_chunks_mut(BLOCK)).enumerate().for_each(run);
    } else {
        x.chunks_mut(BLOCK).zip(m.chunks_mut(BLOCK)).zip(v.chunks_mut(BLOCK)).enumerate().for_each(run);
    }
    (x, m, v)
}

/// One block of each output (parameter, first moment), second moment.
type OutBlocks<'a> = ((&'a mut [f32], &'a mut [f32]), &'a mut [f32]);

/// Updates the elements `start..start + x.len()` into the output blocks.
fn update_block(inputs: AdamInputs<'_>, start: usize, h: AdamHyper, x: &mut [f32], m: &mut [f32], v: &mut [f32]) {
    let (keep1, take1, keep2, take2) = (h.beta1, 1.0 - h.beta1, h.beta2, 1.0 - h.beta2);
    let end = start + x.len();
    let ins =
        inputs.x[start..end].iter().zip(&inputs.g[start..end]).zip(&inputs.m[start..end]).zip(&inputs.v[start..end]);
    for ((((&x0, &g), &m0), &v0), (xo, (mo, vo))) in ins.zip(x.iter_mut().zip(m.iter_mut().zip(v.iter_mut()))) {
        let m1 = m0 * keep1 + g * take1;
        let v1 = v0 * keep2 + (g * g) * take2;
        let update = (m1 / h.correction1) / ((v1 / h.correction2).sqrt() + h.eps);
        *mo = m1;
        *vo = v1;
        *xo = x0 - update * h.lr;
    }
}
