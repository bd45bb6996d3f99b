//! The degradation the refiner learns to undo: what happens to a view when the generator renders it at a lower
//! resolution and enlarges it.
//!
//! A sharp S×S render is optionally blurred (a Gaussian of σ drawn from `blur_sigma`, in high-resolution pixels),
//! shrunk by 1/`scale` with MATLAB's antialiased bicubic [`imresize()`] (the prior ray-marches at S/2 and
//! super-resolves ×2), given optional Gaussian noise (σ drawn from `noise_sigma`, in \[0, 1\] units; no JPEG),
//! rounded to 8 bits, and enlarged back to S×S with the same bicubic, where GCFSR works (same size in and out,
//! conditioned on in_size = scale / 64). Each image's σs and noise come from a [`Degradation`] drawn from a seeded
//! generator, so a batch is a pure function of its seed.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::prior::weights::gaussian;
use crate::ssg::gcfsr::preprocess::quantize_8bit;
use crate::ssg::gcfsr::{imresize, HwcImage};

/// How sharp renders are degraded (stored in the refiner's metadata, so evaluation repeats it).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DegradationRecipe {
    /// The super-resolution factor: the low-resolution side is S / scale.
    pub scale: f32,
    /// Range of the Gaussian blur's σ before shrinking, in high-resolution pixels (\[0, 0\] = no blur).
    pub blur_sigma: [f32; 2],
    /// Range of the additive Gaussian noise's σ on the low-resolution image, in \[0, 1\] units (\[0, 0\] = none).
    pub noise_sigma: [f32; 2],
    /// Round the low-resolution image and the enlarged input to 8 bits (as an image file and GCFSR's
    /// preprocessing do).
    pub quantize: bool,
}

impl Default for DegradationRecipe {
    fn default() -> Self {
        Self { scale: 2.0, blur_sigma: [0.0, 0.8], noise_sigma: [0.0, 0.01], quantize: true }
    }
}

/// The degradation of one image.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Degradation {
    /// Blur σ in high-resolution pixels (below 0.05 = none).
    pub blur_sigma: f32,
    /// Noise σ in \[0, 1\] units.
    pub noise_sigma: f32,
    /// Seed of the noise image.
    pub noise_seed: u64,
}

/// A degraded view: the low-resolution image and its bicubic enlargement (the refiner's input).
#[derive(Debug, Clone, PartialEq)]
pub struct Degraded {
    /// \[S / scale\]² image.
    pub low: HwcImage,
    /// The low-resolution image enlarged back to S×S.
    pub bicubic: HwcImage,
}

impl DegradationRecipe {
    /// The first problem with the recipe for images of side `s`, as `field: what is wrong`.
    pub fn check(&self, s: usize) -> Result<(), String> {
        if !(self.scale >= 1.0 && self.scale <= s as f32 / 4.0) {
            return Err(format!("degradation.scale: {} is not in [1, {}]", self.scale, s / 4));
        }
        let low = (s as f64 / self.scale as f64).ceil();
        if (low * self.scale as f64).ceil() as usize != s {
            return Err(format!("degradation.scale: {s} / {} does not enlarge back to {s}", self.scale));
        }
        for (name, [lo, hi]) in [("blur_sigma", self.blur_sigma), ("noise_sigma", self.noise_sigma)] {
            if !(lo >= 0.0 && hi >= lo && hi.is_finite()) {
                return Err(format!("degradation.{name}: [{lo}, {hi}] is not a range of non-negative values"));
            }
        }
        Ok(())
    }

    /// Draws one image's degradation from `rng`.
    pub fn draw(&self, rng: &mut ChaCha8Rng) -> Degradation {
        let uniform = |rng: &mut ChaCha8Rng, [lo, hi]: [f32; 2]| if hi > lo { rng.random_range(lo..hi) } else { lo };
        let blur_sigma = uniform(rng, self.blur_sigma);
        let noise_sigma = uniform(rng, self.noise_sigma);
        Degradation { blur_sigma, noise_sigma, noise_seed: rng.random() }
    }

    /// Degrades the sharp image `hr` with `d`.
    pub fn apply(&self, hr: &HwcImage, d: &Degradation) -> Degraded {
        let blurred = if d.blur_sigma >= 0.05 { gaussian_blur(hr, d.blur_sigma) } else { hr.clone() };
        let mut low = imresize(&blurred, 1.0 / self.scale as f64);
        if d.noise_sigma > 0.0 {
            let mut rng = ChaCha8Rng::seed_from_u64(d.noise_seed);
            for x in &mut low.data {
                *x += d.noise_sigma * gaussian(&mut rng);
            }
        }
        if self.quantize {
            quantize(&mut low);
        }
        let mut bicubic = imresize(&low, self.scale as f64);
        if self.quantize {
            quantize(&mut bicubic);
        }
        Degraded { low, bicubic }
    }
}

