//! Registering the head model to a scan: a similarity transform and shape coefficients by a chamfer fit in burn.
//!
//! The scan is mapped into the head model's frame by `p ↦ s·p + t`. The initial guess matches the widths and puts
//! the tops of the heads together; then Adam minimises the symmetric point-to-point chamfer distance between the
//! transformed scan points (above the model's neck base) and the posed head vertices, with nearest neighbours
//! recomputed on the host every step and the loss differentiated by burn with respect to log s, t and the shape
//! coefficients (plus a small ridge on the coefficients).

use burn::prelude::*;
use glam::Vec3;

use crate::data::point_cloud::{bounds, nearest};
use crate::head::{vertices_to_host, HeadModel};

/// The fitted transform and identity.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Registration {
    /// Scale applied to the scan.
    pub scale: f32,
    /// Translation applied after scaling.
    pub translation: [f32; 3],
    /// Shape coefficients of the head model.
    pub shape: Vec<f32>,
    /// Root-mean-square chamfer distance at the end (metres).
    pub rms: f32,
}

impl Registration {
    /// Applies the similarity to a scan point.
    pub fn apply(&self, p: Vec3) -> Vec3 {
        p * self.scale + Vec3::from(self.translation)
    }
}

/// Fits `model` (its skin and eyes) to `points` (scan samples in scan units).
pub fn register(model: &HeadModel, points: &[Vec3], steps: usize) -> Registration {
    let device = model.device().clone();
    let template: Vec<Vec3> = model.arrays().v_template.iter().map(|p| Vec3::from(*p)).collect();
    let (s0, t0) = initial_similarity(&template, points);
    let n_shape = model.n_shape();
    let mut x: Vec<f32> = [s0.ln(), t0.x, t0.y, t0.z].into_iter().chain(std::iter::repeat_n(0.0, n_shape)).collect();
    let mut adam = Adam::new(x.len());
    let neck_base = template.iter().map(|p| p.y).fold(f32::MAX, f32::min) + 0.02;
    let mut rms = f32::NAN;
    for k in 0..steps {
        let (loss, grad) = chamfer_step(model, points, &x, neck_base, &device);
        rms = loss.sqrt();
        let decay = 1.0 - k as f32 / steps.max(1) as f32;
        adam.step(&mut x, &grad, 0.003 * (0.1 + 0.9 * decay));
    }
    Registration { scale: x[0].exp(), translation: [x[1], x[2], x[3]], shape: x[4..].to_vec(), rms }
}

/// Scale and translation that match the head widths and align the tops and the x/z centres. On a bust, the scan's
/// head is found first ([`head_part`]), so the shoulders do not set the scale.
fn initial_similarity(template: &[Vec3], points: &[Vec3]) -> (f32, Vec3) {
    let (hl, hh) = bounds(template);
    let head = head_part(points);
    let (sl, sh) = bounds(&head);
    let s = (hh.x - hl.x) / (sh.x - sl.x).max(1e-9);
    let centre = |lo: Vec3, hi: Vec3| Vec3::new((lo.x + hi.x) * 0.5, hi.y, (lo.z + hi.z) * 0.5);
    (s, centre(hl, hh) - centre(sl, sh) * s)
}

/// The points of the head of a scan that may continue into a neck and shoulders (+y up): walking down from the top
/// in slices of 2 % of the height, the head ends at the first slice whose width falls below 70 % of the widest slice
/// above it (the neck). A scan whose width never narrows that way is all head.
pub fn head_part(points: &[Vec3]) -> Vec<Vec3> {
    let (lo, hi) = points.iter().fold((f32::MAX, f32::MIN), |(lo, hi), p| (lo.min(p.y), hi.max(p.y)));
    let height = (hi - lo).max(1e-9);
    const SLICES: usize = 50;
    let mut extent = [(f32::MAX, f32::MIN); SLICES];
    for p in points {
        let k = (((hi - p.y) / height * SLICES as f32) as usize).min(SLICES - 1);
        extent[k] = (extent[k].0.min(p.x), extent[k].1.max(p.x));
    }
    let width = |k: usize| (extent[k].1 - extent[k].0).max(0.0);
    let mut widest = 0.0f32;
    let mut end = SLICES;
    for k in 0..SLICES {
        if extent[k].0 > extent[k].1 {
            continue;
        }
        // Skip the crown (a few narrow slices at the very top) before looking for the neck.
        if widest > 0.0 && k >= 5 && width(k) < 0.7 * widest {
            end = k;
            break;
        }
        widest = widest.max(width(k));
    }
    let bottom = hi - height * end as f32 / SLICES as f32;
    points.iter().copied().filter(|p| p.y >= bottom).collect()
}

