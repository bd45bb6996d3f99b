//! The alignment artifact: the similarity `T = [R·diag(s) | t]` between the avatar's head-model frame and the
//! generator's frame, with R from a rotation vector r (Rodrigues). Stored as `alignment.json` with the float
//! values written so they read back bit for bit.

use std::path::Path;

use glam::{Mat3, Mat4, Vec3};

use super::{read_json, write_json, ArtifactError};

/// File name inside the stage folder.
const FILE: &str = "alignment.json";

/// A learnt similarity (per-axis scale, rotation vector, translation).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Alignment {
    /// Per-axis scale s.
    pub scale: [f32; 3],
    /// Rotation vector r (axis × angle in radians).
    pub rotation: [f32; 3],
    /// Translation t.
    pub translation: [f32; 3],
}

impl Default for Alignment {
    fn default() -> Self {
        Self::identity()
    }
}

impl Alignment {
    /// The identity: s = 1, r = 0, t = 0.
    pub fn identity() -> Self {
        Self { scale: [1.0; 3], rotation: [0.0; 3], translation: [0.0; 3] }
    }

    /// R from r by Rodrigues' formula (the identity for |r| → 0).
    pub fn rotation_matrix(&self) -> Mat3 {
        let r = Vec3::from(self.rotation);
        let angle = r.length();
        if angle < 1e-12 {
            Mat3::IDENTITY
        } else {
            Mat3::from_axis_angle(r / angle, angle)
        }
    }

    /// The 4×4 matrix of x ↦ R·diag(s)·x + t.
    pub fn matrix(&self) -> Mat4 {
        let rs = self.rotation_matrix() * Mat3::from_diagonal(Vec3::from(self.scale));
        Mat4::from_cols(
            rs.x_axis.extend(0.0),
            rs.y_axis.extend(0.0),
            rs.z_axis.extend(0.0),
            Vec3::from(self.translation).extend(1.0),
        )
    }

    /// Writes `<dir>/alignment.json`.
    pub fn save(&self, dir: &Path) -> Result<(), ArtifactError> {
        write_json(&dir.join(FILE), self)
    }

    /// Reads `<dir>/alignment.json`; non-finite or non-positive scales are errors.
    pub fn load(dir: &Path) -> Result<Self, ArtifactError> {
        let path = dir.join(FILE);
        let a: Self = read_json(&path)?;
        let finite = a.scale.iter().chain(&a.rotation).chain(&a.translation).all(|v| v.is_finite());
        if !finite || a.scale.iter().any(|&s| s <= 0.0) {
            return Err(ArtifactError::malformed(&path, "non-finite values or a non-positive scale"));
        }
        Ok(a)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_is_exact_and_the_matrix_is_r_times_s_plus_t() {
        let dir = tempfile::tempdir().unwrap();
        let a = Alignment { scale: [1.1, 0.9, 1.000_001], rotation: [0.1, -0.2, 0.3], translation: [0.01, 0.0, -0.3] };
        a.save(dir.path()).unwrap();
        assert_eq!(Alignment::load(dir.path()).unwrap(), a);
        let x = Vec3::new(0.3, -0.7, 1.9);
        let r = Vec3::from(a.rotation);
        // Rodrigues written out: x cosθ + (k × x) sinθ + k (k·x)(1 − cosθ), applied to diag(s)·x.
        let (k, th) = (r.normalize(), r.length());
        let sx = x * Vec3::from(a.scale);
        let want =
            sx * th.cos() + k.cross(sx) * th.sin() + k * k.dot(sx) * (1.0 - th.cos()) + Vec3::from(a.translation);
        assert!(a.matrix().transform_point3(x).abs_diff_eq(want, 1e-6));
        assert_eq!(Alignment::identity().matrix(), Mat4::IDENTITY);
    }

    #[test]
    fn missing_and_bad_files_name_the_file() {
        let dir = tempfile::tempdir().unwrap();
        assert!(matches!(Alignment::load(dir.path()), Err(ArtifactError::Missing(p)) if p.ends_with(FILE)));
        std::fs::write(dir.path().join(FILE), r#"{"scale":[0,1,1],"rotation":[0,0,0],"translation":[0,0,0]}"#).unwrap();
        let err = Alignment::load(dir.path()).unwrap_err().to_string();
        assert!(err.contains(FILE) && err.contains("scale"), "{err}");
    }
}
