//! PSNR and SSIM against the reference values of docs/evaluation.md §7 (PerceptualSimilarity's example pair,
//! computed there with an independent float64 NumPy implementation), and the differentiable SSIM against the host one.

use avatarback::metrics::{psnr, ssim, ssim_tensor, PsnrMode};
use burn::prelude::*;

fn load(name: &str) -> (Vec<f32>, usize, usize) {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/perceptual_similarity").join(name);
    let img = image::open(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display())).to_rgb8();
    let (w, h) = img.dimensions();
    (img.as_raw().iter().map(|&v| v as f32 / 255.0).collect(), h as usize, w as usize)
}

#[test]
fn reference_pair_matches_the_published_values() {
    let (r, h, w) = load("ex_ref.png");
    // (image, SSIM, PSNR whole image, PSNR mean of channels)
    for (name, s, whole, mean) in [("ex_p0.png", 0.527240, 18.0455, 18.0614), ("ex_p1.png", 0.373431, 13.8675, 13.8926)]
    {
        let (p, ph, pw) = load(name);
        assert_eq!((ph, pw), (h, w));
        let got_ssim = ssim(&r, &p, h, w, 3);
        let got_whole = psnr(&r, &p, 3, PsnrMode::WholeImage);
        let got_mean = psnr(&r, &p, 3, PsnrMode::MeanOfChannels);
        assert!((got_ssim - s).abs() < 5e-6, "{name}: SSIM {got_ssim} vs {s}");
        assert!((got_whole - whole).abs() < 5e-4, "{name}: PSNR {got_whole} vs {whole}");
        assert!((got_mean - mean).abs() < 5e-4, "{name}: PSNR {got_mean} vs {mean}");
    }
}

#[test]
fn tensor_ssim_reproduces_the_reference_value() {
    #[allow(deprecated)]
    for device in [Device::flex(), Device::ndarray()] {
        tensor_ssim_on(&device);
    }
}

fn tensor_ssim_on(device: &Device) {
    let device = device.clone();
    let (r, h, w) = load("ex_ref.png");
    let (p, _, _) = load("ex_p0.png");
    let a = Tensor::<3>::from_data(TensorData::new(r, [h, w, 3]), &device);
    let b = Tensor::<3>::from_data(TensorData::new(p, [h, w, 3]), &device);
    let got = ssim_tensor(a, b).into_scalar::<f32>() as f64;
    assert!((got - 0.527240).abs() < 1e-4, "{got}");
}
