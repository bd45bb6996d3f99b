//! Reframing a view onto the generator's orbit (`ssg::invert::views::view_from_camera`), checked against the
//! rasteriser: a population head photographed by a close camera with a wide lens, aimed off the pivot, and
//! reframed, must look like the same head rendered directly from the reframed view's label; a camera already on
//! the orbit must come back unchanged.

use avatarback::data::population::render::SubjectRenderer;
use avatarback::data::population::{GeneratorFrame, PopulationSubject, SeedSplit};
use avatarback::head::procedural::generated;
use avatarback::prior::camera::{cam2world_look_at, label, orbit_label, PANOHEAD_RADIUS};
use avatarback::ssg::invert::views::{view_from_camera, Orbit};
use glam::Vec3;

fn interleaved(planar: &[f32]) -> Vec<f32> {
    let n = planar.len() / 3;
    (0..n).flat_map(|i| [planar[i], planar[n + i], planar[2 * n + i]]).collect()
}

fn psnr(a: &[f32], b: &[f32]) -> f64 {
    let mse = a.iter().zip(b).map(|(x, y)| ((x - y) as f64 / 2.0).powi(2)).sum::<f64>() / a.len() as f64;
    -10.0 * mse.log10()
}

fn renderer() -> SubjectRenderer {
    let head = generated();
    SubjectRenderer::new(PopulationSubject::sample(SeedSplit::HeldOut.seed(2), head.arrays.n_shape, head.arrays.n_expr))
        .unwrap()
}

const ORBIT: Orbit = Orbit { pivot: Vec3::ZERO, radius: PANOHEAD_RADIUS };

#[test]
fn a_close_wide_angle_view_reframed_matches_the_head_seen_from_the_orbit() {
    let (r, frame) = (renderer(), GeneratorFrame::PROCEDURAL);
    // 1.6 generator units = 1 m from the pivot, 30° to the side, aimed 2–3 cm off the pivot, focal 2.4 (normalised).
    let origin = 1.6 * Vec3::new(30f32.to_radians().sin(), 0.08, 30f32.to_radians().cos());
    let aimed = cam2world_look_at(origin, Vec3::new(0.03, -0.04, 0.0));
    let close = label(aimed, [2.4, 0.0, 0.5, 0.0, 2.4, 0.5, 0.0, 0.0, 1.0]);
    let photo = r.render(&close, &frame, 128, 2, [1.0; 3]).unwrap();
    let camera = frame.camera_of_label(&close, 128).unwrap();
    let view = view_from_camera(
        "close",
        &interleaved(&photo.rgb),
        Some(&photo.alpha),
        &camera,
        frame.matrix(),
        ORBIT,
        64,
        [1.0; 3],
    );
    // The reframed camera sits on the orbit, on the line from the pivot to the real camera, looking at the pivot.
    let c2w = glam::Mat4::from_cols_array(&view.label[..16].try_into().unwrap()).transpose();
    let centre = c2w.w_axis.truncate();
    assert!((centre.length() - PANOHEAD_RADIUS).abs() < 1e-4, "{centre}");
    assert!(centre.normalize().dot(origin.normalize()) > 0.99999);
    assert!((-centre.normalize()).dot(c2w.z_axis.truncate()) > 0.99999);
    let truth = r.render(&view.label, &frame, 64, 2, [1.0; 3]).unwrap();
    let truth_pm: Vec<f32> = truth.rgb.iter().map(|x| x * 2.0 - 1.0).collect();
    let score = psnr(&view.image, &truth_pm);
    // The unframed view (same pose, PanoHead's narrow focal at 1 m) would show a crop of the face instead.
    assert!(score > 24.0, "reframed view vs direct render: {score:.2} dB");
    eprintln!("reframed close view vs direct render from the orbit: {score:.2} dB");
}

#[test]
fn a_view_already_on_the_orbit_comes_back_unchanged() {
    let (r, frame) = (renderer(), GeneratorFrame::PROCEDURAL);
    let on = orbit_label(40f32.to_radians(), 0.1, Vec3::ZERO, PANOHEAD_RADIUS);
    let img = r.render(&on, &frame, 64, 1, [1.0; 3]).unwrap();
    let camera = frame.camera_of_label(&on, 64).unwrap();
    let view = view_from_camera("on", &interleaved(&img.rgb), None, &camera, frame.matrix(), ORBIT, 64, [1.0; 3]);
    let worst = view.image.iter().zip(&img.rgb).map(|(a, b)| (a - (b * 2.0 - 1.0)).abs()).fold(0.0f32, f32::max);
    assert!(worst < 1e-3, "largest pixel change {worst}");
    let label_change = view.label.iter().zip(&on).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
    assert!(label_change < 1e-5, "label changed by {label_change}");
}