/// One chamfer evaluation: the loss and its gradient with respect to `x` = [log s, t, shape].
fn chamfer_step(model: &HeadModel, points: &[Vec3], x: &[f32], neck_base: f32, device: &Device) -> (f32, Vec<f32>) {
    let n_shape = model.n_shape();
    let s = x[0].exp();
    let t = Vec3::new(x[1], x[2], x[3]);
    let mut params = model.zero_params(1);
    params.shape = Tensor::from_data(TensorData::new(x[4..].to_vec(), [1, n_shape]), device);
    let verts: Vec<Vec3> = vertices_to_host(model.forward(&params)).into_iter().map(Vec3::from).collect();
    let moved: Vec<Vec3> = points.iter().map(|p| *p * s + t).collect();
    let kept: Vec<usize> = (0..moved.len()).filter(|&i| moved[i].y > neck_base).collect();
    if kept.is_empty() {
        return (0.0, vec![0.0; x.len()]);
    }
    let scan_to_head: Vec<i64> = kept.iter().map(|&i| nearest(&verts, moved[i]).0 as i64).collect();
    let kept_pts: Vec<Vec3> = kept.iter().map(|&i| moved[i]).collect();
    let head_to_scan: Vec<i64> = verts.iter().map(|v| kept[nearest(&kept_pts, *v).0] as i64).collect();

    let leaf =
        |v: Vec<f32>, n: usize| Tensor::<2>::from_data(TensorData::new(v, [1, n]), device).autodiff().require_grad();
    let log_s = leaf(vec![x[0]], 1);
    let trans = leaf(vec![x[1], x[2], x[3]], 3);
    let shape = leaf(x[4..].to_vec(), n_shape);
    let mut p = model.zero_params(1);
    p.shape = shape.clone();
    let v = model.num_vertices();
    let head = model.forward(&p).reshape([v, 3]);
    let raw: Vec<f32> = points.iter().flat_map(glam::Vec3::to_array).collect();
    let scan =
        Tensor::<2>::from_data(TensorData::new(raw, [points.len(), 3]), device) * log_s.clone().exp() + trans.clone();
    let idx = |ix: Vec<i64>| Tensor::<1, Int>::from_data(TensorData::new(ix.clone(), [ix.len()]), device);
    let kept_idx = idx(kept.iter().map(|&i| i as i64).collect());
    let a = scan.clone().select(0, kept_idx) - head.clone().select(0, idx(scan_to_head));
    let b = head - scan.select(0, idx(head_to_scan));
    let loss = a.square().sum_dim(1).mean() + b.square().sum_dim(1).mean() + shape.clone().square().sum() * 1e-6;
    let value = loss.clone().into_scalar::<f32>();
    let grads = loss.backward();
    let g = |t: &Tensor<2>| {
        t.grad(&grads).map(|g| g.into_data().try_into_vec::<f32>().unwrap_or_default()).unwrap_or_default()
    };
    let mut grad = g(&log_s);
    grad.extend(g(&trans));
    grad.extend(g(&shape));
    grad.resize(x.len(), 0.0);
    (value * 0.5, grad)
}

/// A minimal Adam optimiser over a flat vector.
struct Adam {
    m: Vec<f32>,
    v: Vec<f32>,
    t: i32,
}

impl Adam {
    fn new(n: usize) -> Self {
        Self { m: vec![0.0; n], v: vec![0.0; n], t: 0 }
    }

    fn step(&mut self, x: &mut [f32], g: &[f32], lr: f32) {
        self.t += 1;
        let (b1, b2) = (0.9f32, 0.999f32);
        for i in 0..x.len() {
            self.m[i] = b1 * self.m[i] + (1.0 - b1) * g[i];
            self.v[i] = b2 * self.v[i] + (1.0 - b2) * g[i] * g[i];
            let mh = self.m[i] / (1.0 - b1.powi(self.t));
            let vh = self.v[i] / (1.0 - b2.powi(self.t));
            x[i] -= lr * mh / (vh.sqrt() + 1e-8);
        }
    }
}
