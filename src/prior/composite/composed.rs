//! The compositing as burn tensor ops: the merge of coarse and fine samples as a concatenation and a row gather,
//! then the march on interval midpoints. This is the path on wgpu, and the reference the fused op is tested
//! against.

use burn::prelude::*;
use burn::tensor::{Int, TensorData};

use super::host::RayPlan;
use crate::prior::softplus::softplus;
use crate::tensor_ops::select_rows;

/// [`super::composite`] as tensor ops.
pub fn composite(
    colors: [Tensor<3>; 2],
    sigma: [Tensor<3>; 2],
    plan: &RayPlan,
    n: usize,
) -> (Tensor<3>, Tensor<3>, Tensor<3>) {
    let device = colors[0].device();
    let (rays, sc, sf, c, st) = (plan.rays, plan.coarse, plan.fine, plan.channels, plan.samples());
    let r = rays / n.max(1);
    let order: Vec<i64> = plan.order.iter().enumerate().map(|(i, &k)| ((i / st) * st + k as usize) as i64).collect();
    let idx = Tensor::<1, Int>::from_data(TensorData::new(order, [rays * st]), &device);
    let [cc, cf] = colors;
    let [sgc, sgf] = sigma;
    let feats = Tensor::cat(vec![cc.reshape([rays, sc, c]), cf.reshape([rays, sf, c])], 1).reshape([rays * st, c]);
    let feats = select_rows(feats, idx.clone()).reshape([n, r, st, c]);
    let sigmas = Tensor::cat(vec![sgc.reshape([rays, sc, 1]), sgf.reshape([rays, sf, 1])], 1).reshape([rays * st, 1]);
    let sigmas = select_rows(sigmas, idx).reshape([n, r, st, 1]);
    let depths = Tensor::<4>::from_data(TensorData::new(plan.depths.clone(), [n, r, st, 1]), &device);
    let (rgb, depth, weights) = march(feats, sigmas, plan.range, depths, [n, r, st], plan.white_back);
    (rgb, depth, weights.sum_dim(2).reshape([n, r, 1]))
}

/// Composites samples: colours [N, R, S, C], densities [N, R, S, 1], depths [N, R, S, 1] with `(lo, hi)` the depth
/// range of the whole batch (the clamp of the expected depth) → (features [N, R, C], depth [N, R, 1],
/// weights [N, R, S − 1, 1]).
pub fn march(
    colors: Tensor<4>,
    densities: Tensor<4>,
    (lo, hi): (f32, f32),
    depths: Tensor<4>,
    [n, r, s]: [usize; 3],
    white_back: bool,
) -> (Tensor<3>, Tensor<3>, Tensor<4>) {
    let c = colors.dims()[3];
    let mid = |x: Tensor<4>| (x.clone().narrow(2, 0, s - 1) + x.narrow(2, 1, s - 1)).mul_scalar(0.5);
    let deltas = depths.clone().narrow(2, 1, s - 1) - depths.clone().narrow(2, 0, s - 1);
    let colors_mid = mid(colors);
    let sigma = softplus(mid(densities).sub_scalar(1.0));
    let depths_mid = mid(depths);
    let weights = interval_weights(sigma, deltas);
    let rgb = (weights.clone() * colors_mid).sum_dim(2).reshape([n, r, c]);
    let total = weights.clone().sum_dim(2).reshape([n, r, 1]);
    let empty = total.clone().equal_elem(0.0);
    let num = (weights.clone() * depths_mid).sum_dim(2).reshape([n, r, 1]);
    let depth = (num / total.clone().mask_fill(empty.clone(), 1.0)).mask_fill(empty, hi).clamp(lo, hi);
    let rgb = if white_back { rgb + total.neg().add_scalar(1.0) } else { rgb };
    (rgb, depth, weights)
}

/// Compositing weights w = α·T of intervals with densities σ [N, R, S−1, 1] (after the softplus) and lengths δ.
pub fn interval_weights(sigma: Tensor<4>, deltas: Tensor<4>) -> Tensor<4> {
    let [n, r, _, _] = sigma.dims();
    let alpha = (sigma * deltas).neg().exp().neg().add_scalar(1.0);
    let ones = Tensor::<4>::ones([n, r, 1, 1], &alpha.device());
    let shifted = Tensor::cat(vec![ones, alpha.clone().neg().add_scalar(1.0 + 1e-10)], 2);
    let s1 = alpha.dims()[2];
    let transmittance = shifted.cumprod(2).narrow(2, 0, s1);
    alpha * transmittance
}

/// The weights of one ray bundle with raw densities [N, R, S, 1] at host `depths` (S): midpoint densities, PanoHead's
/// softplus(σ − 1), then [`interval_weights`]. Exposed for tests of the compositing.
pub fn composite_weights(densities: Tensor<4>, depths: &[f32]) -> Tensor<4> {
    let [n, r, s, _] = densities.dims();
    let device = densities.device();
    let deltas: Vec<f32> = (0..n * r).flat_map(|_| depths.windows(2).map(|w| w[1] - w[0])).collect();
    let deltas = Tensor::<4>::from_data(TensorData::new(deltas, [n, r, s - 1, 1]), &device);
    let mid = (densities.clone().narrow(2, 0, s - 1) + densities.narrow(2, 1, s - 1)).mul_scalar(0.5);
    interval_weights(softplus(mid.sub_scalar(1.0)), deltas)
}
