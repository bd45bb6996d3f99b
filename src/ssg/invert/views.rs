//! The views an inversion fits: an image, an optional mask and a camera label in the generator's frame, at the
//! generator's output resolution.
//!
//! Any view is brought to the generator's framing by reframing it onto the generator's camera orbit: the camera is
//! re-aimed at the pivot and moved along the line from the pivot to its centre to the orbit's radius, with PanoHead's
//! intrinsics (so the head fills the frame exactly as in the generator's training views, whatever the real camera's
//! distance and focal length), and the image is warped by the homography of the plane through the pivot facing the
//! new camera: each target pixel's ray meets that plane, and the point is looked up in the source image (bilinear).
//! Points off the plane shift by their parallax between the two centres of projection — for a head-sized object,
//! a camera at 1 m and the generator's 2.7-unit orbit, about 1–2 pixels at the edge of a 64² view. A camera already
//! on the orbit and aimed at the pivot is resampled exactly. Pixels that fall outside the source image become
//! background with a zero mask. Sources: PanoHead's `dataset.json` (`labels`: pairs of an
//! image name and its 25 values, PanoHead intrinsics; images are centre-cropped and resized, as PanoHead's projector
//! does with LANCZOS) or any OpenCV camera with a similarity into the generator frame.

use std::path::Path;

use glam::Mat4;
use image::imageops::FilterType;

use crate::error::input_error;
use crate::prior::camera::{cam2world_look_at, label, panohead_intrinsics, PANOHEAD_FOCAL};
use crate::splat::Camera;

/// One view to fit.
#[derive(Debug, Clone, PartialEq)]
pub struct InversionView {
    /// Where it came from (file name), for reports.
    pub name: String,
    /// Side in pixels.
    pub resolution: usize,
    /// Planar \[3, R, R\] RGB in \[−1, 1\].
    pub image: Vec<f32>,
    /// \[R, R\] coverage in \[0, 1\], when the view has a mask.
    pub mask: Option<Vec<f32>>,
    /// The 25-value label in the generator frame.
    pub label: [f32; 25],
}

/// Checks a label: 25 finite values with a proper rotation and PanoHead-style normalised intrinsics.
pub fn check_label(values: &[f64], source: &Path, what: &str) -> anyhow::Result<[f32; 25]> {
    if values.len() != 25 {
        return Err(input_error(source, format!("label of {what} has {} values, expected 25", values.len())));
    }
    if values.iter().any(|v| !v.is_finite()) {
        return Err(input_error(source, format!("label of {what} holds non-finite values")));
    }
    let mut label = [0.0f32; 25];
    for (d, s) in label.iter_mut().zip(values) {
        *d = *s as f32;
    }
    let c2w = Mat4::from_cols_array(&label[..16].try_into().expect("16 values")).transpose();
    if (c2w.determinant() - 1.0).abs() > 0.05 {
        return Err(input_error(source, format!("label of {what} has no rotation in its first 16 values")));
    }
    Ok(label)
}

/// Reads PanoHead's `dataset.json` and its images (beside it), resized to `resolution`; masks are read from
/// `masks` (same file names) when given.
pub fn load_panohead_dataset(
    json: &Path,
    masks: Option<&Path>,
    resolution: usize,
) -> anyhow::Result<Vec<InversionView>> {
    let text = std::fs::read_to_string(json).map_err(|e| input_error(json, format!("cannot read: {e}")))?;
    let value: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| input_error(json, format!("not JSON: {e}")))?;
    let entries =
        value.get("labels").and_then(|l| l.as_array()).ok_or_else(|| input_error(json, "no \"labels\" list"))?;
    if entries.is_empty() {
        return Err(input_error(json, "the \"labels\" list is empty"));
    }
    let dir = json.parent().unwrap_or(Path::new("."));
    entries
        .iter()
        .map(|entry| {
            let pair = entry.as_array().filter(|p| p.len() == 2);
            let name = pair
                .and_then(|p| p[0].as_str())
                .ok_or_else(|| input_error(json, "a label entry is not [name, values]"))?;
            let values: Vec<f64> = pair
                .and_then(|p| p[1].as_array())
                .map(|a| a.iter().map(|v| v.as_f64().unwrap_or(f64::NAN)).collect())
                .ok_or_else(|| input_error(json, format!("label of {name} is not a list")))?;
            let label = check_label(&values, json, name)?;
            let image = load_square(&dir.join(name), resolution)?;
            let mask = match masks {
                Some(m) => Some(load_square_mask(&m.join(name), resolution)?),
                None => None,
            };
            Ok(InversionView { name: name.to_string(), resolution, image, mask, label })
        })
        .collect()
}

fn open_image(path: &Path) -> anyhow::Result<image::DynamicImage> {
    image::open(path).map_err(|e| input_error(path, format!("cannot read image: {e}")))
}

fn centre_square(img: image::DynamicImage, resolution: usize) -> image::DynamicImage {
    let (w, h) = (img.width(), img.height());
    let side = w.min(h);
    let crop = img.crop_imm((w - side) / 2, (h - side) / 2, side, side);
    crop.resize_exact(resolution as u32, resolution as u32, FilterType::Lanczos3)
}

