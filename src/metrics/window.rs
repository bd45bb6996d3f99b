//! The SSIM window of 3DGS and GaussianAvatars: a normalised 1-D Gaussian of 11 taps with σ = 1.5, applied
//! separably (the 11×11 window is its outer product), with zero padding of 5 on every side.

/// Number of taps of the window.
pub const WINDOW_SIZE: usize = 11;
/// Standard deviation of the window in pixels.
pub const WINDOW_SIGMA: f64 = 1.5;
/// SSIM stabiliser for the means, (0.01·L)² with data range L = 1.
pub const C1: f64 = 0.01 * 0.01;
/// SSIM stabiliser for the variances, (0.03·L)² with data range L = 1.
pub const C2: f64 = 0.03 * 0.03;

/// The normalised 1-D window g\[x\] = exp(−(x − 5)²/(2σ²)) / Σ, x = 0..10.
pub fn gaussian_window() -> [f64; WINDOW_SIZE] {
    let centre = (WINDOW_SIZE / 2) as f64;
    let mut g = [0.0; WINDOW_SIZE];
    for (x, v) in g.iter_mut().enumerate() {
        let d = x as f64 - centre;
        *v = (-d * d / (2.0 * WINDOW_SIGMA * WINDOW_SIGMA)).exp();
    }
    let sum: f64 = g.iter().sum();
    g.iter_mut().for_each(|v| *v /= sum);
    g
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn window_matches_the_published_taps() {
        let g = gaussian_window();
        let expect = [0.00102838, 0.00759876, 0.03600077, 0.10936069, 0.21300554, 0.26601172];
        for (i, e) in expect.iter().enumerate() {
            assert!((g[i] - e).abs() < 1e-8, "tap {i}: {} vs {e}", g[i]);
            assert!((g[WINDOW_SIZE - 1 - i] - e).abs() < 1e-8);
        }
        assert!((g.iter().sum::<f64>() - 1.0).abs() < 1e-12);
    }
}
