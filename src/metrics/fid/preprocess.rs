//! The input preparation of pytorch-fid's `InceptionV3` (`resize_input=True, normalize_input=True`): images in
//! [0, 1] are resized to 299×299 with `F.interpolate(mode='bilinear', align_corners=False)` and no antialiasing,
//! then mapped to [−1, 1] by 2x − 1.
//!
//! FID values depend on this choice (torch-fidelity and clean-fid resize differently, see docs/evaluation.md §4.1);
//! pytorch-fid's is the one used and recorded. Down-sampling without antialiasing is what pytorch-fid does, even
//! though it aliases: the fixture's 512 → 299 case checks exactly that. The resize is the shared separable
//! matrix form of [`crate::prior::resize`], identical to PyTorch's for `align_corners=False` (the source
//! coordinate is computed in f64 here, in f32 in PyTorch: a difference below 1e-5).

use burn::prelude::*;
use burn::tensor::TensorData;

use super::error::FidError;
use crate::prior::resize::resize_bilinear;

/// The side of the square network input.
pub const INPUT_SIZE: usize = 299;

/// Images [N, 3, H, W] in [0, 1] → the network input [N, 3, 299, 299] in [−1, 1].
pub fn preprocess(images: Tensor<4>) -> Tensor<4> {
    resize_bilinear(images, INPUT_SIZE, INPUT_SIZE, false).mul_scalar(2.0).sub_scalar(1.0)
}

/// One interleaved RGB image (`height × width × 3` values in [0, 1], row-major) as a [1, 3, H, W] tensor;
/// `index` names the image in errors.
pub fn rgb_tensor(
    pixels: &[f32],
    height: usize,
    width: usize,
    index: usize,
    device: &Device,
) -> Result<Tensor<4>, FidError> {
    if height == 0 || width == 0 {
        return Err(FidError::Image { index, msg: format!("size {width}×{height} has no pixels") });
    }
    if pixels.len() != height * width * 3 {
        return Err(FidError::Image {
            index,
            msg: format!("{} values given; an RGB image of {width}×{height} has {}", pixels.len(), height * width * 3),
        });
    }
    let plane = height * width;
    let mut chw = vec![0.0f32; 3 * plane];
    for (p, rgb) in pixels.chunks_exact(3).enumerate() {
        for (c, v) in rgb.iter().enumerate() {
            chw[c * plane + p] = *v;
        }
    }
    Ok(Tensor::from_data(TensorData::new(chw, [1, 3, height, width]), device))
}
