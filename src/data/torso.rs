//! The optional torso of the procedural subject (`capture --torso`): shoulders and upper chest below the neck, as
//! real captures and head scans have them and the head model does not.
//!
//! The torso is a lofted surface: rings of a superellipse cross-section (boxier than an ellipse, like a chest)
//! whose half-width and half-depth grow from inside the neck (the top rings are sunk in it, so no seam shows) to the
//! shoulders and stay there down past the bottom of the frame, where the surface ends open. The lower part is cloth
//! in a colour of its own; the band just below the neck is skin. It is skinned rigidly to the head model's root
//! joint, so it follows the global pose as FLAME's neck base does, and has no shape, expression or pose
//! correctives: the avatar has to cover it from the neck faces, as GaussianAvatars does on real data.

use glam::Vec3;

/// Rings around the cross-section.
const AROUND: usize = 56;
/// Rings from the neck down.
const DOWN: usize = 44;
/// Top of the torso (inside the neck) and bottom (below the frame of every rig camera), metres.
const TOP_Y: f32 = -0.13;
const BOTTOM_Y: f32 = -0.46;
/// Centre of the cross-section in depth (the neck's axis).
const AXIS_Z: f32 = -0.022;
/// Half-width and half-depth inside the neck, at the shoulders and at the chest.
const NECK_HALF: (f32, f32) = (0.040, 0.040);
const SHOULDER_HALF: (f32, f32) = (0.175, 0.095);
const CHEST_HALF: (f32, f32) = (0.165, 0.105);
/// Exponent of the superellipse |x/a|^n + |z/b|^n = 1.
const EXPONENT: f32 = 2.6;
/// Surface above this height (the band below the neck) is skin, the rest cloth.
pub const NECKLINE_Y: f32 = -0.185;

/// The torso's surface: vertices (head-model coordinates, metres) and outward-facing triangles.
#[derive(Debug, Clone, PartialEq)]
pub struct TorsoMesh {
    /// Vertex positions.
    pub vertices: Vec<Vec3>,
    /// Triangles (counter-clockwise seen from outside).
    pub faces: Vec<[u32; 3]>,
}

impl TorsoMesh {
    /// Whether triangle `f` is skin (above the neckline) rather than cloth.
    pub fn is_skin(&self, f: usize) -> bool {
        let [a, b, c] = self.faces[f].map(|i| self.vertices[i as usize].y);
        (a + b + c) / 3.0 > NECKLINE_Y
    }
}

/// The torso mesh.
pub fn torso_mesh() -> TorsoMesh {
    let mut vertices = Vec::with_capacity(AROUND * DOWN);
    for j in 0..DOWN {
        let y = TOP_Y + (BOTTOM_Y - TOP_Y) * j as f32 / (DOWN - 1) as f32;
        let (a, b) = half_extents(y);
        for i in 0..AROUND {
            let theta = std::f32::consts::TAU * i as f32 / AROUND as f32;
            vertices.push(superellipse_point(theta, a, b, y));
        }
    }
    let mut faces = Vec::with_capacity(2 * AROUND * (DOWN - 1));
    let at = |i: usize, j: usize| (j * AROUND + i % AROUND) as u32;
    for j in 0..DOWN - 1 {
        for i in 0..AROUND {
            // θ runs from +x towards +z (anticlockwise seen from above) and j downwards: this winding faces out.
            faces.push([at(i, j), at(i + 1, j), at(i, j + 1)]);
            faces.push([at(i + 1, j), at(i + 1, j + 1), at(i, j + 1)]);
        }
    }
    TorsoMesh { vertices, faces }
}

/// Half-width (x) and half-depth (z) of the cross-section at height `y`: the neck's inside the neck, widening over
/// the trapezius to the shoulders, then easing to the chest.
fn half_extents(y: f32) -> (f32, f32) {
    let shoulder = smoothstep(-0.150, -0.215, y);
    let chest = smoothstep(-0.22, -0.32, y);
    let lerp = |a: f32, b: f32, t: f32| a + (b - a) * t;
    let a = lerp(lerp(NECK_HALF.0, SHOULDER_HALF.0, shoulder), CHEST_HALF.0, chest);
    let b = lerp(lerp(NECK_HALF.1, SHOULDER_HALF.1, shoulder), CHEST_HALF.1, chest);
    (a, b)
}

/// The point at angle `theta` of the superellipse with half-axes a (x) and b (z) at height y.
fn superellipse_point(theta: f32, a: f32, b: f32, y: f32) -> Vec3 {
    let (s, c) = theta.sin_cos();
    let e = 2.0 / EXPONENT;
    Vec3::new(a * c.signum() * c.abs().powf(e), y, AXIS_Z + b * s.signum() * s.abs().powf(e))
}

fn smoothstep(edge0: f32, edge1: f32, x: f32) -> f32 {
    let t = ((x - edge0) / (edge1 - edge0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_torso_is_closed_around_faces_outwards_and_starts_inside_the_neck() {
        let m = torso_mesh();
        assert_eq!(m.vertices.len(), AROUND * DOWN);
        for f in &m.faces {
            let [a, b, c] = f.map(|i| m.vertices[i as usize]);
            let n = (b - a).cross(c - a);
            let centre = (a + b + c) / 3.0;
            let out = Vec3::new(centre.x, 0.0, centre.z - AXIS_Z);
            assert!(n.dot(out) > 0.0, "face {f:?} faces inwards");
        }
        // The top ring is inside the neck (radius about 0.052 m around z = −0.022).
        let top_radius =
            m.vertices[..AROUND].iter().map(|p| Vec3::new(p.x, 0.0, p.z + 0.022).length()).fold(0.0, f32::max);
        assert!(top_radius < 0.05, "top ring reaches {top_radius} m");
        // Shoulders are about 35 cm across.
        let widest = m.vertices.iter().map(|p| p.x.abs()).fold(0.0, f32::max);
        assert!((0.16..0.19).contains(&widest), "half-width {widest}");
        assert!(m.is_skin(0) && !m.is_skin(m.faces.len() - 1));
    }
}
