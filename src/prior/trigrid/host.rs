//! The CPU arm of the tri-grid op (flex and ndarray): a channels-last copy of each plane volume so that the 8
//! corners of a point are 8 contiguous feature rows, then fixed-size tasks of points on rayon.
//!
//! Forward: each task owns the output rows of its points. Backward: the scatter into the planes' gradient runs one
//! task per (batch, plane), each owning its slice of a channels-last gradient; the coordinates' gradient runs in
//! tasks of points; both go side by side (`rayon::join`). Every output value is summed in a fixed order whatever the
//! thread count, so results are bitwise deterministic. The layout changes are tiled transposes (a plain strided
//! loop wrote 12 KiB apart and cost more than the sampling).

use rayon::prelude::*;

use super::{GridDims, PLANE_AXES};

/// Points per rayon task.
const POINTS_PER_TASK: usize = 128;
/// Side of the square tiles of the layout transposes.
const TILE: usize = 16;

/// One trilinear corner: flat voxel index (within a plane, without channel) and weight, plus the weight's partial
/// derivatives with respect to the continuous indices (i_w, i_h, i_d).
#[derive(Debug, Clone, Copy, Default)]
struct Corner {
    voxel: usize,
    weight: f32,
    dweight: [f32; 3],
}

/// The in-range corners of one point on one plane (at most 8), without allocation.
#[derive(Debug, Clone, Copy, Default)]
struct Corners {
    list: [Corner; 8],
    len: usize,
}

impl Corners {
    fn iter(&self) -> impl Iterator<Item = &Corner> {
        self.list[..self.len].iter()
    }
}

/// The up-to-8 in-range corners of grid point g (grid order W, H, D), align_corners = false, in corner order
/// (bit a of the corner number = +1 along axis a). A point whose continuous index lies outside [−1, size) along
/// some axis (or is not finite) has none.
#[inline(always)]
fn corners(g: [f32; 3], dims: &GridDims) -> Corners {
    let mut out = Corners::default();
    let sizes = [dims.w, dims.h, dims.d];
    let mut base = [0usize; 3];
    // Per axis: weight and weight derivative of the lower (0) and upper (1) neighbour, and whether each is inside.
    let mut fw = [[0f32; 2]; 3];
    let mut inside = [[false; 2]; 3];
    for a in 0..3 {
        let i = ((g[a] + 1.0) * sizes[a] as f32 - 1.0) * 0.5;
        if !(i >= -1.0 && i < sizes[a] as f32) {
            return out;
        }
        // floor(i) for i in [−1, size): truncate, then step down below zero.
        let t = i as i32;
        let f = if (t as f32) > i { t - 1 } else { t };
        let frac = i - f as f32;
        fw[a] = [1.0 - frac, frac];
        inside[a] = [f >= 0, f + 1 < sizes[a] as i32];
        base[a] = f.max(0) as usize;
    }
    const DFW: [f32; 2] = [-1.0, 1.0];
    for corner in 0..8 {
        let off = [corner & 1, (corner >> 1) & 1, (corner >> 2) & 1];
        if !(inside[0][off[0]] && inside[1][off[1]] && inside[2][off[2]]) {
            continue;
        }
        let idx = [0, 1, 2].map(|a| if off[a] == 1 { base[a] + usize::from(inside[a][0]) } else { base[a] });
        let w = [fw[0][off[0]], fw[1][off[1]], fw[2][off[2]]];
        let d = [DFW[off[0]], DFW[off[1]], DFW[off[2]]];
        out.list[out.len] = Corner {
            voxel: (idx[2] * dims.h + idx[1]) * dims.w + idx[0],
            weight: w[0] * w[1] * w[2],
            dweight: [d[0] * w[1] * w[2], w[0] * d[1] * w[2], w[0] * w[1] * d[2]],
        };
        out.len += 1;
    }
    out
}

