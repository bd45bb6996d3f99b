//! StyleGAN2's minibatch standard-deviation layer and its input gradient.
//!
//! With group size G = min(group, N), channel groups F and c = C/F, the batch is viewed as [G, N/G, F, c, H, W]:
//! sample n belongs to group n mod (N/G), so group members are strided through the batch. For each group and
//! channel group, s = mean over (c, H, W) of √(var_G + 1e-8) (the variance over the G members, biased); s is
//! appended as F extra channels, constant over the pixels, for every member.
//!
//! The input gradient of the appended channels: with d = x − mean_G x and σ = √(var_G + 1e-8),
//! ∂s/∂x = d / (G·σ·c·H·W) (the mean's own derivative cancels because Σ_G d = 0), times the upstream gradient
//! summed over the group's members and pixels. This is the only place where R1's gradient depends on the
//! activations before the layer, so it carries the block biases' R1 gradients; σ's curvature makes them
//! ill-conditioned in float32 where two members are nearly equal.

use burn::prelude::*;

/// Added to the variance before the square root.
const EPS: f64 = 1e-8;

/// The group size actually used for a batch of `n`.
///
/// # Panics
/// When the batch is not a multiple of the group size (PyTorch's reshape fails there too).
pub fn group_size(group: usize, n: usize) -> usize {
    let g = group.min(n).max(1);
    assert!(n.is_multiple_of(g), "minibatch-stddev: batch {n} is not a multiple of the group size {g}");
    g
}

/// x [N, C, H, W] → [N, C + F, H, W].
pub fn minibatch_std(x: Tensor<4>, group: usize, features: usize) -> Tensor<4> {
    let [n, _, h, w] = x.dims();
    let g = group_size(group, n);
    let (_, sigma) = deviations(x.clone(), g, features);
    let s = sigma.mean_dim(3).mean_dim(4).mean_dim(5).reshape([n / g, features, 1, 1]);
    let s = s.repeat_dim(0, g).expand([n, features, h, w]);
    Tensor::cat(vec![x, s], 1)
}

/// The part of d(loss)/dx that flows through the appended channels, given their gradient g_s [N, F, H, W].
pub fn minibatch_std_backward(x: Tensor<4>, g_s: Tensor<4>, group: usize) -> Tensor<4> {
    let [n, c, h, w] = x.dims();
    let features = g_s.dims()[1];
    let g = group_size(group, n);
    let m = n / g;
    let per_group = g_s.reshape([g, m, features, h * w]).sum_dim(3).sum_dim(0);
    let scale = (g * (c / features) * h * w) as f64;
    let coefficient = per_group.div_scalar(scale).reshape([1, m, features, 1, 1, 1]);
    let (d, sigma) = deviations(x, g, features);
    (d / sigma * coefficient).reshape([n, c, h, w])
}

/// d = x − mean_G x and σ = √(mean_G d² + ε), each [G, N/G, F, c, H, W] (σ with a leading 1).
fn deviations(x: Tensor<4>, g: usize, features: usize) -> (Tensor<6>, Tensor<6>) {
    let [n, c, h, w] = x.dims();
    let y = x.reshape([g, n / g, features, c / features, h, w]);
    let d = y.clone() - y.mean_dim(0);
    let sigma = d.clone().square().mean_dim(0).add_scalar(EPS).sqrt();
    (d, sigma)
}
