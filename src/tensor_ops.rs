//! Tensor helpers that every backend computes the same way.
//!
//! [`select_rows`] is `Tensor::select(0, indices)` in pieces of at most [`SELECT_CHUNK`] indices. burn-wgpu 0.22's
//! backward of `select` (a scatter-add) launches one workgroup row per index and loses every index past 65 535,
//! so gradients through a large gather — the face frames of an avatar with more than 65 535 Gaussians, the
//! depth-sorting gather of the generator's ray marcher — came out wrong on wgpu while the forward was right.
//! Selecting in pieces keeps each backward launch under the limit; on the CPU backends it only regroups the
//! gradient's sums (rounding-level differences, still deterministic).
//!
//! [`box_downsample`] averages blocks of pixels: an image rendered `k` times finer and box-filtered is the pixel
//! integral a low-resolution camera records, which is how the generator's training images were made.

use burn::prelude::*;

/// Most indices one `select` call receives.
pub const SELECT_CHUNK: usize = 32_768;

/// `x.select(0, indices)`, in pieces of at most [`SELECT_CHUNK`] indices.
pub fn select_rows<const D: usize>(x: Tensor<D>, indices: Tensor<1, Int>) -> Tensor<D> {
    let n = indices.dims()[0];
    if n <= SELECT_CHUNK {
        return x.select(0, indices);
    }
    let parts = (0..n)
        .step_by(SELECT_CHUNK)
        .map(|start| x.clone().select(0, indices.clone().narrow(0, start, SELECT_CHUNK.min(n - start))))
        .collect();
    Tensor::cat(parts, 0)
}

/// Averages each `k`×`k` block of an \[H·k, W·k, C\] image into one pixel (`k` = 1 returns the image).
///
/// # Panics
/// If H or W is not a multiple of `k`.
pub fn box_downsample(image: Tensor<3>, k: usize) -> Tensor<3> {
    if k <= 1 {
        return image;
    }
    let [h, w, c] = image.dims();
    assert!(h % k == 0 && w % k == 0, "box_downsample: {h}x{w} is not a multiple of {k}");
    let (oh, ow) = (h / k, w / k);
    image.reshape([oh, k, ow, k, c]).mean_dim(3).mean_dim(1).reshape([oh, ow, c])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_downsample_averages_each_block_as_a_host_loop_does() {
        let (h, w, c, k) = (6, 9, 2, 3);
        let data: Vec<f32> = (0..h * w * c).map(|i| ((i * 37) % 101) as f32 / 7.0).collect();
        let image = Tensor::<3>::from_data(TensorData::new(data.clone(), [h, w, c]), &Device::flex());
        let out = box_downsample(image, k).try_into_vec_as::<f32>().unwrap();
        let (oh, ow) = (h / k, w / k);
        assert_eq!(out.len(), oh * ow * c);
        for (y, x, ch) in (0..oh).flat_map(|y| (0..ow).flat_map(move |x| (0..c).map(move |ch| (y, x, ch)))) {
            let mut sum = 0.0f64;
            for (dy, dx) in (0..k).flat_map(|dy| (0..k).map(move |dx| (dy, dx))) {
                sum += data[((y * k + dy) * w + x * k + dx) * c + ch] as f64;
            }
            let want = sum / (k * k) as f64;
            let got = out[(y * ow + x) * c + ch] as f64;
            assert!((got - want).abs() < 1e-5, "({y}, {x}, {ch}): {got} vs {want}");
        }
    }
}
