//! Tri-grid sampling: PanoHead's 5-D trilinear `grid_sample` on three feature volumes, averaged over the planes, as
//! one differentiable burn op (CPU, WGSL, autodiff).
//!
//! The backbone's 288 channels are 3 planes × 32 features × depth 3 (channel = plane·96 + feature·3 + depth), i.e.
//! a [N·3, C, D, H, W] volume per plane. A point (x, y, z) in [−1, 1]³ (world coordinates × 2/box_warp) is projected
//! onto the planes keeping all three components, in grid_sample order (W, H, D): plane 0 → (x, y, z), plane 1 →
//! (x, z, y), plane 2 → (y, z, x). Each plane is sampled trilinearly with `align_corners = false`
//! (i = ((g + 1)·size − 1)/2) and zero padding (out-of-range corners contribute nothing, along depth too), and the
//! decoder's mean over the three planes is fused into the op: the output is [N, M, C].
//!
//! burn has no 3-D grid sample, so this is a `#[backend_extension]` op: CPU code for flex and ndarray (channels-last
//! copy of the volume, rayon over points; the backward scatters per plane), a WGSL kernel for wgpu (forward gather,
//! backward with compare-and-swap float atomics), and an `Autodiff` arm whose backward returns the gradients with
//! respect to the volume and the coordinates.

// burn-ndarray is deprecated upstream; the design keeps it selectable, so its backend is named here on purpose.
#![allow(deprecated)]

use burn::backend::{backend_extension, tensor::FloatTensor, Dispatch, TensorMetadata};
use burn::prelude::*;
use burn::tensor::TensorData;
use rayon::prelude::*;

/// The three projections (grid order W, H, D) as indices into (x, y, z).
pub const PLANE_AXES: [[usize; 3]; 3] = [[0, 1, 2], [0, 2, 1], [1, 2, 0]];

/// The tri-grid op each backend implements: host code for flex and ndarray, WGSL for wgpu, and an autodiff arm.
#[allow(deprecated)]
#[backend_extension(Cube, Flex, NdArray, Autodiff)]
pub trait TrigridOps: burn::backend::Backend {
    /// planes [N·3, C, D, H, W], coords [N, M, 3] in [−1, 1] → mean plane features [N, M, C].
    fn trigrid_sample(planes: FloatTensor<Self>, coords: FloatTensor<Self>) -> FloatTensor<Self>;
    /// Gradients (d planes, d coords) for an output gradient [N, M, C].
    fn trigrid_sample_backward(
        planes: FloatTensor<Self>,
        coords: FloatTensor<Self>,
        grad: FloatTensor<Self>,
    ) -> (FloatTensor<Self>, FloatTensor<Self>);
}

/// Samples the tri-grid: planes [N·3, C, D, H, W], coords [N, M, 3] (already scaled to [−1, 1]) → [N, M, C].
pub fn trigrid_sample(planes: Tensor<5>, coords: Tensor<3>) -> Tensor<3> {
    Tensor::from_dispatch(Dispatch::trigrid_sample(planes.into_dispatch(), coords.into_dispatch()))
}

/// Volume and point sizes of one call.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GridDims {
    /// Batch size N (the planes hold N·3 volumes).
    pub n: usize,
    /// Features per plane C.
    pub c: usize,
    /// Depth D of each plane volume.
    pub d: usize,
    /// Height H of each plane volume.
    pub h: usize,
    /// Width W of each plane volume.
    pub w: usize,
    /// Points per batch entry M.
    pub m: usize,
}

impl GridDims {
    /// Sizes from the planes [N·3, C, D, H, W] and coords [N, M, 3] shapes.
    pub fn from_shapes(planes: &[usize], coords: &[usize]) -> Self {
        assert_eq!(planes.len(), 5, "trigrid planes must be [N*3, C, D, H, W]");
        assert_eq!(coords.len(), 3, "trigrid coords must be [N, M, 3]");
        assert_eq!(planes[0], coords[0] * 3, "planes batch must be 3 × coords batch");
        Self { n: coords[0], c: planes[1], d: planes[2], h: planes[3], w: planes[4], m: coords[1] }
    }
}

/// One trilinear corner: flat voxel index (within a plane, without channel) and weight, plus the weight's partial
/// derivatives with respect to the continuous indices (i_w, i_h, i_d).
#[derive(Debug, Clone, Copy)]
struct Corner {
    voxel: usize,
    weight: f32,
    dweight: [f32; 3],
}

