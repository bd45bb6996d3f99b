//! Figures drawn with the `image` crate alone: the training curve (loss and PSNR against iterations) and contact
//! sheets of rendered frames. A tiny built-in 3×5 pixel font labels the axes, so no font file is needed.

use image::{Rgb, RgbImage};

use super::train::{CurvePoint, EvalPoint};

const WHITE: Rgb<u8> = Rgb([255, 255, 255]);
const BLACK: Rgb<u8> = Rgb([0, 0, 0]);
const GREY: Rgb<u8> = Rgb([210, 210, 210]);
const LOSS_COLOUR: Rgb<u8> = Rgb([200, 40, 40]);
const PSNR_COLOUR: Rgb<u8> = Rgb([40, 70, 200]);
const EVAL_COLOUR: Rgb<u8> = Rgb([20, 150, 60]);

/// Margins and size of the curve plot.
const WIDTH: u32 = 900;
const HEIGHT: u32 = 420;
const LEFT: u32 = 70;
const RIGHT: u32 = 70;
const TOP: u32 = 30;
const BOTTOM: u32 = 40;

/// Draws the training curve: loss (red, log scale, left axis), training PSNR (blue, right axis) and validation
/// PSNR (green squares, right axis) against the iteration.
pub fn training_curve(curve: &[CurvePoint], evals: &[EvalPoint], iterations: u64) -> RgbImage {
    let mut img = RgbImage::from_pixel(WIDTH, HEIGHT, WHITE);
    let (x0, x1, y0, y1) = (LEFT, WIDTH - RIGHT, TOP, HEIGHT - BOTTOM);
    for i in 0..=4 {
        let y = y0 + (y1 - y0) * i / 4;
        hline(&mut img, x0, x1, y, GREY);
    }
    vline(&mut img, x0, y0, y1, BLACK);
    vline(&mut img, x1, y0, y1, BLACK);
    hline(&mut img, x0, x1, y1, BLACK);
    let max_step = iterations.max(curve.last().map_or(1, |p| p.step)).max(1) as f64;
    let px = |step: u64| x0 as f64 + (x1 - x0) as f64 * step as f64 / max_step;

    let losses: Vec<f64> = curve.iter().map(|p| p.loss).filter(|l| l.is_finite() && *l > 0.0).collect();
    let (lmin, lmax) = range(losses.iter().map(|l| l.log10()));
    let psnrs = curve.iter().map(|p| p.psnr).chain(evals.iter().map(|e| e.psnr)).filter(|p| p.is_finite());
    let (pmin, pmax) = range(psnrs);
    let py = |v: f64, lo: f64, hi: f64| y1 as f64 - (y1 - y0) as f64 * (v - lo) / (hi - lo);

    let loss_pts: Vec<(f64, f64)> = curve
        .iter()
        .filter(|p| p.loss.is_finite() && p.loss > 0.0)
        .map(|p| (px(p.step), py(p.loss.log10(), lmin, lmax)))
        .collect();
    polyline(&mut img, &loss_pts, LOSS_COLOUR);
    let psnr_pts: Vec<(f64, f64)> =
        curve.iter().filter(|p| p.psnr.is_finite()).map(|p| (px(p.step), py(p.psnr, pmin, pmax))).collect();
    polyline(&mut img, &psnr_pts, PSNR_COLOUR);
    for e in evals.iter().filter(|e| e.psnr.is_finite()) {
        square(&mut img, px(e.step), py(e.psnr, pmin, pmax), 3, EVAL_COLOUR);
    }

    text(&mut img, 4, y0 - 2, &format!("{:.3}", 10f64.powf(lmax)), LOSS_COLOUR);
    text(&mut img, 4, y1 - 8, &format!("{:.3}", 10f64.powf(lmin)), LOSS_COLOUR);
    text(&mut img, 4, 6, "LOSS LOG", LOSS_COLOUR);
    text(&mut img, x1 + 6, y0 - 2, &format!("{pmax:.1}"), PSNR_COLOUR);
    text(&mut img, x1 + 6, y1 - 8, &format!("{pmin:.1}"), PSNR_COLOUR);
    text(&mut img, x1 - 20, 6, "PSNR DB", PSNR_COLOUR);
    text(&mut img, x1 - 120, 6, "VAL", EVAL_COLOUR);
    text(&mut img, x0, y1 + 8, "0", BLACK);
    text(&mut img, x1 - 40, y1 + 8, &format!("{}", max_step as u64), BLACK);
    text(&mut img, (x0 + x1) / 2 - 20, y1 + 8, "ITER", BLACK);
    img
}

/// Tiles `frames` (all the same size) into a grid with `columns` columns.
pub fn contact_sheet(frames: &[RgbImage], columns: u32) -> RgbImage {
    let Some(first) = frames.first() else { return RgbImage::new(1, 1) };
    let (w, h) = first.dimensions();
    let columns = columns.clamp(1, frames.len() as u32);
    let rows = (frames.len() as u32).div_ceil(columns);
    let mut sheet = RgbImage::from_pixel(w * columns, h * rows, WHITE);
    for (i, f) in frames.iter().enumerate() {
        let (cx, cy) = ((i as u32 % columns) * w, (i as u32 / columns) * h);
        image::imageops::overlay(&mut sheet, f, cx as i64, cy as i64);
    }
    sheet
}

/// An \[H,W,3\] float image in \[0,1\] as 8-bit RGB.
pub fn to_rgb8(data: &[f32], width: u32, height: u32) -> RgbImage {
    let bytes: Vec<u8> = data.iter().map(|v| (v.clamp(0.0, 1.0) * 255.0 + 0.5) as u8).collect();
    RgbImage::from_raw(width, height, bytes).unwrap_or_else(|| RgbImage::new(width, height))
}

fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(1e-6);
    (lo - pad, hi + pad)
}

fn put(img: &mut RgbImage, x: i64, y: i64, c: Rgb<u8>) {
    if x >= 0 && y >= 0 && (x as u32) < img.width() && (y as u32) < img.height() {
        img.put_pixel(x as u32, y as u32, c);
    }
}

fn hline(img: &mut RgbImage, x0: u32, x1: u32, y: u32, c: Rgb<u8>) {
    (x0..=x1).for_each(|x| put(img, x as i64, y as i64, c));
}

fn vline(img: &mut RgbImage, x: u32, y0: u32, y1: u32, c: Rgb<u8>) {
    (y0..=y1).for_each(|y| put(img, x as i64, y as i64, c));
}

fn square(img: &mut RgbImage, x: f64, y: f64, r: i64, c: Rgb<u8>) {
    let (x, y) = (x.round() as i64, y.round() as i64);
    for dy in -r..=r {
        for dx in -r..=r {
            put(img, x + dx, y + dy, c);
        }
    }
}

/// Two-pixel-wide line segments through the points.
fn polyline(img: &mut RgbImage, pts: &[(f64, f64)], c: Rgb<u8>) {
    if pts.len() == 1 {
        square(img, pts[0].0, pts[0].1, 1, c);
    }
    for w in pts.windows(2) {
        let ((ax, ay), (bx, by)) = (w[0], w[1]);
        let n = ((bx - ax).abs().max((by - ay).abs()).ceil() as usize).max(1);
        for i in 0..=n {
            let t = i as f64 / n as f64;
            let (x, y) = ((ax + (bx - ax) * t).round() as i64, (ay + (by - ay) * t).round() as i64);
            put(img, x, y, c);
            put(img, x, y + 1, c);
        }
    }
}

/// 3×5 glyphs, one bit per pixel, rows top to bottom, 3 bits per row (MSB left).
fn glyph(ch: char) -> Option<[u8; 5]> {
    Some(match ch {
        '0' => [7, 5, 5, 5, 7],
        '1' => [2, 6, 2, 2, 7],
        '2' => [7, 1, 7, 4, 7],
        '3' => [7, 1, 7, 1, 7],
        '4' => [5, 5, 7, 1, 1],
        '5' => [7, 4, 7, 1, 7],
        '6' => [7, 4, 7, 5, 7],
        '7' => [7, 1, 1, 1, 1],
        '8' => [7, 5, 7, 5, 7],
        '9' => [7, 5, 7, 1, 7],
        '.' => [0, 0, 0, 0, 2],
        '-' => [0, 0, 7, 0, 0],
        'A' => [2, 5, 7, 5, 5],
        'B' => [6, 5, 6, 5, 6],
        'D' => [6, 5, 5, 5, 6],
        'E' => [7, 4, 6, 4, 7],
        'G' => [7, 4, 5, 5, 7],
        'I' => [7, 2, 2, 2, 7],
        'L' => [4, 4, 4, 4, 7],
        'N' => [5, 7, 7, 7, 5],
        'O' => [7, 5, 5, 5, 7],
        'P' => [7, 5, 7, 4, 4],
        'R' => [6, 5, 6, 5, 5],
        'S' => [7, 4, 7, 1, 7],
        'T' => [7, 2, 2, 2, 2],
        'V' => [5, 5, 5, 5, 2],
        ' ' => [0, 0, 0, 0, 0],
        _ => return None,
    })
}

/// Draws `s` at (x, y) with 2× scaled glyphs (6×10 px per character plus spacing).
fn text(img: &mut RgbImage, x: u32, y: u32, s: &str, c: Rgb<u8>) {
    const SCALE: i64 = 2;
    for (i, ch) in s.chars().enumerate() {
        let Some(rows) = glyph(ch.to_ascii_uppercase()) else { continue };
        let ox = x as i64 + i as i64 * 4 * SCALE;
        for (r, bits) in rows.iter().enumerate() {
            for col in 0..3 {
                if bits & (4 >> col) != 0 {
                    for dy in 0..SCALE {
                        for dx in 0..SCALE {
                            put(img, ox + col * SCALE + dx, y as i64 + r as i64 * SCALE + dy, c);
                        }
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn curve_draws_lines_in_both_colours() {
        let curve: Vec<CurvePoint> = (1..=20)
            .map(|i| CurvePoint { step: i * 10, loss: 1.0 / i as f64, psnr: 10.0 + i as f64, gaussians: 5 })
            .collect();
        let evals = [EvalPoint { step: 100, psnr: 20.0 }];
        let img = training_curve(&curve, &evals, 200);
        assert_eq!(img.dimensions(), (WIDTH, HEIGHT));
        let count = |c: Rgb<u8>| img.pixels().filter(|p| **p == c).count();
        assert!(count(LOSS_COLOUR) > 100 && count(PSNR_COLOUR) > 100 && count(EVAL_COLOUR) > 10);
    }

    #[test]
    fn contact_sheet_tiles_frames() {
        let frames: Vec<RgbImage> = (0..5).map(|i| RgbImage::from_pixel(4, 3, Rgb([i * 40, 0, 0]))).collect();
        let sheet = contact_sheet(&frames, 3);
        assert_eq!(sheet.dimensions(), (12, 6));
        assert_eq!(sheet.get_pixel(5, 4), &Rgb([160, 0, 0]));
        assert_eq!(sheet.get_pixel(9, 4), &WHITE);
        assert_eq!(sheet.get_pixel(0, 0), &Rgb([0, 0, 0]));
    }
}
