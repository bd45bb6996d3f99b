//! A CPU triangle rasteriser with a z-buffer, supersampling and deferred per-sample shading.
//!
//! The procedural capture needs ground-truth images of a textured mesh, not of Gaussians, so it has its own small
//! rasteriser: vertices are projected with the renderer's pinhole [`Camera`] (OpenCV axes, pixel centres at +0.5),
//! back faces are culled, triangles are binned into horizontal bands rendered in parallel with rayon, and each
//! band keeps the nearest triangle per sample with perspective-correct barycentrics. The caller's shader is then
//! evaluated once per covered sample, and `s×s` samples are averaged per pixel (antialiasing); the coverage is the
//! foreground alpha.

use glam::Vec3;
use rayon::prelude::*;

use crate::splat::Camera;

/// Pixel rows per parallel band.
const BAND_ROWS: u32 = 8;
/// Vertices closer than this to the camera plane cull their triangles.
const NEAR: f32 = 0.01;

/// What the shader sees at one sample.
#[derive(Debug, Clone, Copy)]
pub struct Fragment {
    /// The triangle index.
    pub face: u32,
    /// Perspective-correct barycentric weights of the triangle's three vertices.
    pub bary: [f32; 3],
}

/// A rendered image: linear RGB composited over `background` and coverage alpha, row-major.
#[derive(Debug, Clone)]
pub struct RasterImage {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// [H·W·3]
    pub rgb: Vec<f32>,
    /// [H·W]
    pub alpha: Vec<f32>,
}

/// A triangle in sample space.
struct ScreenTri {
    face: u32,
    p: [[f32; 2]; 3],
    inv_z: [f32; 3],
    y_min: f32,
    y_max: f32,
}

/// Renders `faces` over `positions` (world space) from `camera` with `supersample`² samples per pixel.
pub fn render(
    camera: &Camera,
    positions: &[Vec3],
    faces: &[[u32; 3]],
    supersample: u32,
    background: [f32; 3],
    shader: &(dyn Fn(Fragment) -> [f32; 3] + Sync),
) -> RasterImage {
    let ss = supersample.max(1);
    let (w, h) = (camera.width, camera.height);
    let tris = project_triangles(camera, positions, faces, ss);
    let bands = bin_triangles(&tris, h.div_ceil(BAND_ROWS), ss);
    let band_images: Vec<(Vec<f32>, Vec<f32>)> = bands
        .par_iter()
        .enumerate()
        .map(|(b, list)| render_band(b as u32, list, &tris, w, h, ss, background, shader))
        .collect();
    let mut rgb = Vec::with_capacity((w * h * 3) as usize);
    let mut alpha = Vec::with_capacity((w * h) as usize);
    for (c, a) in band_images {
        rgb.extend(c);
        alpha.extend(a);
    }
    RasterImage { width: w, height: h, rgb, alpha }
}

/// Projects the front-facing triangles in front of the camera into sample coordinates.
fn project_triangles(camera: &Camera, positions: &[Vec3], faces: &[[u32; 3]], ss: u32) -> Vec<ScreenTri> {
    let centre = camera.center();
    let w2c = camera.world_to_camera;
    let s = ss as f32;
    let projected: Vec<Option<([f32; 2], f32)>> = positions
        .iter()
        .map(|p| {
            let q = w2c.transform_point3(*p);
            (q.z > NEAR)
                .then(|| ([(camera.fx * q.x / q.z + camera.cx) * s, (camera.fy * q.y / q.z + camera.cy) * s], q.z))
        })
        .collect();
    faces
        .iter()
        .enumerate()
        .filter_map(|(fi, f)| {
            let [a, b, c] = f.map(|i| positions[i as usize]);
            if (b - a).cross(c - a).dot(centre - a) <= 0.0 {
                return None; // back face
            }
            let v = [projected[f[0] as usize]?, projected[f[1] as usize]?, projected[f[2] as usize]?];
            let p = v.map(|x| x.0);
            let y_min = p.iter().map(|q| q[1]).fold(f32::MAX, f32::min);
            let y_max = p.iter().map(|q| q[1]).fold(f32::MIN, f32::max);
            Some(ScreenTri { face: fi as u32, p, inv_z: v.map(|x| 1.0 / x.1), y_min, y_max })
        })
        .collect()
}

/// Lists, per band, the triangles overlapping it.
fn bin_triangles(tris: &[ScreenTri], num_bands: u32, ss: u32) -> Vec<Vec<u32>> {
    let band_h = (BAND_ROWS * ss) as f32;
    let mut bands = vec![Vec::new(); num_bands as usize];
    for (i, t) in tris.iter().enumerate() {
        if t.y_max < 0.0 {
            continue;
        }
        let first = (t.y_min.max(0.0) / band_h).floor() as usize;
        let last = ((t.y_max / band_h).floor() as usize).min(num_bands as usize - 1);
        for band in bands.iter_mut().take(last + 1).skip(first) {
            band.push(i as u32);
        }
    }
    bands
}

