//! The CPU arm of [`super::im2col`]: the gather forward and its exact adjoint, the scatter-free col2im backward
//! (each input element sums the columns that read it, in a fixed order), one rayon task per (batch, channel).

use rayon::prelude::*;

/// The geometry of one call: input [N, C, H, W] read through a k × k window after inserting `stride − 1` zeros
/// between input samples and padding by `pad` zeros on every side; output [N, C, k·k, OH·OW].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Window {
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
    /// Zero padding on every side (of the zero-inserted input).
    pub pad: usize,
    /// Input sample spacing: 1 for a plain convolution, 2 for the zero insertion of a ×2 transposed convolution.
    pub stride: usize,
}

impl Window {
    /// Side of the zero-inserted input: (H − 1)·stride + 1.
    fn dilated(size: usize, stride: usize) -> usize {
        (size.max(1) - 1) * stride + 1
    }

    /// Output height OH.
    pub fn out_h(&self) -> usize {
        (Self::dilated(self.h, self.stride) + 2 * self.pad + 1).saturating_sub(self.k)
    }

    /// Output width OW.
    pub fn out_w(&self) -> usize {
        (Self::dilated(self.w, self.stride) + 2 * self.pad + 1).saturating_sub(self.k)
    }

    /// Elements of the column tensor.
    pub fn columns(&self) -> usize {
        self.n * self.c * self.k * self.k * self.out_h() * self.out_w()
    }

    /// The input index along one axis read by output position `o` and tap `t`, if it is a real sample (not padding
    /// and not an inserted zero).
    #[inline(always)]
    fn source(&self, o: usize, t: usize, size: usize) -> Option<usize> {
        let p = (o + t).checked_sub(self.pad)?;
        if p % self.stride != 0 {
            return None;
        }
        let i = p / self.stride;
        (i < size).then_some(i)
    }

    /// The real samples along one axis for tap `t`: (first output position, first input index, count); the
    /// output positions step by `stride`, the input indices by one.
    #[inline(always)]
    fn run(&self, t: usize, size: usize, out: usize) -> (usize, usize, usize) {
        let (s, t, pad) = (self.stride as i64, t as i64, self.pad as i64);
        // Input position q = o + t − pad: the first with o ≥ 0 and q ≥ 0 that is a multiple of the stride.
        let q0 = ((t - pad).max(0) + s - 1) / s * s;
        let o0 = (q0 + pad - t) as usize;
        let i0 = (q0 / s) as usize;
        if o0 >= out || i0 >= size {
            return (0, 0, 0);
        }
        let by_out = (out - o0).div_ceil(s as usize);
        (o0, i0, by_out.min(size - i0))
    }
}

/// x [N, C, H, W] → columns [N, C, k·k, OH·OW].
pub fn forward(x: &[f32], g: Window) -> Vec<f32> {
    let (oh, ow, kk) = (g.out_h(), g.out_w(), g.k * g.k);
    let plane = g.h * g.w;
    let mut out = vec![0.0f32; g.columns()];
    if out.is_empty() {
        return out;
    }
    out.par_chunks_mut(kk * oh * ow).enumerate().for_each(|(nc, dst)| {
        let src = &x[nc * plane..(nc + 1) * plane];
        for ty in 0..g.k {
            for tx in 0..g.k {
                let rows = &mut dst[(ty * g.k + tx) * oh * ow..(ty * g.k + tx + 1) * oh * ow];
                for oy in 0..oh {
                    let Some(iy) = g.source(oy, ty, g.h) else { continue };
                    let row = &mut rows[oy * ow..(oy + 1) * ow];
                    let (o0, i0, count) = g.run(tx, g.w, ow);
                    let line = &src[iy * g.w + i0..iy * g.w + i0 + count];
                    if g.stride == 1 {
                        row[o0..o0 + count].copy_from_slice(line);
                    } else {
                        for (o, v) in row[o0..].iter_mut().step_by(g.stride).zip(line) {
                            *o = *v;
                        }
                    }
                }
            }
        }
    });
    out
}

/// The adjoint: column gradients [N, C, k·k, OH·OW] → input gradient [N, C, H, W]; taps are summed in row-major
/// tap order, output positions in row-major order.
pub fn backward(grad: &[f32], g: Window) -> Vec<f32> {
    let (oh, ow, kk) = (g.out_h(), g.out_w(), g.k * g.k);
    let plane = g.h * g.w;
    let mut out = vec![0.0f32; g.n * g.c * plane];
    if out.is_empty() || oh * ow == 0 {
        return out;
    }
    out.par_chunks_mut(plane).enumerate().for_each(|(nc, dst)| {
        let src = &grad[nc * kk * oh * ow..(nc + 1) * kk * oh * ow];
        for ty in 0..g.k {
            for tx in 0..g.k {
                let rows = &src[(ty * g.k + tx) * oh * ow..(ty * g.k + tx + 1) * oh * ow];
                for oy in 0..oh {
                    let Some(iy) = g.source(oy, ty, g.h) else { continue };
                    let row = &rows[oy * ow..(oy + 1) * ow];
                    let (o0, i0, count) = g.run(tx, g.w, ow);
                    let line = &mut dst[iy * g.w + i0..iy * g.w + i0 + count];
                    for (d, v) in line.iter_mut().zip(row[o0..].iter().step_by(g.stride)) {
                        *d += v;
                    }
                }
            }
        }
    });
    out
}
