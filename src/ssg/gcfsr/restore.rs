//! A refiner applied to a generator's view: the raw (ray-marched) image enlarged to the output size by MATLAB-style
//! bicubic interpolation, rounded to 8 bits, then restored by GCFSR — the input distribution the built-in refiner
//! is trained on (`train-refiner`: low resolution → bicubic → refiner). Used by the `synthesize` stage and by
//! `eval-prior`, so both measure the same thing. [`restore_raw_in_graph`] is the same map inside the autodiff graph
//! (the joint refinement mode): the bicubic enlargement as two matrix products with the interpolation matrix of
//! [`imresize()`] itself, without the 8-bit rounding.

use burn::prelude::*;

use super::preprocess::{in_size_tensor, quantize_8bit};
use super::train::images::{planar_to_hwc, to_network};
use super::{imresize, Gcfsr, GcfsrKind, GcfsrNoise, HwcImage};

/// Restores a raw generator image `[1, 3, r, r]` in [−1, 1] to `[1, 3, res, res]` in [−1, 1] (detached: the
/// bicubic step runs on the host).
pub fn restore_raw(refiner: &Gcfsr, raw: Tensor<4>, res: usize) -> Result<Tensor<4>, super::GcfsrError> {
    let device = raw.device();
    let r = raw.dims()[3];
    let scale = res as f64 / r as f64;
    let unit = raw.detach().clamp(-1.0, 1.0).add_scalar(1.0).mul_scalar(0.5);
    let low = planar_to_hwc(&unit.try_into_vec_as::<f32>().expect("f32 image"), r, 3);
    let mut up = imresize(&low, scale);
    up.data.iter_mut().for_each(|x| *x = quantize_8bit(*x));
    let input = to_network(&[&up], &device);
    let in_size = match refiner.config.kind {
        GcfsrKind::Controllable => Some(in_size_tensor(&[scale as f32], &device)),
        GcfsrKind::Blind => None,
    };
    Ok(refiner.forward(input, in_size, &GcfsrNoise::Seeded(0))?.image)
}

/// The `[out, r]` matrix of MATLAB-style bicubic enlargement along one axis: row `i` holds the weights output pixel
/// `i` gives the `r` input pixels, read off [`imresize()`] applied to one impulse column per input pixel (the kernel
/// is separable, so one matrix serves both axes).
pub fn bicubic_matrix(r: usize, scale: f64) -> (usize, Vec<f32>) {
    let impulse = |k: usize| {
        let data = (0..r * r).map(|i| if i % r == k { 1.0 } else { 0.0 }).collect();
        HwcImage { width: r, height: r, channels: 1, data }
    };
    let first = imresize(&impulse(0), scale);
    let out = first.width;
    let mut m = vec![0.0f32; out * r];
    for k in 0..r {
        let up = if k == 0 { first.clone() } else { imresize(&impulse(k), scale) };
        for i in 0..out {
            m[i * r + k] = up.data[i];
        }
    }
    (out, m)
}

/// [`bicubic_matrix`] from `r` to `res` pixels as a tensor on `device`, for [`restore_raw_in_graph`].
pub fn bicubic_tensor(r: usize, res: usize, device: &Device) -> Tensor<2> {
    let (out, weights) = bicubic_matrix(r, res as f64 / r as f64);
    Tensor::from_data(TensorData::new(weights, [out, r]), device)
}

/// [`restore_raw`] inside the autodiff graph, with the enlargement `a` of [`bicubic_tensor`]: gradients reach the
/// raw image and the refiner's weights.
pub fn restore_raw_in_graph(refiner: &Gcfsr, raw: Tensor<4>, a: &Tensor<2>) -> Result<Tensor<4>, super::GcfsrError> {
    let device = raw.device();
    let [n, c, r, _] = raw.dims();
    let [out, cols] = a.dims();
    assert_eq!(cols, r, "the enlargement matrix is for {cols}² raw images, the generator's are {r}²");
    let scale = out as f64 / r as f64;
    let a = a.clone();
    let rows = a.clone().reshape([1, 1, out, r]).expand([n, c, out, r]);
    let cols = a.transpose().reshape([1, 1, r, out]).expand([n, c, r, out]);
    let unit = raw.clamp(-1.0, 1.0).add_scalar(1.0).mul_scalar(0.5);
    let up = rows.matmul(unit).matmul(cols).mul_scalar(2.0).sub_scalar(1.0);
    let in_size = match refiner.config.kind {
        GcfsrKind::Controllable => Some(in_size_tensor(&[scale as f32], &device)),
        GcfsrKind::Blind => None,
    };
    Ok(refiner.forward(up, in_size, &GcfsrNoise::Seeded(0))?.image)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bicubic_matrix_reproduces_imresize() {
        let r = 8;
        let img = HwcImage {
            width: r,
            height: r,
            channels: 1,
            data: (0..r * r).map(|i| ((i * 37 % 11) as f32) / 11.0).collect(),
        };
        let expected = imresize(&img, 2.0);
        let (out, a) = bicubic_matrix(r, 2.0);
        assert_eq!(out, expected.width);
        for y in 0..out {
            for x in 0..out {
                let mut v = 0.0f32;
                for i in 0..r {
                    for j in 0..r {
                        v += a[y * r + i] * img.data[i * r + j] * a[x * r + j];
                    }
                }
                assert!(
                    (v - expected.data[y * out + x]).abs() < 1e-5,
                    "({y}, {x}): {v} vs {}",
                    expected.data[y * out + x]
                );
            }
        }
    }
}