/// The up-to-8 in-range corners of grid point g (grid order W, H, D), align_corners = false.
fn corners(g: [f32; 3], dims: &GridDims, out: &mut Vec<Corner>) {
    out.clear();
    let sizes = [dims.w, dims.h, dims.d];
    let mut base = [0i64; 3];
    let mut frac = [0f32; 3];
    for a in 0..3 {
        let i = ((g[a] + 1.0) * sizes[a] as f32 - 1.0) * 0.5;
        let f = i.floor();
        base[a] = f as i64;
        frac[a] = i - f;
    }
    if !frac.iter().all(|f| f.is_finite()) {
        return;
    }
    for corner in 0..8 {
        let off = [corner & 1, (corner >> 1) & 1, (corner >> 2) & 1];
        let mut idx = [0usize; 3];
        let mut inside = true;
        let mut fw = [0f32; 3];
        let mut dfw = [0f32; 3];
        for a in 0..3 {
            let i = base[a] + off[a] as i64;
            inside &= i >= 0 && i < sizes[a] as i64;
            idx[a] = i.max(0) as usize;
            fw[a] = if off[a] == 1 { frac[a] } else { 1.0 - frac[a] };
            dfw[a] = if off[a] == 1 { 1.0 } else { -1.0 };
        }
        if !inside {
            continue;
        }
        let voxel = (idx[2] * dims.h + idx[1]) * dims.w + idx[0];
        let weight = fw[0] * fw[1] * fw[2];
        let dweight = [dfw[0] * fw[1] * fw[2], fw[0] * dfw[1] * fw[2], fw[0] * fw[1] * dfw[2]];
        out.push(Corner { voxel, weight, dweight });
    }
}

/// Projects point p (x, y, z) onto plane `k` in grid order.
fn project(p: [f32; 3], k: usize) -> [f32; 3] {
    let a = PLANE_AXES[k];
    [p[a[0]], p[a[1]], p[a[2]]]
}

/// Planes [N·3, C, V] → channels-last [N·3, V, C] (V = D·H·W).
fn to_channels_last(planes: &[f32], np: usize, c: usize, v: usize) -> Vec<f32> {
    let mut out = vec![0.0f32; planes.len()];
    out.par_chunks_mut(v * c).enumerate().for_each(|(p, dst)| {
        let src = &planes[p * c * v..(p + 1) * c * v];
        for ch in 0..c {
            for vox in 0..v {
                dst[vox * c + ch] = src[ch * v + vox];
            }
        }
    });
    let _ = np;
    out
}

/// Channels-last [N·3, V, C] → [N·3, C, V].
fn from_channels_last(cl: &[f32], c: usize, v: usize) -> Vec<f32> {
    let mut out = vec![0.0f32; cl.len()];
    out.par_chunks_mut(v * c).enumerate().for_each(|(p, dst)| {
        let src = &cl[p * c * v..(p + 1) * c * v];
        for vox in 0..v {
            for ch in 0..c {
                dst[ch * v + vox] = src[vox * c + ch];
            }
        }
    });
    out
}

/// CPU forward on host slices: planes [N·3, C, D, H, W], coords [N, M, 3] → [N, M, C].
pub fn forward_host(planes: &[f32], coords: &[f32], dims: GridDims) -> Vec<f32> {
    let GridDims { n, c, d, h, w, m } = dims;
    let v = d * h * w;
    let cl = to_channels_last(planes, n * 3, c, v);
    let mut out = vec![0.0f32; n * m * c];
    out.par_chunks_mut(c).enumerate().for_each_init(Vec::new, |scratch, (pt, dst)| {
        let b = pt / m;
        let p = [coords[pt * 3], coords[pt * 3 + 1], coords[pt * 3 + 2]];
        for k in 0..3 {
            let plane = &cl[(b * 3 + k) * v * c..(b * 3 + k + 1) * v * c];
            corners(project(p, k), &dims, scratch);
            for cr in scratch.iter() {
                let src = &plane[cr.voxel * c..(cr.voxel + 1) * c];
                for (o, s) in dst.iter_mut().zip(src) {
                    *o += cr.weight * s;
                }
            }
        }
        for o in dst.iter_mut() {
            *o /= 3.0;
        }
    });
    out
}

