//! The CPU arm of [`super::upfirdn`]: StyleGAN2's `upfirdn2d` (zero insertion, padding, a small 2-D FIR) and its exact
//! adjoint, one rayon task per (batch, channel) plane. Each output row is a sum of contiguous shifted rows times a
//! tap, a loop the compiler vectorises; the order of the sums is fixed, so results do not depend on the threads.

use rayon::prelude::*;

/// Largest filter side the op takes (StyleGAN2's filters are 4 × 4).
pub const MAX_TAPS: usize = 8;

/// The geometry and kernel of one call: input [N, C, H, W], `up − 1` zeros inserted after every sample, `pad[0]`
/// zeros before and `pad[1]` after along both axes, then cross-correlated with the `taps` × `taps` kernel
/// (`kernel[a·taps + b]`, gain included) without padding.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fir {
    /// Batch size.
    pub n: usize,
    /// Channels.
    pub c: usize,
    /// Input height.
    pub h: usize,
    /// Input width.
    pub w: usize,
    /// Up-sampling factor (1 or more).
    pub up: usize,
    /// Zero padding before and after, after the zero insertion.
    pub pad: [usize; 2],
    /// Filter side.
    pub taps: usize,
    /// Correlation kernel, row-major `taps` × `taps` in the first `taps²` entries.
    pub kernel: [f32; MAX_TAPS * MAX_TAPS],
}

impl Fir {
    /// Side of the padded, zero-inserted input along an axis of `size` samples.
    fn padded(&self, size: usize) -> usize {
        size * self.up + self.pad[0] + self.pad[1]
    }

    /// Output height.
    pub fn out_h(&self) -> usize {
        (self.padded(self.h) + 1).saturating_sub(self.taps)
    }

    /// Output width.
    pub fn out_w(&self) -> usize {
        (self.padded(self.w) + 1).saturating_sub(self.taps)
    }

    /// Whether row `r` of the padded, zero-inserted input holds input samples (not padding or inserted zeros).
    fn real_row(&self, r: usize) -> bool {
        r.checked_sub(self.pad[0]).is_some_and(|q| q % self.up == 0 && q / self.up < self.h)
    }

    fn tap(&self, a: usize, b: usize) -> f32 {
        self.kernel[a * self.taps + b]
    }
}

/// `out[j] += k · src[j]` over the common length.
#[inline(always)]
fn axpy(out: &mut [f32], k: f32, src: &[f32]) {
    for (o, s) in out.iter_mut().zip(src) {
        *o += k * s;
    }
}

/// One input plane with the zeros inserted and the padding added: [padded(H), padded(W)].
fn expand_plane(x: &[f32], g: &Fir) -> Vec<f32> {
    let (ph, pw) = (g.padded(g.h), g.padded(g.w));
    let mut out = vec![0.0f32; ph * pw];
    for (i, row) in x.chunks_exact(g.w).enumerate() {
        let dst = &mut out[(i * g.up + g.pad[0]) * pw..][..pw];
        for (j, &v) in row.iter().enumerate() {
            dst[j * g.up + g.pad[0]] = v;
        }
    }
    out
}

/// x [N, C, H, W] → y [N, C, OH, OW].
pub fn forward(x: &[f32], g: Fir) -> Vec<f32> {
    let (oh, ow, t) = (g.out_h(), g.out_w(), g.taps);
    let pw = g.padded(g.w);
    let mut y = vec![0.0f32; g.n * g.c * oh * ow];
    if oh * ow == 0 {
        return y;
    }
    y.par_chunks_mut(oh * ow).zip(x.par_chunks(g.h * g.w)).for_each(|(dst, src)| {
        let xp = expand_plane(src, &g);
        for (i, row) in dst.chunks_exact_mut(ow).enumerate() {
            // Rows of inserted zeros and of padding add nothing: only the taps that meet a real row are summed.
            for a in (0..t).filter(|&a| g.real_row(i + a)) {
                let line = &xp[(i + a) * pw..][..pw];
                for b in 0..t {
                    axpy(row, g.tap(a, b), &line[b..b + ow]);
                }
            }
        }
    });
    y
}

/// The output gradient gy [N, C, OH, OW] → the input gradient [N, C, H, W] (the adjoint of [`forward`]).
///
/// The gradient of the padded input is the full correlation of gy with the flipped kernel; only the positions of
/// real samples (every `up`-th, after the leading padding) are kept.
pub fn backward(gy: &[f32], g: Fir) -> Vec<f32> {
    let (oh, ow, t) = (g.out_h(), g.out_w(), g.taps);
    let mut dx = vec![0.0f32; g.n * g.c * g.h * g.w];
    if oh * ow == 0 || g.h * g.w == 0 {
        return dx;
    }
    // gy padded by t − 1 on every side, so that every needed position of the padded input reads a full window.
    let (gh, gw) = (oh + 2 * (t - 1), ow + 2 * (t - 1));
    // Columns of the padded input that hold real samples span [pad0, pad0 + (W − 1)·up]; the row buffer covers them.
    let span = (g.w - 1) * g.up + 1;
    dx.par_chunks_mut(g.h * g.w).zip(gy.par_chunks(oh * ow)).for_each(|(dst, src)| {
        let mut gp = vec![0.0f32; gh * gw];
        for (i, row) in src.chunks_exact(ow).enumerate() {
            gp[(i + t - 1) * gw + t - 1..][..ow].copy_from_slice(row);
        }
        let mut line = vec![0.0f32; span];
        for (p, out_row) in dst.chunks_exact_mut(g.w).enumerate() {
            // Padded-input row v = p·up + pad0 reads gy rows v − a, i.e. gp rows v − a + t − 1.
            let v = p * g.up + g.pad[0];
            line.fill(0.0);
            // Every index below is in range: v ≤ (H − 1)·up + pad0, so v + t − 1 < gh, and pad0 + t − 1 < gw.
            for a in 0..t {
                let src_row = &gp[(v + t - 1 - a) * gw..][..gw];
                for b in 0..t {
                    // Column u = pad0 + k (k over the span) reads gp column u − b + t − 1.
                    let c0 = g.pad[0] + t - 1 - b;
                    let avail = (gw - c0).min(span);
                    axpy(&mut line[..avail], g.tap(a, b), &src_row[c0..c0 + avail]);
                }
            }
            for (q, o) in out_row.iter_mut().enumerate() {
                *o = line[q * g.up];
            }
        }
    });
    dx
}
