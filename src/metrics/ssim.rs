//! SSIM as 3DGS and GaussianAvatars compute it (docs/evaluation.md §2), on the host in f64.
//!
//! Per channel: local means, variances and covariance from the Gaussian window with zero padding (the 11×11 window
//! is separable, and zero padding stays exact under separation), the SSIM map, and the mean over all channels and
//! pixels. Images are clamped to [0, 1] like GA's evaluation does.

use super::window::{gaussian_window, C1, C2, WINDOW_SIZE};

/// SSIM of interleaved `height × width × channels` images (row-major pixels, channel fastest).
///
/// # Panics
/// When a slice does not hold `height·width·channels` values (a programming error, not bad input).
pub fn ssim(a: &[f32], b: &[f32], height: usize, width: usize, channels: usize) -> f64 {
    let n = height * width;
    assert_eq!(a.len(), n * channels, "ssim: first image has the wrong size");
    assert_eq!(b.len(), n * channels, "ssim: second image has the wrong size");
    let g = gaussian_window();
    let mut total = 0.0;
    for c in 0..channels {
        let x = channel_plane(a, c, channels);
        let y = channel_plane(b, c, channels);
        total += ssim_map_sum(&x, &y, height, width, &g);
    }
    total / (n * channels) as f64
}

/// One channel as a clamped f64 plane.
fn channel_plane(img: &[f32], c: usize, channels: usize) -> Vec<f64> {
    img.iter().skip(c).step_by(channels).map(|v| v.clamp(0.0, 1.0) as f64).collect()
}

/// Sum of the SSIM map of one channel.
fn ssim_map_sum(x: &[f64], y: &[f64], h: usize, w: usize, g: &[f64; WINDOW_SIZE]) -> f64 {
    let xx: Vec<f64> = x.iter().map(|v| v * v).collect();
    let yy: Vec<f64> = y.iter().map(|v| v * v).collect();
    let xy: Vec<f64> = x.iter().zip(y).map(|(a, b)| a * b).collect();
    let mu1 = blur(x, h, w, g);
    let mu2 = blur(y, h, w, g);
    let e11 = blur(&xx, h, w, g);
    let e22 = blur(&yy, h, w, g);
    let e12 = blur(&xy, h, w, g);
    let mut sum = 0.0;
    for i in 0..h * w {
        let (m1, m2) = (mu1[i], mu2[i]);
        let s11 = e11[i] - m1 * m1;
        let s22 = e22[i] - m2 * m2;
        let s12 = e12[i] - m1 * m2;
        sum += ((2.0 * m1 * m2 + C1) * (2.0 * s12 + C2)) / ((m1 * m1 + m2 * m2 + C1) * (s11 + s22 + C2));
    }
    sum
}

/// Same-size convolution with the separable window and zero padding.
fn blur(src: &[f64], h: usize, w: usize, g: &[f64; WINDOW_SIZE]) -> Vec<f64> {
    let r = (WINDOW_SIZE / 2) as isize;
    let mut rows = vec![0.0; h * w];
    for yy in 0..h {
        for xx in 0..w {
            let mut acc = 0.0;
            for (k, gk) in g.iter().enumerate() {
                let sx = xx as isize + k as isize - r;
                if sx >= 0 && (sx as usize) < w {
                    acc += gk * src[yy * w + sx as usize];
                }
            }
            rows[yy * w + xx] = acc;
        }
    }
    let mut out = vec![0.0; h * w];
    for yy in 0..h {
        for xx in 0..w {
            let mut acc = 0.0;
            for (k, gk) in g.iter().enumerate() {
                let sy = yy as isize + k as isize - r;
                if sy >= 0 && (sy as usize) < h {
                    acc += gk * rows[sy as usize * w + xx];
                }
            }
            out[yy * w + xx] = acc;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn identical_images_score_one() {
        let img: Vec<f32> = (0..16 * 12 * 3).map(|i| ((i * 37) % 101) as f32 / 100.0).collect();
        assert!((ssim(&img, &img, 12, 16, 3) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn single_pixel_matches_the_hand_computed_value() {
        // One pixel: the zero-padded window sees only its centre tap, weight c = g5², so μ = c·v,
        // σ² = c·v² − μ² and σ₁₂ = c·ab − μ₁μ₂.
        let (a, b) = (0.5f64, 0.25f64);
        let g5 = gaussian_window()[5];
        let c = g5 * g5;
        let (m1, m2) = (c * a, c * b);
        let s11 = c * a * a - m1 * m1;
        let s22 = c * b * b - m2 * m2;
        let s12 = c * a * b - m1 * m2;
        let expect = ((2.0 * m1 * m2 + C1) * (2.0 * s12 + C2)) / ((m1 * m1 + m2 * m2 + C1) * (s11 + s22 + C2));
        let got = ssim(&[a as f32], &[b as f32], 1, 1, 1);
        assert!((got - expect).abs() < 1e-12, "{got} vs {expect}");
    }
}