/// CPU backward on host slices: (d planes [N·3, C, D, H, W], d coords [N, M, 3]).
pub fn backward_host(planes: &[f32], coords: &[f32], grad: &[f32], dims: GridDims) -> (Vec<f32>, Vec<f32>) {
    let GridDims { n, c, d, h, w, m } = dims;
    let v = d * h * w;
    let cl = to_channels_last(planes, n * 3, c, v);
    let scale = [w as f32 * 0.5, h as f32 * 0.5, d as f32 * 0.5];
    // d planes: one task per (batch, plane), each owning its slice of the channels-last gradient.
    let mut gcl = vec![0.0f32; n * 3 * v * c];
    gcl.par_chunks_mut(v * c).enumerate().for_each(|(bp, dst)| {
        let (b, k) = (bp / 3, bp % 3);
        let mut scratch = Vec::new();
        for j in 0..m {
            let pt = b * m + j;
            let p = [coords[pt * 3], coords[pt * 3 + 1], coords[pt * 3 + 2]];
            let g = &grad[pt * c..(pt + 1) * c];
            corners(project(p, k), &dims, &mut scratch);
            for cr in &scratch {
                let wgt = cr.weight / 3.0;
                let cell = &mut dst[cr.voxel * c..(cr.voxel + 1) * c];
                for (o, gi) in cell.iter_mut().zip(g) {
                    *o += wgt * gi;
                }
            }
        }
    });
    // d coords: per point, chain the corner-weight derivatives through the index scaling and the projection.
    let mut gcoords = vec![0.0f32; n * m * 3];
    gcoords.par_chunks_mut(3).enumerate().for_each_init(Vec::new, |scratch, (pt, dst)| {
        let b = pt / m;
        let p = [coords[pt * 3], coords[pt * 3 + 1], coords[pt * 3 + 2]];
        let g = &grad[pt * c..(pt + 1) * c];
        for k in 0..3 {
            let plane = &cl[(b * 3 + k) * v * c..(b * 3 + k + 1) * v * c];
            corners(project(p, k), &dims, scratch);
            let mut dg = [0.0f32; 3];
            for cr in scratch.iter() {
                let src = &plane[cr.voxel * c..(cr.voxel + 1) * c];
                let dot: f32 = src.iter().zip(g).map(|(s, gi)| s * gi).sum();
                for a in 0..3 {
                    dg[a] += cr.dweight[a] * dot;
                }
            }
            for a in 0..3 {
                dst[PLANE_AXES[k][a]] += dg[a] * scale[a] / 3.0;
            }
        }
    });
    (from_channels_last(&gcl, c, v), gcoords)
}

/// Reads a backend tensor to the host as f32.
pub(crate) fn read_host<B: burn::backend::Backend>(t: FloatTensor<B>) -> (Vec<usize>, Vec<f32>) {
    let shape = t.shape().to_vec();
    let data = burn::tensor::try_read_sync(B::float_into_data(t))
        .expect("synchronous read-back is supported on native platforms")
        .expect("tensor read-back failed");
    (shape, data.convert::<f32>().try_into_vec::<f32>().expect("f32 data"))
}

/// Uploads host f32 values as a backend tensor.
pub(crate) fn write_host<B: burn::backend::Backend>(
    data: Vec<f32>,
    shape: Vec<usize>,
    device: &burn::backend::tensor::Device<B>,
) -> FloatTensor<B> {
    B::float_from_data(TensorData::new(data, shape), device)
}

/// The host implementation for any backend (flex, ndarray; wgpu falls back to it only in tests of the fallback).
pub(crate) fn host_forward<B: burn::backend::Backend>(
    planes: FloatTensor<B>,
    coords: FloatTensor<B>,
) -> FloatTensor<B> {
    let device = planes.device();
    let (ps, pd) = read_host::<B>(planes);
    let (cs, cd) = read_host::<B>(coords);
    let dims = GridDims::from_shapes(&ps, &cs);
    write_host::<B>(forward_host(&pd, &cd, dims), vec![dims.n, dims.m, dims.c], &device)
}

/// Host backward for any backend.
pub(crate) fn host_backward<B: burn::backend::Backend>(
    planes: FloatTensor<B>,
    coords: FloatTensor<B>,
    grad: FloatTensor<B>,
) -> (FloatTensor<B>, FloatTensor<B>) {
    let device = planes.device();
    let (ps, pd) = read_host::<B>(planes);
    let (cs, cd) = read_host::<B>(coords);
    let (_, gd) = read_host::<B>(grad);
    let dims = GridDims::from_shapes(&ps, &cs);
    let (gp, gc) = backward_host(&pd, &cd, &gd, dims);
    (write_host::<B>(gp, ps, &device), write_host::<B>(gc, cs, &device))
}

