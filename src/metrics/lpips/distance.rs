//! The LPIPS distance on a loaded network: input range and scaling layer, one trunk pass over both batches, unit
//! normalisation of each tap, weighted squared differences averaged over space, summed over the five taps.
//!
//! All of it is burn tensor ops, so on an autodiff device the distance is differentiable in both inputs. The
//! normalisation n(f) = f / (sqrt(Σ_c f²) + 1e-10) keeps the eps outside the sqrt as `lpips.normalize_tensor` does;
//! Σ_c f² is clamped below at 1e-30 before the sqrt, which changes no value (where it acts f is below 1e-15 and
//! divided by at least 1e-10) but keeps the gradient finite at pixels where every channel of a tap is zero.

use burn::prelude::*;

use super::{InputRange, Lpips};

/// The eps `lpips.normalize_tensor` adds to the channel norm.
pub const NORM_EPS: f32 = 1e-10;
/// Lower bound of Σ_c f² under the sqrt (for the gradient only; see the module documentation).
const NORM_FLOOR: f32 = 1e-30;

impl Lpips {
    /// The five raw trunk taps (after their ReLUs) of images x \[N, 3, H, W\] in [0, 1].
    ///
    /// # Panics
    /// When x is not \[N, 3, H, W\] with H and W at least [`Lpips::min_size`].
    pub fn tap_features(&self, x: Tensor<4>, range: InputRange) -> Vec<Tensor<4>> {
        self.check_input(x.dims());
        super::trunk::forward(&self.slices, self.scaling_layer(x, range))
    }

    /// The five per-tap terms of the distance between x0 and x1 (\[N, 3, H, W\] in [0, 1]), each \[N\]; they sum to
    /// [`Lpips::distance`].
    ///
    /// # Panics
    /// When the shapes differ, or as [`Lpips::tap_features`].
    pub fn per_layer(&self, x0: Tensor<4>, x1: Tensor<4>, range: InputRange) -> [Tensor<1>; 5] {
        assert_eq!(x0.dims(), x1.dims(), "LPIPS compares images of one shape");
        let n = x0.dims()[0];
        let taps = self.tap_features(Tensor::cat(vec![x0, x1], 0), range);
        let terms: Vec<Tensor<1>> = taps
            .into_iter()
            .zip(&self.lins)
            .map(|(f, w)| {
                let f = unit_normalise(f);
                let d = (f.clone().narrow(0, 0, n) - f.narrow(0, n, n)).square();
                weighted_spatial_mean(d, w)
            })
            .collect();
        terms.try_into().expect("five taps")
    }

    /// LPIPS between x0 and x1 (\[N, 3, H, W\] in [0, 1]): one distance per image pair, \[N\], differentiable.
    ///
    /// # Panics
    /// As [`Lpips::per_layer`].
    pub fn distance(&self, x0: Tensor<4>, x1: Tensor<4>, range: InputRange) -> Tensor<1> {
        let [a, b, c, d, e] = self.per_layer(x0, x1, range);
        a + b + c + d + e
    }

    /// LPIPS between two interleaved `height × width × 3` images in [0, 1] (how renders are held on the host).
    ///
    /// # Panics
    /// When a slice does not hold `height · width · 3` values, or the image is smaller than [`Lpips::min_size`].
    pub fn distance_rgb(&self, a: &[f32], b: &[f32], height: usize, width: usize, range: InputRange) -> f64 {
        let x0 = self.hwc_to_nchw(a, height, width);
        let x1 = self.hwc_to_nchw(b, height, width);
        self.distance(x0, x1, range).into_scalar::<f32>() as f64
    }

    fn hwc_to_nchw(&self, img: &[f32], height: usize, width: usize) -> Tensor<4> {
        assert_eq!(img.len(), height * width * 3, "an RGB image of {height}×{width} has {} values", height * width * 3);
        let t = Tensor::<4>::from_data(TensorData::new(img.to_vec(), [1, height, width, 3]), &self.device);
        t.permute([0, 3, 1, 2])
    }

    /// The input range, then x' = (x − shift) / scale.
    fn scaling_layer(&self, x: Tensor<4>, range: InputRange) -> Tensor<4> {
        let x = match range {
            InputRange::Neg1To1 => x.mul_scalar(2.0).sub_scalar(1.0),
            InputRange::ZeroOneQuirk => x,
        };
        (x - self.shift.clone()) / self.scale.clone()
    }

    fn check_input(&self, dims: [usize; 4]) {
        let [_, c, h, w] = dims;
        assert_eq!(c, 3, "LPIPS takes RGB images [N, 3, H, W]; got {dims:?}");
        assert!(
            h >= self.min_size && w >= self.min_size,
            "LPIPS-{} needs images of at least {m}×{m}; got {h}×{w}",
            self.net,
            m = self.min_size
        );
    }
}

/// f / (sqrt(Σ_c f²) + eps) per pixel of f \[N, C, H, W\].
pub fn unit_normalise(f: Tensor<4>) -> Tensor<4> {
    let norm = f.clone().square().sum_dim(1).clamp_min(NORM_FLOOR).sqrt().add_scalar(NORM_EPS);
    f / norm
}

/// mean_{h,w} Σ_c w_c·d\[n, c, h, w\] for d \[N, C, H, W\] and w \[1, C, 1, 1\] → \[N\].
fn weighted_spatial_mean(d: Tensor<4>, w: &Tensor<4>) -> Tensor<1> {
    let [n, _, h, wd] = d.dims();
    (d * w.clone()).sum_dim(1).reshape([n, h * wd]).mean_dim(1).reshape([n])
}