fn quantize(img: &mut HwcImage) {
    for x in &mut img.data {
        *x = quantize_8bit(*x);
    }
}

/// The low-resolution image shown at `side`² by repeating pixels (what the low-resolution view holds, unsmoothed).
pub fn nearest_enlarge(low: &HwcImage, side: usize) -> HwcImage {
    let c = low.channels;
    let pick = |i: usize, n: usize| (i * n / side).min(n - 1);
    let mut data = Vec::with_capacity(side * side * c);
    for y in 0..side {
        for x in 0..side {
            let p = (pick(y, low.height) * low.width + pick(x, low.width)) * c;
            data.extend_from_slice(&low.data[p..p + c]);
        }
    }
    HwcImage { height: side, width: side, channels: c, data }
}

/// Separable Gaussian blur of σ pixels (taps to ±⌈3σ⌉, normalised), edges mirrored.
pub fn gaussian_blur(img: &HwcImage, sigma: f32) -> HwcImage {
    let radius = (3.0 * sigma).ceil() as i64;
    let taps: Vec<f32> = (-radius..=radius).map(|k| (-(k * k) as f32 / (2.0 * sigma * sigma)).exp()).collect();
    let sum: f32 = taps.iter().sum();
    let taps: Vec<f32> = taps.iter().map(|t| t / sum).collect();
    let (h, w, c) = (img.height, img.width, img.channels);
    let pass = |src: &[f32], along_x: bool| -> Vec<f32> {
        let mut out = vec![0.0; src.len()];
        for y in 0..h {
            for x in 0..w {
                for (k, t) in taps.iter().enumerate() {
                    let o = k as i64 - radius;
                    let (sy, sx) = if along_x { (y, mirror(x as i64 + o, w)) } else { (mirror(y as i64 + o, h), x) };
                    for ch in 0..c {
                        out[(y * w + x) * c + ch] += t * src[(sy * w + sx) * c + ch];
                    }
                }
            }
        }
        out
    };
    let data = pass(&pass(&img.data, true), false);
    HwcImage { height: h, width: w, channels: c, data }
}

/// Index `i` reflected into `0..n` (edge pixel repeated: −1 → 0, n → n − 1).
fn mirror(i: i64, n: usize) -> usize {
    let n = n as i64;
    let period = 2 * n;
    let m = i.rem_euclid(period);
    (if m < n { m } else { period - 1 - m }) as usize
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ramp(side: usize) -> HwcImage {
        let data = (0..side * side * 3).map(|i| ((i / 3) % side) as f32 / side as f32).collect();
        HwcImage { height: side, width: side, channels: 3, data }
    }

    #[test]
    fn the_input_is_the_low_resolution_image_enlarged_back() {
        let recipe = DegradationRecipe { blur_sigma: [0.0, 0.0], noise_sigma: [0.0, 0.0], ..Default::default() };
        let d = Degradation { blur_sigma: 0.0, noise_sigma: 0.0, noise_seed: 1 };
        let out = recipe.apply(&ramp(32), &d);
        assert_eq!((out.low.height, out.bicubic.height), (16, 32));
        let err: f32 = out.bicubic.data.iter().zip(&ramp(32).data).map(|(a, b)| (a - b).abs()).sum::<f32>()
            / out.bicubic.data.len() as f32;
        assert!(err < 0.02, "a ramp survives ×2 almost unchanged: {err}");
        assert!(out.bicubic.data.iter().all(|&x| (x * 255.0 - (x * 255.0).round()).abs() < 1e-4));
    }

    #[test]
    fn blur_keeps_a_constant_and_the_mean() {
        let flat = HwcImage { height: 8, width: 8, channels: 3, data: vec![0.25; 192] };
        assert!(gaussian_blur(&flat, 1.3).data.iter().all(|&x| (x - 0.25).abs() < 1e-6));
        let nearest = nearest_enlarge(&HwcImage { height: 2, width: 2, channels: 1, data: vec![0., 1., 2., 3.] }, 4);
        assert_eq!(nearest.data, vec![0., 0., 1., 1., 0., 0., 1., 1., 2., 2., 3., 3., 2., 2., 3., 3.]);
        assert_eq!((mirror(-1, 5), mirror(5, 5), mirror(-6, 5)), (0, 4, 4));
    }
}