impl TrigridOps for burn::backend::Flex {
    fn trigrid_sample(planes: FloatTensor<Self>, coords: FloatTensor<Self>) -> FloatTensor<Self> {
        host_forward::<Self>(planes, coords)
    }
    fn trigrid_sample_backward(
        planes: FloatTensor<Self>,
        coords: FloatTensor<Self>,
        grad: FloatTensor<Self>,
    ) -> (FloatTensor<Self>, FloatTensor<Self>) {
        host_backward::<Self>(planes, coords, grad)
    }
}

#[allow(deprecated)]
impl TrigridOps for burn::backend::NdArray {
    fn trigrid_sample(planes: FloatTensor<Self>, coords: FloatTensor<Self>) -> FloatTensor<Self> {
        host_forward::<Self>(planes, coords)
    }
    fn trigrid_sample_backward(
        planes: FloatTensor<Self>,
        coords: FloatTensor<Self>,
        grad: FloatTensor<Self>,
    ) -> (FloatTensor<Self>, FloatTensor<Self>) {
        host_backward::<Self>(planes, coords, grad)
    }
}

use burn::backend::autodiff::{
    checkpoint::{base::Checkpointer, strategy::CheckpointStrategy},
    grads::Gradients,
    ops::{Backward, Ops, OpsKind},
    Autodiff,
};

impl<B: TrigridOps, C: CheckpointStrategy> TrigridOps for Autodiff<B, C> {
    fn trigrid_sample(planes: FloatTensor<Self>, coords: FloatTensor<Self>) -> FloatTensor<Self> {
        #[derive(Debug)]
        struct TrigridBackward;
        impl<B: TrigridOps> Backward<B, 2> for TrigridBackward {
            type State = (FloatTensor<B>, FloatTensor<B>);
            fn backward(self, ops: Ops<Self::State, 2>, grads: &mut Gradients, _c: &mut Checkpointer) {
                let [node_planes, node_coords] = ops.parents;
                let grad = grads.consume::<B>(&ops.node);
                let (planes, coords) = ops.state;
                let (gp, gc) = B::trigrid_sample_backward(planes, coords, grad);
                if let Some(node) = node_planes {
                    grads.register::<B>(node.id, gp);
                }
                if let Some(node) = node_coords {
                    grads.register::<B>(node.id, gc);
                }
            }
        }
        let (planes, gp) = planes.into_parts();
        let (coords, gc) = coords.into_parts();
        match TrigridBackward.prepare::<C>([gp, gc]).compute_bound().stateful() {
            OpsKind::Tracked(prep) => {
                let out = B::trigrid_sample(planes.clone(), coords.clone());
                prep.finish((planes, coords), out)
            }
            OpsKind::UnTracked(prep) => prep.finish(B::trigrid_sample(planes, coords)),
        }
    }

    fn trigrid_sample_backward(
        planes: FloatTensor<Self>,
        coords: FloatTensor<Self>,
        grad: FloatTensor<Self>,
    ) -> (FloatTensor<Self>, FloatTensor<Self>) {
        // Second-order gradients are not supported: the results are constants of the graph.
        let (p, gp_guard) = planes.into_parts();
        let (c, gc_guard) = coords.into_parts();
        let (g, _) = grad.into_parts();
        let (gp, gc) = B::trigrid_sample_backward(p, c, g);
        (constant_output::<B, C>(gp_guard, gp), constant_output::<B, C>(gc_guard, gc))
    }
}

/// Wraps a primitive as an autodiff tensor whose backward propagates nothing.
fn constant_output<B: burn::backend::Backend, C: CheckpointStrategy>(
    guard: burn::backend::autodiff::ops::NodeGuard,
    out: FloatTensor<B>,
) -> FloatTensor<Autodiff<B, C>> {
    #[derive(Debug)]
    struct NoBackward;
    impl<B: burn::backend::Backend> Backward<B, 1> for NoBackward {
        type State = ();
        fn backward(self, _ops: Ops<Self::State, 1>, _grads: &mut Gradients, _c: &mut Checkpointer) {}
    }
    match NoBackward.prepare::<C>([guard]).compute_bound().stateful() {
        OpsKind::Tracked(prep) => prep.finish((), out),
        OpsKind::UnTracked(prep) => prep.finish(out),
    }
}
