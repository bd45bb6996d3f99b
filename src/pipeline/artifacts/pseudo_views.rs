//! The pseudo-view artifact: generated images of the subject at novel (back) views, each with its camera in the
//! avatar's frame, the timestep it supervises, the generator's foreground mask and where it was taken from.
//!
//! On disk: `views.json` (one entry per view: file names, camera as intrinsics plus the 16 floats of
//! world-to-camera, timestep, azimuth and pitch) beside `images/NNN.png` and `masks/NNN.png`. Cameras read back
//! bit for bit; images are 8-bit.

use std::path::Path;

use burn::prelude::*;
use glam::Mat4;
use image::{GrayImage, RgbImage};

use super::{read, read_json, write, write_json, ArtifactError};
use crate::avatar::train::View;
use crate::splat::Camera;

const INDEX: &str = "views.json";

/// One pseudo view.
#[derive(Debug, Clone, PartialEq)]
pub struct PseudoView {
    /// The image.
    pub image: RgbImage,
    /// Foreground mask (255 = head).
    pub mask: GrayImage,
    /// Camera in the avatar's (head-model) frame, OpenCV axes.
    pub camera: Camera,
    /// Timestep whose pose the view shows.
    pub timestep: usize,
    /// Azimuth in degrees (0 = front, 180 = back).
    pub azimuth_deg: f32,
    /// Pitch in degrees.
    pub pitch_deg: f32,
}

/// A set of pseudo views.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PseudoViews {
    /// The views, in order.
    pub views: Vec<PseudoView>,
}

#[derive(serde::Serialize, serde::Deserialize)]
struct Entry {
    image: String,
    mask: String,
    w: u32,
    h: u32,
    fx: f32,
    fy: f32,
    cx: f32,
    cy: f32,
    /// World-to-camera, column-major.
    world_to_camera: [f32; 16],
    timestep: usize,
    azimuth_deg: f32,
    pitch_deg: f32,
}

impl PseudoViews {
    /// Writes the views under `dir`.
    pub fn save(&self, dir: &Path) -> Result<(), ArtifactError> {
        let mut entries = Vec::with_capacity(self.views.len());
        for (i, v) in self.views.iter().enumerate() {
            let (image, mask) = (format!("images/{i:03}.png"), format!("masks/{i:03}.png"));
            write(&dir.join(&image), &png_bytes(&dir.join(&image), &v.image)?)?;
            write(&dir.join(&mask), &png_bytes(&dir.join(&mask), &v.mask)?)?;
            let c = &v.camera;
            entries.push(Entry {
                image,
                mask,
                w: c.width,
                h: c.height,
                fx: c.fx,
                fy: c.fy,
                cx: c.cx,
                cy: c.cy,
                world_to_camera: c.world_to_camera.to_cols_array(),
                timestep: v.timestep,
                azimuth_deg: v.azimuth_deg,
                pitch_deg: v.pitch_deg,
            });
        }
        write_json(&dir.join(INDEX), &entries)
    }

    /// Reads the views under `dir`; images whose size disagrees with their camera are errors.
    pub fn load(dir: &Path) -> Result<Self, ArtifactError> {
        let entries: Vec<Entry> = read_json(&dir.join(INDEX))?;
        let mut views = Vec::with_capacity(entries.len());
        for e in entries {
            let image = decode(&dir.join(&e.image))?.to_rgb8();
            let mask = decode(&dir.join(&e.mask))?.to_luma8();
            for (file, dims) in [(&e.image, image.dimensions()), (&e.mask, mask.dimensions())] {
                if dims != (e.w, e.h) {
                    let msg = format!("is {}x{}, its camera says {}x{}", dims.0, dims.1, e.w, e.h);
                    return Err(ArtifactError::malformed(&dir.join(file), msg));
                }
            }
            let camera = Camera {
                width: e.w,
                height: e.h,
                fx: e.fx,
                fy: e.fy,
                cx: e.cx,
                cy: e.cy,
                world_to_camera: Mat4::from_cols_array(&e.world_to_camera),
            };
            views.push(PseudoView {
                image,
                mask,
                camera,
                timestep: e.timestep,
                azimuth_deg: e.azimuth_deg,
                pitch_deg: e.pitch_deg,
            });
        }
        Ok(Self { views })
    }

