//! Region labels of the procedural head: eyeball faces are eyes, the band between the seam rows is the mouth
//! interior, and every other face is classified by its template centroid (the capture's hair and shading use the
//! same classification).

use glam::Vec3;

use super::seam::Seam;
use super::Landmarks;
use crate::head::region::Region;

/// Region label of each face from its template centroid.
pub(super) fn label_faces(
    positions: &[Vec3],
    faces: &[[u32; 3]],
    num_skin_faces: usize,
    seam: &Seam,
    lm: &Landmarks,
) -> Vec<Region> {
    let on_seam = |i: u32| seam.upper.contains(&i) || seam.lower.contains(&i);
    faces
        .iter()
        .enumerate()
        .map(|(fi, f)| {
            if fi >= num_skin_faces {
                return Region::Eyes;
            }
            if f.iter().all(|&i| on_seam(i)) {
                return Region::MouthInterior;
            }
            let c = f.iter().map(|&i| positions[i as usize]).sum::<Vec3>() / 3.0;
            classify_skin_point(c, lm)
        })
        .collect()
}

/// The region of a skin point of the template (also used by the capture's hair and shading).
pub fn classify_skin_point(c: Vec3, lm: &Landmarks) -> Region {
    let (ax, y, z) = (c.x.abs(), c.y, c.z);
    if ax < lm.mouth_half_width + 0.003 && (y - lm.mouth_y).abs() < 0.0125 && z > 0.065 {
        Region::Lips
    } else if ax > 0.064 && (-0.03..0.04).contains(&y) && (-0.035..0.012).contains(&z) {
        Region::Ears
    } else if (y < -0.092 && z < 0.04) || (y < -0.065 && z < -0.02) || (y < -0.06 && ax > 0.045 && z < 0.0) {
        Region::Neck
    } else if (z > 0.03 && y < 0.068) || (z > 0.0 && y < -0.015) {
        Region::Face
    } else if y > 0.06 || (y > -0.01 && z > -0.04) {
        Region::Scalp
    } else {
        Region::BackOfHead
    }
}