/// Projects point p (x, y, z) onto plane `k` in grid order.
#[inline(always)]
fn project(p: [f32; 3], k: usize) -> [f32; 3] {
    let a = PLANE_AXES[k];
    [p[a[0]], p[a[1]], p[a[2]]]
}

/// Point `pt` of the flat coords [N, M, 3].
#[inline(always)]
fn point(coords: &[f32], pt: usize) -> [f32; 3] {
    [coords[pt * 3], coords[pt * 3 + 1], coords[pt * 3 + 2]]
}

/// Each of `mats` row-major [rows, cols] matrices → [cols, rows], in TILE × TILE tiles, one task per matrix.
fn transpose_each(src: &[f32], rows: usize, cols: usize) -> Vec<f32> {
    let size = (rows * cols).max(1);
    let mut out = vec![0.0f32; src.len()];
    out.par_chunks_mut(size).zip(src.par_chunks(size)).for_each(|(dst, src)| {
        for r0 in (0..rows).step_by(TILE) {
            for c0 in (0..cols).step_by(TILE) {
                // The inner loop runs along the longer side's stride-1 axis: a 16-row tile whose rows lie a
                // multiple of 4 KiB apart would otherwise map every access to one L1 set.
                if rows > cols {
                    for cc in c0..(c0 + TILE).min(cols) {
                        for r in r0..(r0 + TILE).min(rows) {
                            dst[cc * rows + r] = src[r * cols + cc];
                        }
                    }
                } else {
                    for r in r0..(r0 + TILE).min(rows) {
                        for cc in c0..(c0 + TILE).min(cols) {
                            dst[cc * rows + r] = src[r * cols + cc];
                        }
                    }
                }
            }
        }
    });
    out
}

/// Mean over the three planes of the trilinear samples of one point, added into `dst` \[C\].
#[inline(always)]
fn sample_point(cl: &[f32], p: [f32; 3], b: usize, dims: &GridDims, dst: &mut [f32]) {
    let (c, v) = (dims.c, dims.d * dims.h * dims.w);
    for k in 0..3 {
        let plane = &cl[(b * 3 + k) * v * c..(b * 3 + k + 1) * v * c];
        for cr in corners(project(p, k), dims).iter() {
            let src = &plane[cr.voxel * c..(cr.voxel + 1) * c];
            for (o, s) in dst.iter_mut().zip(src) {
                *o += cr.weight * s;
            }
        }
    }
    for o in dst.iter_mut() {
        *o /= 3.0;
    }
}

/// CPU forward on host slices: planes [N·3, C, D, H, W], coords [N, M, 3] → [N, M, C].
pub fn forward_host(planes: &[f32], coords: &[f32], dims: GridDims) -> Vec<f32> {
    let GridDims { n, c, d, h, w, m } = dims;
    let cl = transpose_each(planes, c, d * h * w);
    let mut out = vec![0.0f32; n * m * c];
    out.par_chunks_mut(c * POINTS_PER_TASK).enumerate().for_each(|(task, rows)| {
        for (j, dst) in rows.chunks_exact_mut(c).enumerate() {
            let pt = task * POINTS_PER_TASK + j;
            sample_point(&cl, point(coords, pt), pt / m, &dims, dst);
        }
    });
    out
}

/// Scatters the gradients [M, C] of batch entry `b`'s points into the channels-last gradient of its plane `k`.
fn scatter_plane(coords: &[f32], grad: &[f32], b: usize, k: usize, dims: &GridDims, dst: &mut [f32]) {
    let (c, m) = (dims.c, dims.m);
    for j in 0..m {
        let pt = b * m + j;
        let g = &grad[pt * c..(pt + 1) * c];
        for cr in corners(project(point(coords, pt), k), dims).iter() {
            let wgt = cr.weight / 3.0;
            let cell = &mut dst[cr.voxel * c..(cr.voxel + 1) * c];
            for (o, gi) in cell.iter_mut().zip(g) {
                *o += wgt * gi;
            }
        }
    }
}

