//! The LPIPS-VGG16 trunk: torchvision's `vgg16().features[0:30]` cut into the five slices of `lpips`'
//! `pretrained_networks.vgg16` (taps relu1_2, relu2_2, relu3_3, relu4_3, relu5_3; 64, 128, 256, 512, 512 channels).

use super::trunk::{conv3, Layer, TrunkSpec};
use super::LpipsNet;

const POOL: Layer = Layer::MaxPool { kernel: 2, stride: 2 };

/// Thirteen 3×3 convolutions; a 2×2 max-pool opens every slice after the first.
pub const VGG16: TrunkSpec = TrunkSpec {
    net: LpipsNet::Vgg,
    slices: [
        &[conv3(0, 3, 64), conv3(2, 64, 64)],
        &[POOL, conv3(5, 64, 128), conv3(7, 128, 128)],
        &[POOL, conv3(10, 128, 256), conv3(12, 256, 256), conv3(14, 256, 256)],
        &[POOL, conv3(17, 256, 512), conv3(19, 512, 512), conv3(21, 512, 512)],
        &[POOL, conv3(24, 512, 512), conv3(26, 512, 512), conv3(28, 512, 512)],
    ],
};