/// An image centre-cropped to a square and resized (LANCZOS) to `resolution`², as planar RGB in \[−1, 1\].
pub fn load_square(path: &Path, resolution: usize) -> anyhow::Result<Vec<f32>> {
    let rgb = centre_square(open_image(path)?, resolution).to_rgb32f();
    Ok(planar(&rgb, resolution).into_iter().map(|x| x * 2.0 - 1.0).collect())
}

fn load_square_mask(path: &Path, resolution: usize) -> anyhow::Result<Vec<f32>> {
    let mask = centre_square(open_image(path)?, resolution).to_luma32f();
    Ok(mask.into_raw())
}

fn planar(img: &image::Rgb32FImage, resolution: usize) -> Vec<f32> {
    let n = resolution * resolution;
    let mut out = vec![0.0; 3 * n];
    for (i, px) in img.pixels().enumerate() {
        for c in 0..3 {
            out[c * n + i] = px.0[c];
        }
    }
    out
}

/// Where the generator's orbit is: its pivot and radius in the generator frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Orbit {
    /// The point the cameras look at.
    pub pivot: glam::Vec3,
    /// Their distance from it.
    pub radius: f32,
}

/// A view from an OpenCV camera: the image (interleaved RGB in \[0, 1\], the camera's size) and optional mask,
/// reframed onto the generator's `orbit` at `resolution`² (module docs), the camera's world mapped into the
/// generator frame by the similarity `world_to_generator`.
#[allow(clippy::too_many_arguments)]
pub fn view_from_camera(
    name: &str,
    rgb: &[f32],
    mask: Option<&[f32]>,
    camera: &Camera,
    world_to_generator: Mat4,
    orbit: Orbit,
    resolution: usize,
    background: [f32; 3],
) -> InversionView {
    let (sw, sh) = (camera.width as usize, camera.height as usize);
    let generator_to_world = world_to_generator.inverse();
    let centre = world_to_generator.transform_point3(camera.world_to_camera.inverse().w_axis.truncate());
    let origin = orbit.pivot + orbit.radius * (centre - orbit.pivot).normalize();
    let c2w = cam2world_look_at(origin, orbit.pivot);
    let (right, down, forward) = (c2w.x_axis.truncate(), c2w.y_axis.truncate(), c2w.z_axis.truncate());
    let f_gen = PANOHEAD_FOCAL * resolution as f32;
    let c_gen = 0.5 * resolution as f32;
    let n = resolution * resolution;
    let mut image = vec![0.0; 3 * n];
    let mut coverage = vec![0.0; n];
    for y in 0..resolution {
        for x in 0..resolution {
            let ray = forward + right * ((x as f32 + 0.5 - c_gen) / f_gen) + down * ((y as f32 + 0.5 - c_gen) / f_gen);
            let on_plane = origin + ray * ((orbit.pivot - origin).dot(forward) / ray.dot(forward));
            let p = camera.world_to_camera.transform_point3(generator_to_world.transform_point3(on_plane));
            let i = y * resolution + x;
            let inside = if p.z > 1e-6 {
                let u = camera.fx * p.x / p.z + camera.cx - 0.5;
                let v = camera.fy * p.y / p.z + camera.cy - 0.5;
                bilinear_weights(u, v, sw, sh)
            } else {
                Vec::new()
            };
            let m = mask.map_or(1.0, |m| sample(&inside, |j| m[j]));
            let a = if inside.is_empty() { 0.0 } else { m };
            for c in 0..3 {
                let px = sample(&inside, |j| rgb[3 * j + c]);
                let value = if inside.is_empty() { background[c] } else { px * a + background[c] * (1.0 - a) };
                image[c * n + i] = value * 2.0 - 1.0;
            }
            coverage[i] = a;
        }
    }
    let label = label(c2w, panohead_intrinsics());
    InversionView { name: name.to_string(), resolution, image, mask: Some(coverage), label }
}

/// Bilinear taps (pixel index, weight) at pixel-centre coordinates (u, v); empty outside the image.
fn bilinear_weights(u: f32, v: f32, w: usize, h: usize) -> Vec<(usize, f32)> {
    if u < -0.5 || v < -0.5 || u > w as f32 - 0.5 || v > h as f32 - 0.5 {
        return Vec::new();
    }
    let (x0, y0) = (u.floor(), v.floor());
    let (fx, fy) = (u - x0, v - y0);
    let clamp = |x: f32, n: usize| (x.max(0.0) as usize).min(n - 1);
    let (xa, xb, ya, yb) = (clamp(x0, w), clamp(x0 + 1.0, w), clamp(y0, h), clamp(y0 + 1.0, h));
    vec![
        (ya * w + xa, (1.0 - fx) * (1.0 - fy)),
        (ya * w + xb, fx * (1.0 - fy)),
        (yb * w + xa, (1.0 - fx) * fy),
        (yb * w + xb, fx * fy),
    ]
}

fn sample(taps: &[(usize, f32)], value: impl Fn(usize) -> f32) -> f32 {
    taps.iter().map(|&(j, wt)| value(j) * wt).sum()
}
