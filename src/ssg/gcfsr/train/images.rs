//! Image layouts between the population, the degradation and the network: planar \[3, S, S\] RGB (the population
//! and the network), interleaved height × width × channels (the MATLAB-style resize and the metrics), and the
//! network's \[N, 3, S, S\] tensors in \[−1, 1\].

use burn::prelude::*;

use crate::ssg::gcfsr::params::to_host;
use crate::ssg::gcfsr::HwcImage;

/// Planar \[C, S, S\] values as an interleaved image.
pub fn planar_to_hwc(planar: &[f32], side: usize, channels: usize) -> HwcImage {
    let n = side * side;
    let data = (0..n).flat_map(|p| (0..channels).map(move |c| planar[c * n + p])).collect();
    HwcImage { height: side, width: side, channels, data }
}

/// An interleaved image as planar \[C, H, W\] values.
pub fn hwc_to_planar(img: &HwcImage) -> Vec<f32> {
    let n = img.height * img.width;
    (0..img.channels).flat_map(|c| (0..n).map(move |p| img.data[p * img.channels + c])).collect()
}

/// Equal-sized RGB images in \[0, 1\] as one \[N, 3, H, W\] tensor in \[−1, 1\].
pub fn to_network(images: &[&HwcImage], device: &Device) -> Tensor<4> {
    let (h, w) = (images[0].height, images[0].width);
    let data: Vec<f32> = images.iter().flat_map(|im| hwc_to_planar(im)).map(|x| x * 2.0 - 1.0).collect();
    Tensor::from_data(TensorData::new(data, [images.len(), 3, h, w]), device)
}

/// A network output \[N, 3, H, W\] as images in \[0, 1\] (clamped).
pub fn from_network(t: Tensor<4>) -> Vec<HwcImage> {
    let [n, c, h, w] = t.dims();
    let values = to_host(t.clamp(-1.0, 1.0).add_scalar(1.0).mul_scalar(0.5));
    values.chunks_exact(c * h * w).take(n).map(|planar| planar_to_hwc(planar, h, c)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layouts_round_trip() {
        let planar: Vec<f32> = (0..12).map(|i| i as f32).collect();
        let img = planar_to_hwc(&planar, 2, 3);
        assert_eq!(&img.data[..3], &[0.0, 4.0, 8.0]);
        assert_eq!(hwc_to_planar(&img), planar);
    }
}
