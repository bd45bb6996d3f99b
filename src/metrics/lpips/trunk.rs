//! The convolutional trunk of LPIPS as data: a [`TrunkSpec`] lists torchvision's `features` layers in five slices
//! (each slice ends at a tap), the loader turns it into [`Op`]s holding the weights, and [`forward`] runs them.
//!
//! One description serves both nets, so the key names (`net.slice{s}.{index}.weight`, the `features` index kept as
//! the `lpips` wrappers keep it), the expected shapes and the forward pass cannot drift apart. Every convolution is
//! followed by its ReLU; max-pools are unpadded and in floor mode, as in torchvision.

use burn::prelude::*;
use burn::tensor::activation::relu;
use burn::tensor::module::{conv2d, max_pool2d};
use burn::tensor::ops::{ConvOptions, MaxPoolOptions};

use super::LpipsNet;

/// One layer of a trunk description.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Layer {
    /// A convolution and the ReLU after it.
    Conv {
        /// Index in torchvision's `features`.
        index: usize,
        /// Input channels.
        cin: usize,
        /// Output channels.
        cout: usize,
        /// Square kernel size.
        kernel: usize,
        /// Stride on both axes.
        stride: usize,
        /// Zero padding on every side.
        pad: usize,
    },
    /// An unpadded floor-mode max-pool.
    MaxPool {
        /// Square window.
        kernel: usize,
        /// Stride on both axes.
        stride: usize,
    },
}

/// A 3×3 stride-1 pad-1 convolution (all of VGG16's, AlexNet's last three).
pub const fn conv3(index: usize, cin: usize, cout: usize) -> Layer {
    Layer::Conv { index, cin, cout, kernel: 3, stride: 1, pad: 1 }
}

/// A trunk: five slices of layers, each ending at a tap.
#[derive(Debug, Clone, Copy)]
pub struct TrunkSpec {
    /// Which trunk.
    pub net: LpipsNet,
    /// The slices, in order; the output of slice s is tap s.
    pub slices: [&'static [Layer]; 5],
}

impl TrunkSpec {
    /// The description of `net`.
    pub fn of(net: LpipsNet) -> &'static TrunkSpec {
        match net {
            LpipsNet::Alex => &super::alexnet::ALEXNET,
            LpipsNet::Vgg => &super::vgg::VGG16,
        }
    }

    /// Channels of the five taps (the widths of the linear heads).
    pub fn tap_channels(&self) -> [usize; 5] {
        self.slices.map(|slice| {
            slice
                .iter()
                .rev()
                .find_map(|l| match l {
                    Layer::Conv { cout, .. } => Some(*cout),
                    Layer::MaxPool { .. } => None,
                })
                .expect("every slice has a convolution")
        })
    }

    /// The convolutions with their state-dict prefixes (`net.slice{s}.{index}`), in order.
    pub fn convs(&self) -> Vec<(String, Layer)> {
        let mut out = Vec::new();
        for (s, slice) in self.slices.iter().enumerate() {
            for layer in *slice {
                if let Layer::Conv { index, .. } = layer {
                    out.push((format!("net.slice{}.{index}", s + 1), *layer));
                }
            }
        }
        out
    }

    /// The side of the last tap for an input side `size`, or `None` when some layer would have no output.
    pub fn output_size(&self, size: usize) -> Option<usize> {
        let mut s = size;
        for layer in self.slices.iter().flat_map(|slice| slice.iter()) {
            let (k, stride, pad) = match *layer {
                Layer::Conv { kernel, stride, pad, .. } => (kernel, stride, pad),
                Layer::MaxPool { kernel, stride } => (kernel, stride, 0),
            };
            if s + 2 * pad < k {
                return None;
            }
            s = (s + 2 * pad - k) / stride + 1;
        }
        Some(s)
    }

    /// The smallest input side every layer accepts.
    pub fn min_size(&self) -> usize {
        (1..).find(|&s| self.output_size(s).is_some()).expect("some size fits")
    }
}

/// A convolution with its weights.
#[derive(Debug, Clone)]
pub struct Conv {
    /// Weight \[out, in, k, k\].
    pub weight: Tensor<4>,
    /// Bias \[out\].
    pub bias: Tensor<1>,
    /// Stride on both axes.
    pub stride: usize,
    /// Zero padding on every side.
    pub pad: usize,
}

/// A layer with its weights, ready to run.
#[derive(Debug, Clone)]
pub enum Op {
    /// conv2d + bias, then ReLU.
    Conv(Box<Conv>),
    /// Max-pool without padding, floor mode.
    MaxPool {
        /// Square window.
        kernel: usize,
        /// Stride on both axes.
        stride: usize,
    },
}

impl Op {
    /// Applies the layer to x \[N, C, H, W\].
    pub fn apply(&self, x: Tensor<4>) -> Tensor<4> {
        match self {
            Op::Conv(c) => {
                let options = ConvOptions::new([c.stride; 2], [c.pad; 2], [1, 1], 1);
                relu(conv2d(x, c.weight.clone(), Some(c.bias.clone()), options))
            }
            Op::MaxPool { kernel, stride } => {
                max_pool2d(x, MaxPoolOptions::new([*kernel; 2]).with_stride([*stride; 2]))
            }
        }
    }
}

/// Runs the slices on x \[N, 3, H, W\] (already through the scaling layer) and returns the five taps.
pub fn forward(slices: &[Vec<Op>], x: Tensor<4>) -> Vec<Tensor<4>> {
    let mut taps = Vec::with_capacity(slices.len());
    let mut x = x;
    for slice in slices {
        for op in slice {
            x = op.apply(x);
        }
        taps.push(x.clone());
    }
    taps
}
