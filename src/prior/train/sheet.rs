//! Pictures of a prior: rows of views at yaws 0°–330° (ground truth, generated) for fixed subjects, and the
//! generator at the mean latent.

use burn::prelude::*;
use image::RgbImage;

use crate::avatar::plot::{contact_sheet, to_rgb8};
use crate::data::population::render::ViewImage;
use crate::data::population::views::View;
use crate::prior::config::{NoiseMode, Sampling};
use crate::prior::generator::{Generator, SynthesisOptions};

/// The yaws of a sheet row: 0°, 30°, …, 330°.
pub fn sheet_yaws() -> Vec<f32> {
    (0..12).map(|k| (k as f32 * 30.0).to_radians()).collect()
}

/// Planar \[3, R, R\] RGB in \[0, 1\] as an image.
pub fn planar_to_image(rgb: &[f32], resolution: usize) -> RgbImage {
    let n = resolution * resolution;
    let interleaved: Vec<f32> = (0..n).flat_map(|i| [rgb[i], rgb[n + i], rgb[2 * n + i]]).collect();
    to_rgb8(&interleaved, resolution as u32, resolution as u32)
}

/// A ground-truth row.
pub fn truth_row(views: &[ViewImage]) -> Vec<RgbImage> {
    views.iter().map(|v| planar_to_image(&v.rgb, v.resolution)).collect()
}

/// The generator's views of one latent z \[1, z_dim\] at `yaws` (pitch 0), deterministic sampling.
pub fn generated_row(g: &Generator, z: Tensor<2>, yaws: &[f32]) -> Vec<RgbImage> {
    let device = z.device();
    let ws = g.mapping(z, Tensor::zeros([1, 25], &device), 1.0, None);
    generated_row_ws(g, ws, yaws)
}

/// The generator's views of ws \[1, num_ws, w_dim\] at `yaws` (pitch 0), deterministic sampling.
pub fn generated_row_ws(g: &Generator, ws: Tensor<3>, yaws: &[f32]) -> Vec<RgbImage> {
    let device = ws.device();
    let opts = SynthesisOptions { noise: NoiseMode::Const, sampling: Sampling::Deterministic, ..Default::default() };
    let planes = g.planes(ws.clone(), opts.noise).detach();
    yaws.iter()
        .map(|&yaw| {
            let label = View::new(yaw, 0.0, g.settings.avg_camera_radius).label;
            let c = Tensor::<2>::from_data(TensorData::new(label.to_vec(), [1, 25]), &device);
            let out = g.render_planes(planes.clone(), ws.clone(), c, &opts);
            let r = out.image.dims()[3];
            let img = out.image.detach().add_scalar(1.0).mul_scalar(0.5);
            planar_to_image(&img.try_into_vec_as::<f32>().expect("f32 image"), r)
        })
        .collect()
}

/// Rows of equal-length image lists as one sheet.
pub fn sheet(rows: Vec<Vec<RgbImage>>) -> RgbImage {
    let columns = rows.first().map_or(1, Vec::len) as u32;
    contact_sheet(&rows.into_iter().flatten().collect::<Vec<_>>(), columns)
}
