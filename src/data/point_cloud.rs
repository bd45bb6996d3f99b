//! Host-side point-cloud helpers shared by the scan registration, the generator-frame fit and the visual-hull
//! seeding: brute-force nearest neighbours (the clouds are a few thousand points) and axis-aligned bounds.

use glam::Vec3;

/// Index of the point of `points` nearest to `q` and its squared distance (`(0, ∞)` for an empty set).
pub fn nearest(points: &[Vec3], q: Vec3) -> (usize, f32) {
    let mut best = (0, f32::INFINITY);
    for (i, p) in points.iter().enumerate() {
        let d2 = p.distance_squared(q);
        if d2 < best.1 {
            best = (i, d2);
        }
    }
    best
}

/// Lowest and highest corner of the points' axis-aligned box (∞ and −∞ for an empty set).
pub fn bounds(points: &[Vec3]) -> (Vec3, Vec3) {
    points.iter().fold((Vec3::INFINITY, Vec3::NEG_INFINITY), |(lo, hi), &p| (lo.min(p), hi.max(p)))
}
