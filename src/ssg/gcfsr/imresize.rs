//! MATLAB-compatible bicubic resizing, as BasicSR's `matlab_functions.imresize` computes it, which GCFSR's
//! inference uses to make (and re-enlarge) the low-resolution face.
//!
//! The image is resized one axis at a time, rows first, with the cubic kernel of a = −0.5. Down-scaling is
//! antialiased: the kernel is stretched by 1/scale (and its values multiplied by scale). Each output pixel x
//! (1-based) sits at u = x/scale + ½(1 − 1/scale) in input coordinates and reads ⌈kernel width⌉ + 2 taps from
//! ⌊u − width/2⌋ on, with weights normalised to sum 1; then, as BasicSR does, the first and last tap columns are
//! dropped when the first column holds a zero, or the last two when only the last one does (the columns dropped
//! are the all-zero ends of the support in practice). Pixels beyond the border are mirrored with the edge pixel
//! repeated. Arithmetic is f32, in BasicSR's order, so results agree with it to float rounding.

/// A host image in height × width × channels order, f32 values.
#[derive(Debug, Clone, PartialEq)]
pub struct HwcImage {
    /// Rows.
    pub height: usize,
    /// Columns.
    pub width: usize,
    /// Channels per pixel.
    pub channels: usize,
    /// Row-major values, channel fastest.
    pub data: Vec<f32>,
}

impl HwcImage {
    /// Wraps `data`; `None` when its length is not height·width·channels.
    pub fn new(height: usize, width: usize, channels: usize, data: Vec<f32>) -> Option<Self> {
        (data.len() == height * width * channels).then_some(Self { height, width, channels, data })
    }

    /// 8-bit values mapped to \[0, 1\] (x / 255, as after `cv2.imread` and the `/ 255.` of the inference script).
    pub fn from_u8(height: usize, width: usize, channels: usize, data: &[u8]) -> Option<Self> {
        Self::new(height, width, channels, data.iter().map(|&v| v as f32 / 255.0).collect())
    }
}

/// Resizes `img` by `scale` on both axes (output side ⌈n·scale⌉), antialiased when shrinking.
pub fn imresize(img: &HwcImage, scale: f64) -> HwcImage {
    let out_h = (img.height as f64 * scale).ceil() as usize;
    let out_w = (img.width as f64 * scale).ceil() as usize;
    let rows = ResizeTaps::new(out_h, scale);
    let cols = ResizeTaps::new(out_w, scale);
    let tall = resize_rows(img, &rows);
    resize_cols(&tall, &cols)
}

/// BasicSR's `cubic` (a = −0.5), in f32.
fn cubic(x: f32) -> f32 {
    let ax = x.abs();
    let (ax2, ax3) = (ax * ax, ax * ax * ax);
    if ax <= 1.0 {
        1.5 * ax3 - 2.5 * ax2 + 1.0
    } else if ax <= 2.0 {
        -0.5 * ax3 + 2.5 * ax2 - 4.0 * ax + 2.0
    } else {
        0.0
    }
}

/// The taps of every output sample along one axis.
#[derive(Debug, Clone)]
struct ResizeTaps {
    /// Taps per output sample.
    len: usize,
    /// 0-based input index of each output sample's first tap (may be outside the image).
    first: Vec<i64>,
    /// Weights, `len` per output sample.
    weights: Vec<f32>,
}

impl ResizeTaps {
    /// BasicSR's `calculate_weights_indices` for `out_len` output samples (the input length only matters when
    /// the taps are read, see [`ResizeTaps::tap`]).
    fn new(out_len: usize, scale: f64) -> Self {
        let antialias = scale < 1.0;
        let kernel_width = if antialias { 4.0 / scale } else { 4.0 };
        let p = kernel_width.ceil() as usize + 2;
        let (s, shift, half) = (scale as f32, (0.5 * (1.0 - 1.0 / scale)) as f32, (kernel_width / 2.0) as f32);
        let mut first = Vec::with_capacity(out_len);
        let mut weights = Vec::with_capacity(out_len * p);
        for x in 1..=out_len {
            let u = x as f32 / s + shift;
            let left = (u - half).floor();
            let row: Vec<f32> = (0..p)
                .map(|t| {
                    let d = u - (left + t as f32);
                    if antialias {
                        s * cubic(d * s)
                    } else {
                        cubic(d)
                    }
                })
                .collect();
            let sum: f32 = row.iter().sum();
            weights.extend(row.iter().map(|w| w / sum));
            first.push(left as i64 - 1);
        }
        Self { len: p, first, weights }.drop_zero_columns()
    }