/// Σ aᵢbᵢ in eight interleaved partial sums (a strict left-to-right sum is one long dependency chain and cost
/// most of the backward), added pairwise at the end: a fixed order, so deterministic.
#[inline(always)]
fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut lanes = [0.0f32; 8];
    let (a8, b8) = (a.chunks_exact(8), b.chunks_exact(8));
    let (ra, rb) = (a8.remainder(), b8.remainder());
    for (x, y) in a8.zip(b8) {
        for l in 0..8 {
            lanes[l] += x[l] * y[l];
        }
    }
    for (l, (x, y)) in ra.iter().zip(rb).enumerate() {
        lanes[l] += x * y;
    }
    let quad = [lanes[0] + lanes[4], lanes[1] + lanes[5], lanes[2] + lanes[6], lanes[3] + lanes[7]];
    (quad[0] + quad[2]) + (quad[1] + quad[3])
}

/// The gradient of one point's coordinates: the corner-weight derivatives chained through the index scaling and
/// the projection, planes in order.
fn coord_gradient(cl: &[f32], p: [f32; 3], g: &[f32], b: usize, dims: &GridDims) -> [f32; 3] {
    let (c, v) = (dims.c, dims.d * dims.h * dims.w);
    let scale = [dims.w as f32 * 0.5, dims.h as f32 * 0.5, dims.d as f32 * 0.5];
    let mut out = [0.0f32; 3];
    for k in 0..3 {
        let plane = &cl[(b * 3 + k) * v * c..(b * 3 + k + 1) * v * c];
        let mut dg = [0.0f32; 3];
        for cr in corners(project(p, k), dims).iter() {
            let src = &plane[cr.voxel * c..(cr.voxel + 1) * c];
            let dot = dot(src, g);
            for a in 0..3 {
                dg[a] += cr.dweight[a] * dot;
            }
        }
        for a in 0..3 {
            out[PLANE_AXES[k][a]] += dg[a] * scale[a] / 3.0;
        }
    }
    out
}

/// CPU backward on host slices: (d planes [N·3, C, D, H, W], d coords [N, M, 3]).
pub fn backward_host(planes: &[f32], coords: &[f32], grad: &[f32], dims: GridDims) -> (Vec<f32>, Vec<f32>) {
    rayon::join(|| plane_gradient(coords, grad, dims), || coord_gradients(planes, coords, grad, dims))
}

/// The planes' part of [`backward_host`] alone, for samples at constant coordinates (the renderer's rays).
pub fn plane_gradient(coords: &[f32], grad: &[f32], dims: GridDims) -> Vec<f32> {
    let GridDims { n, c, d, h, w, .. } = dims;
    let v = d * h * w;
    let mut gcl = vec![0.0f32; n * 3 * v * c];
    gcl.par_chunks_mut((v * c).max(1))
        .enumerate()
        .for_each(|(bp, dst)| scatter_plane(coords, grad, bp / 3, bp % 3, &dims, dst));
    transpose_each(&gcl, v, c)
}

/// The coordinates' part of [`backward_host`]: d coords [N, M, 3].
fn coord_gradients(planes: &[f32], coords: &[f32], grad: &[f32], dims: GridDims) -> Vec<f32> {
    let GridDims { n, c, d, h, w, m } = dims;
    let cl = transpose_each(planes, c, d * h * w);
    let mut gcoords = vec![0.0f32; n * m * 3];
    gcoords.par_chunks_mut(3 * POINTS_PER_TASK).enumerate().for_each(|(task, rows)| {
        for (j, dst) in rows.chunks_exact_mut(3).enumerate() {
            let pt = task * POINTS_PER_TASK + j;
            let g = &grad[pt * c..(pt + 1) * c];
            dst.copy_from_slice(&coord_gradient(&cl, point(coords, pt), g, pt / m, &dims));
        }
    });
    gcoords
}