    /// The views as training views on `device`, composited over `background` outside their masks.
    pub fn to_views(&self, device: &Device, background: [f32; 3]) -> Vec<View> {
        self.views
            .iter()
            .enumerate()
            .map(|(i, v)| {
                let (w, h) = v.image.dimensions();
                let mut data = Vec::with_capacity((w * h * 3) as usize);
                for (p, m) in v.image.pixels().zip(v.mask.pixels()) {
                    let a = m.0[0] as f32 / 255.0;
                    for (value, bg) in p.0.iter().zip(background) {
                        data.push(*value as f32 / 255.0 * a + bg * (1.0 - a));
                    }
                }
                let image = Tensor::<3>::from_data(TensorData::new(data, [h as usize, w as usize, 3]), device);
                View {
                    camera: v.camera,
                    timestep: v.timestep,
                    image,
                    name: format!("pseudo/{i:03} az {:.0}", v.azimuth_deg),
                }
            })
            .collect()
    }
}

fn png_bytes<P, C>(path: &Path, img: &image::ImageBuffer<P, C>) -> Result<Vec<u8>, ArtifactError>
where
    P: image::PixelWithColorType,
    [P::Subpixel]: image::EncodableLayout,
    C: std::ops::Deref<Target = [P::Subpixel]>,
{
    let mut bytes = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut bytes), image::ImageFormat::Png)
        .map_err(|e| ArtifactError::malformed(path, e))?;
    Ok(bytes)
}

fn decode(path: &Path) -> Result<image::DynamicImage, ArtifactError> {
    image::load_from_memory(&read(path)?).map_err(|e| ArtifactError::malformed(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec3;

    fn sample() -> PseudoViews {
        let views = (0..3)
            .map(|i| {
                let az = 90.0 + 45.0 * i as f32;
                let a = az.to_radians();
                let eye = Vec3::new(a.sin(), 0.1, a.cos()) * 1.1;
                PseudoView {
                    image: RgbImage::from_fn(12, 8, |x, y| image::Rgb([x as u8 * 20, y as u8 * 30, i as u8 * 70])),
                    mask: GrayImage::from_fn(12, 8, |x, _| image::Luma([if x < 6 { 255 } else { 0 }])),
                    camera: Camera::look_at(eye, Vec3::ZERO, Vec3::Y, 12, 8, 10.3, 10.3),
                    timestep: i,
                    azimuth_deg: az,
                    pitch_deg: -5.0,
                }
            })
            .collect();
        PseudoViews { views }
    }

    #[test]
    fn round_trip_is_exact() {
        let dir = tempfile::tempdir().unwrap();
        let p = sample();
        p.save(dir.path()).unwrap();
        assert_eq!(PseudoViews::load(dir.path()).unwrap(), p);
    }

    #[test]
    fn training_views_are_composited_over_the_background_outside_the_mask() {
        let p = sample();
        let views = p.to_views(&Device::flex(), [1.0, 1.0, 1.0]);
        let img = views[1].image.clone().try_into_vec_as::<f32>().unwrap();
        // Inside the mask: the pixel; outside: white.
        let px = p.views[1].image.get_pixel(2, 3).0;
        assert!((img[(3 * 12 + 2) * 3] - px[0] as f32 / 255.0).abs() < 1e-6);
        assert_eq!(&img[(3 * 12 + 9) * 3..(3 * 12 + 9) * 3 + 3], &[1.0, 1.0, 1.0]);
        assert_eq!(views[2].timestep, 2);
    }

    #[test]
    fn a_wrongly_sized_image_is_an_error_naming_it() {
        let dir = tempfile::tempdir().unwrap();
        sample().save(dir.path()).unwrap();
        RgbImage::new(5, 5).save(dir.path().join("images/001.png")).unwrap();
        let err = PseudoViews::load(dir.path()).unwrap_err().to_string();
        assert!(err.contains("001.png") && err.contains("5x5"), "{err}");
    }
}
