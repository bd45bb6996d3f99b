//! The CPU arm of [`super::overlap_add`]: the scatter of per-tap products into the up-sampled image, written as a
//! fixed-order accumulation per (batch, channel) plane, and its adjoint, a strided gather. Each plane's sums run in
//! tap order then row order on one thread, so results do not depend on the thread count.

use rayon::prelude::*;

/// Values of the larger side per rayon task of [`for_each_plane`].
const MIN_TASK_VALUES: usize = 1 << 14;

/// The geometry of one call: products [N, C, k·k, H·W] (tap (ty, tx) of input sample (iy, ix)) added into the
/// image [N, C, (H − 1)·stride + k, (W − 1)·stride + k] at row iy·stride + ty, column ix·stride + tx.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Spread {
    /// Batch size.
    pub n: usize,
    /// Channels.
    pub c: usize,
    /// Input height.
    pub h: usize,
    /// Input width.
    pub w: usize,
    /// Window side.
    pub k: usize,
    /// Output step between neighbouring input samples.
    pub stride: usize,
}

impl Spread {
    /// Output height (H − 1)·stride + k.
    pub fn out_h(&self) -> usize {
        if self.h == 0 {
            return 0;
        }
        (self.h - 1) * self.stride + self.k
    }

    /// Output width (W − 1)·stride + k.
    pub fn out_w(&self) -> usize {
        if self.w == 0 {
            return 0;
        }
        (self.w - 1) * self.stride + self.k
    }

    /// Values of one plane of the products.
    fn taps_plane(&self) -> usize {
        self.k * self.k * self.h * self.w
    }

    /// Values of one plane of the image.
    fn image_plane(&self) -> usize {
        self.out_h() * self.out_w()
    }
}

/// Products [N, C, k·k, H·W] → image [N, C, OH, OW]: every product added at its tap's position.
pub fn forward(taps: &[f32], g: Spread) -> Vec<f32> {
    let mut out = vec![0.0f32; g.n * g.c * g.image_plane()];
    for_each_plane(&mut out, g.image_plane(), taps, g.taps_plane(), |image, src| add_plane(image, src, g));
    out
}

/// Runs `f(dst plane, src plane)` over the matching planes of `dst` and `src`, several planes per rayon task
/// (enough values per task that a small layer does not pay a task per plane).
fn for_each_plane(
    dst: &mut [f32],
    dst_plane: usize,
    src: &[f32],
    src_plane: usize,
    f: impl Fn(&mut [f32], &[f32]) + Sync,
) {
    if dst_plane == 0 || src_plane == 0 {
        return;
    }
    let per = MIN_TASK_VALUES.div_ceil(dst_plane.max(src_plane)).max(1);
    dst.par_chunks_mut(dst_plane * per).zip(src.par_chunks(src_plane * per)).for_each(|(d, s)| {
        for (dp, sp) in d.chunks_exact_mut(dst_plane).zip(s.chunks_exact(src_plane)) {
            f(dp, sp);
        }
    });
}

fn add_plane(image: &mut [f32], taps: &[f32], g: Spread) {
    let (ow, hw) = (g.out_w(), g.h * g.w);
    for ty in 0..g.k {
        for tx in 0..g.k {
            let tap = &taps[(ty * g.k + tx) * hw..(ty * g.k + tx + 1) * hw];
            for (iy, line) in tap.chunks_exact(g.w).enumerate() {
                let row = &mut image[(iy * g.stride + ty) * ow + tx..];
                for (o, v) in row.iter_mut().step_by(g.stride).zip(line) {
                    *o += v;
                }
            }
        }
    }
}

/// The adjoint: image gradient [N, C, OH, OW] → product gradients [N, C, k·k, H·W], each the gradient at its
/// tap's position.
pub fn backward(grad: &[f32], g: Spread) -> Vec<f32> {
    let mut out = vec![0.0f32; g.n * g.c * g.taps_plane()];
    for_each_plane(&mut out, g.taps_plane(), grad, g.image_plane(), |taps, image| gather_plane(taps, image, g));
    out
}

fn gather_plane(taps: &mut [f32], image: &[f32], g: Spread) {
    let (ow, hw) = (g.out_w(), g.h * g.w);
    for ty in 0..g.k {
        for tx in 0..g.k {
            let tap = &mut taps[(ty * g.k + tx) * hw..(ty * g.k + tx + 1) * hw];
            for (iy, line) in tap.chunks_exact_mut(g.w).enumerate() {
                let row = &image[(iy * g.stride + ty) * ow + tx..];
                for (d, v) in line.iter_mut().zip(row.iter().step_by(g.stride)) {
                    *d = *v;
                }
            }
        }
    }
}