    /// BasicSR's trimming of the tap columns (see the module notes).
    fn drop_zero_columns(self) -> Self {
        let p = self.len;
        let zeros_in = |col: usize| (0..self.first.len()).filter(|&i| self.weights[i * p + col] == 0.0).count();
        let (zero_first, zero_last) = (zeros_in(0) > 0, zeros_in(p - 1) > 0);
        if p < 3 || !(zero_first || zero_last) {
            return self;
        }
        let skip = usize::from(zero_first);
        let len = p - 2;
        let weights = self.weights.chunks(p).flat_map(|row| row[skip..skip + len].iter().copied()).collect();
        let first = self.first.iter().map(|f| f + skip as i64).collect();
        Self { len, first, weights }
    }

    /// Tap `t` of output `i`: (input index mirrored into 0..n, weight).
    fn tap(&self, i: usize, t: usize, n: usize) -> (usize, f32) {
        (mirror(self.first[i] + t as i64, n), self.weights[i * self.len + t])
    }
}

/// Index `i` mirrored into 0..n with the edge sample repeated (… 1 0 | 0 1 … n−1 | n−1 n−2 …).
fn mirror(i: i64, n: usize) -> usize {
    let n = n as i64;
    let period = 2 * n;
    let m = i.rem_euclid(period);
    (if m < n { m } else { period - 1 - m }) as usize
}

fn resize_rows(img: &HwcImage, taps: &ResizeTaps) -> HwcImage {
    let (w, c) = (img.width, img.channels);
    let out_h = taps.first.len();
    let mut data = vec![0.0f32; out_h * w * c];
    for i in 0..out_h {
        for t in 0..taps.len {
            let (src, wt) = taps.tap(i, t, img.height);
            let (dst_row, src_row) = (&mut data[i * w * c..(i + 1) * w * c], &img.data[src * w * c..(src + 1) * w * c]);
            for (d, s) in dst_row.iter_mut().zip(src_row) {
                *d += wt * s;
            }
        }
    }
    HwcImage { height: out_h, width: w, channels: c, data }
}

fn resize_cols(img: &HwcImage, taps: &ResizeTaps) -> HwcImage {
    let (h, c) = (img.height, img.channels);
    let out_w = taps.first.len();
    let mut data = vec![0.0f32; h * out_w * c];
    for y in 0..h {
        for j in 0..out_w {
            for t in 0..taps.len {
                let (src, wt) = taps.tap(j, t, img.width);
                for ch in 0..c {
                    data[(y * out_w + j) * c + ch] += wt * img.data[(y * img.width + src) * c + ch];
                }
            }
        }
    }
    HwcImage { height: h, width: out_w, channels: c, data }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mirror_repeats_the_edge() {
        let got: Vec<usize> = (-3..7).map(|i| mirror(i, 4)).collect();
        assert_eq!(got, [2, 1, 0, 0, 1, 2, 3, 3, 2, 1]);
    }

    #[test]
    fn taps_sum_to_one_and_a_constant_image_stays_constant() {
        for (n, scale) in [(64, 0.125), (8, 8.0), (10, 0.5), (7, 3.0), (9, 1.0 / 3.0)] {
            let taps = ResizeTaps::new((n as f64 * scale).ceil() as usize, scale);
            for row in taps.weights.chunks(taps.len) {
                assert!((row.iter().sum::<f32>() - 1.0).abs() < 1e-5);
            }
        }
        let img = HwcImage::new(5, 6, 2, vec![0.25; 60]).expect("sizes");
        let out = imresize(&img, 1.7);
        assert_eq!((out.height, out.width), (9, 11));
        assert!(out.data.iter().all(|v| (v - 0.25).abs() < 1e-6));
    }
}
