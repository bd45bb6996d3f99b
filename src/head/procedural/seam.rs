//! The mouth seam: the lips meet along one grid row of the front cube face, and the rows either side of it are
//! squeezed together so that the thin band between them opens when the jaw rotates (the lower row is skinned to the
//! jaw, the upper row to the neck).

use glam::Vec3;

use super::topology::CubeSphere;
use super::{GRID, MOUTH_HALF_WIDTH, MOUTH_Y_TARGET, MOUTH_Z, RAY_ORIGIN};

/// The front-face grid rows either side of the lip contact line, and the band faces between them.
#[derive(Debug, Clone, Default)]
pub(super) struct Seam {
    /// Upper-lip row vertices (skinned to the neck).
    pub(super) upper: Vec<u32>,
    /// Lower-lip row vertices (skinned to the jaw).
    pub(super) lower: Vec<u32>,
}

/// The front-face row whose centre vertex lands nearest [`MOUTH_Y_TARGET`] on the lip plane.
pub(super) fn choose_mouth_row(sphere: &CubeSphere) -> usize {
    (1..GRID)
        .min_by(|&a, &b| {
            let da = (mouth_row_height(sphere, a) - MOUTH_Y_TARGET).abs();
            let db = (mouth_row_height(sphere, b) - MOUTH_Y_TARGET).abs();
            da.total_cmp(&db)
        })
        .unwrap_or(GRID / 2)
}

/// Height at which the centre direction of front-face row `row` crosses the plane z = [`MOUTH_Z`].
pub(super) fn mouth_row_height(sphere: &CubeSphere, row: usize) -> f32 {
    let d = sphere.dirs[sphere.front[&(GRID / 2, row)] as usize];
    RAY_ORIGIN.y + d.y * (MOUTH_Z - RAY_ORIGIN.z) / d.z.max(1e-3)
}

/// Pulls row `row` (upper lip) and row `row − 1` (lower lip) together over the mouth width.
pub(super) fn squeeze_mouth_seam(sphere: &CubeSphere, row: usize, mouth_y: f32, positions: &mut [Vec3]) -> Seam {
    let mut seam = Seam::default();
    for i in 0..=GRID {
        let (up, lo) = (sphere.front[&(i, row)], sphere.front[&(i, row - 1)]);
        let x = 0.5 * (positions[up as usize].x + positions[lo as usize].x);
        if x.abs() >= MOUTH_HALF_WIDTH {
            continue;
        }
        // The lip line curves up slightly at the corners; keep a hair of separation so faces never degenerate.
        let corner = (x / MOUTH_HALF_WIDTH).powi(2);
        let line = mouth_y + 0.0015 * corner;
        let gap = 0.0004 * (1.0 - 0.5 * corner);
        positions[up as usize].y = line + gap;
        positions[lo as usize].y = line - gap;
        let z = positions[up as usize].z.min(positions[lo as usize].z) - 0.001;
        positions[up as usize].z = z;
        positions[lo as usize].z = z;
        seam.upper.push(up);
        seam.lower.push(lo);
    }
    seam
}
