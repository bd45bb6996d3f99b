//! What the dual discriminator looks at, and how it becomes one 7-channel image.
//!
//! PanoHead's `MaskDualDiscriminatorV2` takes the final image, the raw (neural-rendering resolution) image and the
//! mask. The raw image and the mask are resized to the image's size with PanoHead's `filtered_resizing`
//! (antialiased bilinear, align_corners false; for up-sampling that is plain bilinear), the mask is mapped to
//! 2·m − 1, and the three are concatenated along the channels. The transpose of that assembly splits a gradient
//! on the 7-channel input back into gradients on the three images at their own sizes (the R1 penalty's image,
//! raw-image and mask terms).

use burn::prelude::*;
use burn::tensor::TensorData;

use crate::prior::resize::{resize_bilinear, resize_matrix};
use crate::prior::SynthesisOutput;

/// The images one discriminator call sees (or gradients with respect to them, same shapes).
#[derive(Debug, Clone)]
pub struct DiscInput {
    /// Final image [N, C, R, R] in about [−1, 1].
    pub image: Tensor<4>,
    /// Raw image [N, C, r, r] at the neural rendering resolution.
    pub image_raw: Tensor<4>,
    /// Mask [N, 1, r, r] in about [0, 1].
    pub image_mask: Tensor<4>,
}

impl DiscInput {
    /// The generator's outputs as D sees them.
    pub fn from_synthesis(out: &SynthesisOutput) -> Self {
        Self { image: out.image.clone(), image_raw: out.image_raw.clone(), image_mask: out.image_mask.clone() }
    }

    /// The same images cut off from the autodiff graph.
    pub fn detach(&self) -> Self {
        Self {
            image: self.image.clone().detach(),
            image_raw: self.image_raw.clone().detach(),
            image_mask: self.image_mask.clone().detach(),
        }
    }

    /// cat(image, resize(raw), 2·resize(mask) − 1) along the channels: [N, 2C + 1, R, R].
    pub fn assemble(&self) -> Tensor<4> {
        let [_, _, h, w] = self.image.dims();
        let raw = resize_bilinear(self.image_raw.clone(), h, w, true);
        let seg = resize_bilinear(self.image_mask.clone(), h, w, true).mul_scalar(2.0).sub_scalar(1.0);
        Tensor::cat(vec![self.image.clone(), raw, seg], 1)
    }

    /// Splits d(loss)/d(assembled input) into d(loss)/d(each image), the images having the shapes of `self`.
    pub fn split_gradient(&self, g: Tensor<4>) -> DiscInput {
        let (c, c_raw) = (self.image.dims()[1], self.image_raw.dims()[1]);
        let c_mask = self.image_mask.dims()[1];
        let [_, _, rh, rw] = self.image_raw.dims();
        let [_, _, mh, mw] = self.image_mask.dims();
        let image = g.clone().narrow(1, 0, c);
        let raw = resize_transpose(g.clone().narrow(1, c, c_raw), rh, rw);
        let mask = resize_transpose(g.narrow(1, c + c_raw, c_mask), mh, mw).mul_scalar(2.0);
        DiscInput { image, image_raw: raw, image_mask: mask }
    }
}

/// The transpose of `resize_bilinear(·, H, W, antialias = true)` from [in_h, in_w]: g [N, C, H, W] →
/// [N, C, in_h, in_w], i.e. A_hᵀ · g · A_w with the resize's interpolation matrices.
pub fn resize_transpose(g: Tensor<4>, in_h: usize, in_w: usize) -> Tensor<4> {
    let [n, c, h, w] = g.dims();
    if h == in_h && w == in_w {
        return g;
    }
    let device = g.device();
    let matrix = |input: usize, output: usize| {
        Tensor::<2>::from_data(TensorData::new(resize_matrix(input, output, true), [output, input]), &device)
    };
    let (aw, ah) = (matrix(in_w, w), matrix(in_h, h));
    let y = g.reshape([n * c * h, w]).matmul(aw);
    let y = y.reshape([n * c, h, in_w]).swap_dims(1, 2).reshape([n * c * in_w, h]).matmul(ah);
    y.reshape([n * c, in_w, in_h]).swap_dims(1, 2).reshape([n, c, in_h, in_w])
}
