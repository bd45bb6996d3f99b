//! The LPIPS-AlexNet trunk: torchvision's `alexnet().features[0:12]` cut into the five slices of `lpips`'
//! `pretrained_networks.alexnet` (taps after relu1…relu5, 64, 192, 384, 256 and 256 channels).

use super::trunk::{conv3, Layer, TrunkSpec};
use super::LpipsNet;

/// conv1 11×11 stride 4 pad 2 | maxpool 3/2, conv2 5×5 pad 2 | maxpool 3/2, conv3 | conv4 | conv5.
pub const ALEXNET: TrunkSpec = TrunkSpec {
    net: LpipsNet::Alex,
    slices: [
        &[Layer::Conv { index: 0, cin: 3, cout: 64, kernel: 11, stride: 4, pad: 2 }],
        &[
            Layer::MaxPool { kernel: 3, stride: 2 },
            Layer::Conv { index: 3, cin: 64, cout: 192, kernel: 5, stride: 1, pad: 2 },
        ],
        &[Layer::MaxPool { kernel: 3, stride: 2 }, conv3(6, 192, 384)],
        &[conv3(8, 384, 256)],
        &[conv3(10, 256, 256)],
    ],
};