/// Rasterises and shades one band; returns its pixel rows (rgb, alpha).
#[allow(clippy::too_many_arguments)]
fn render_band(
    band: u32,
    list: &[u32],
    tris: &[ScreenTri],
    w: u32,
    h: u32,
    ss: u32,
    background: [f32; 3],
    shader: &(dyn Fn(Fragment) -> [f32; 3] + Sync),
) -> (Vec<f32>, Vec<f32>) {
    let row0 = band * BAND_ROWS;
    let rows = BAND_ROWS.min(h - row0);
    let (sw, sh) = (w * ss, rows * ss);
    let sy0 = row0 * ss;
    let mut depth = vec![0.0f32; (sw * sh) as usize]; // stores 1/z; 0 = empty
    let mut frag: Vec<Option<Fragment>> = vec![None; (sw * sh) as usize];
    for &ti in list {
        rasterize_triangle(&tris[ti as usize], sw, sy0, sh, &mut depth, &mut frag);
    }
    let n_px = (w * rows) as usize;
    let mut rgb = vec![0.0f32; n_px * 3];
    let mut alpha = vec![0.0f32; n_px];
    let inv = 1.0 / (ss * ss) as f32;
    for py in 0..rows {
        for px in 0..w {
            let mut acc = [0.0f32; 3];
            let mut cover = 0.0;
            for sy in 0..ss {
                for sx in 0..ss {
                    let idx = ((py * ss + sy) * sw + px * ss + sx) as usize;
                    let c = match frag[idx] {
                        Some(f) => {
                            cover += 1.0;
                            shader(f)
                        }
                        None => background,
                    };
                    for k in 0..3 {
                        acc[k] += c[k];
                    }
                }
            }
            let o = (py * w + px) as usize;
            for k in 0..3 {
                rgb[o * 3 + k] = acc[k] * inv;
            }
            alpha[o] = cover * inv;
        }
    }
    (rgb, alpha)
}

/// Edge-function rasterisation of one triangle into a band's sample buffers (nearest 1/z wins).
fn rasterize_triangle(t: &ScreenTri, sw: u32, sy0: u32, sh: u32, depth: &mut [f32], frag: &mut [Option<Fragment>]) {
    let [a, b, c] = t.p;
    let area = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
    if area.abs() < 1e-12 {
        return;
    }
    let x_min = a[0].min(b[0]).min(c[0]).floor().max(0.0) as i64;
    let x_max = (a[0].max(b[0]).max(c[0]).ceil() as i64).min(sw as i64 - 1);
    let y_min = (t.y_min.floor() as i64).max(sy0 as i64);
    let y_max = (t.y_max.ceil() as i64).min((sy0 + sh) as i64 - 1);
    let inv_area = 1.0 / area;
    for y in y_min..=y_max {
        let py = y as f32 + 0.5;
        for x in x_min..=x_max {
            let px = x as f32 + 0.5;
            let w0 = ((b[0] - px) * (c[1] - py) - (b[1] - py) * (c[0] - px)) * inv_area;
            let w1 = ((c[0] - px) * (a[1] - py) - (c[1] - py) * (a[0] - px)) * inv_area;
            let w2 = 1.0 - w0 - w1;
            if w0 < 0.0 || w1 < 0.0 || w2 < 0.0 {
                continue;
            }
            let iz = w0 * t.inv_z[0] + w1 * t.inv_z[1] + w2 * t.inv_z[2];
            let idx = ((y as u32 - sy0) * sw + x as u32) as usize;
            if iz > depth[idx] {
                depth[idx] = iz;
                let bary = [w0 * t.inv_z[0] / iz, w1 * t.inv_z[1] / iz, w2 * t.inv_z[2] / iz];
                frag[idx] = Some(Fragment { face: t.face, bary });
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_facing_quad_covers_its_projection_and_depth_resolves() {
        let cam = Camera::look_at(Vec3::new(0.0, 0.0, 2.0), Vec3::ZERO, Vec3::Y, 40, 30, 40.0, 40.0);
        // Two quads facing +z: a red one at z=0 and a smaller green one in front of it.
        let quad =
            |s: f32, z: f32| [Vec3::new(-s, -s, z), Vec3::new(s, -s, z), Vec3::new(s, s, z), Vec3::new(-s, s, z)];
        let mut pos = quad(0.5, 0.0).to_vec();
        pos.extend(quad(0.2, 0.5));
        let faces = [[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]];
        let img = render(&cam, &pos, &faces, 2, [1.0, 1.0, 1.0], &|f| {
            if f.face < 2 {
                [1.0, 0.0, 0.0]
            } else {
                [0.0, 1.0, 0.0]
            }
        });
        let px = |x: u32, y: u32| {
            let o = ((y * 40 + x) * 3) as usize;
            [img.rgb[o], img.rgb[o + 1], img.rgb[o + 2]]
        };
        assert_eq!(px(20, 15), [0.0, 1.0, 0.0]); // the near quad wins at the centre
        assert_eq!(px(12, 15), [1.0, 0.0, 0.0]);
        assert_eq!(px(1, 1), [1.0, 1.0, 1.0]);
        assert_eq!(img.alpha[(15 * 40 + 20) as usize], 1.0);
        // Seen from behind, the quads are culled.
        let back = Camera::look_at(Vec3::new(0.0, 0.0, -2.0), Vec3::ZERO, Vec3::Y, 40, 30, 40.0, 40.0);
        let img = render(&back, &pos, &faces, 1, [1.0; 3], &|_| [0.0; 3]);
        assert!(img.alpha.iter().all(|&a| a == 0.0));
    }
}
