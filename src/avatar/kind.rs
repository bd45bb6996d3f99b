//! Which avatar a run trains: GaussianAvatars (3D Gaussians bound to the mesh's triangles) or SurFhead (2D Gaussian
//! surfels bound the same way, deformed by per-triangle deformation-transfer Jacobians, optionally blended over
//! neighbouring triangles; docs/avatar.md §10). The `[avatar]` section of a config picks it; the rest of the
//! pipeline asks the avatar, never the config, so an avatar read back from a file renders as it was trained.

use serde::{Deserialize, Serialize};

/// The two avatar kinds, as a config names them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum KindName {
    /// 3D Gaussians in face frames (GaussianAvatars).
    #[default]
    GaussianAvatars,
    /// 2D surfels with Jacobian deformation (SurFhead).
    Surfhead,
}

/// The `[avatar]` section of a `fit` config.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AvatarSection {
    /// `gaussian_avatars` (default) or `surfhead`.
    #[serde(default)]
    pub kind: KindName,
    /// SurFhead only: Jacobian blend skinning, i.e. learnable per-surfel blend weights over the bound face and its
    /// three edge neighbours (SurFhead's `--train_kinematic`); off = each surfel follows its own face's Jacobian.
    #[serde(default = "default_true")]
    pub jacobian_blend: bool,
}

fn default_true() -> bool {
    true
}

impl Default for AvatarSection {
    fn default() -> Self {
        Self { kind: KindName::GaussianAvatars, jacobian_blend: true }
    }
}

impl AvatarSection {
    /// The avatar kind this section describes.
    pub fn kind(&self) -> AvatarKind {
        match self.kind {
            KindName::GaussianAvatars => AvatarKind::GaussianAvatars,
            KindName::Surfhead => AvatarKind::Surfhead { jacobian_blend: self.jacobian_blend },
        }
    }
}

/// The kind of an avatar, with what changes its parameter layout.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AvatarKind {
    /// 3D Gaussians: three log scales, posed by the face frames of the posed mesh.
    GaussianAvatars,
    /// 2D surfels: two log scales, posed by the canonical face frames and the deformation-transfer Jacobians.
    Surfhead {
        /// Whether the avatar has blend weights (a seventh parameter group) and blends Jacobians.
        jacobian_blend: bool,
    },
}

impl AvatarKind {
    /// Log scales per primitive (3 for Gaussians, 2 for surfels).
    pub fn scale_dims(&self) -> usize {
        match self {
            AvatarKind::GaussianAvatars => 3,
            AvatarKind::Surfhead { .. } => 2,
        }
    }

    /// Local rotation (w, x, y, z) a new primitive starts with: the identity for a Gaussian, the disk laid in its
    /// face's plane for a surfel ([`INITIAL_QUATERNION`](super::surfhead::INITIAL_QUATERNION)).
    pub fn initial_quaternion(&self) -> [f32; 4] {
        match self {
            AvatarKind::GaussianAvatars => [1.0, 0.0, 0.0, 0.0],
            AvatarKind::Surfhead { .. } => super::surfhead::INITIAL_QUATERNION,
        }
    }

    /// Whether the avatar has the blend-weight group (SurFhead with Jacobian blending).
    pub fn blends(&self) -> bool {
        matches!(self, AvatarKind::Surfhead { jacobian_blend: true })
    }

    /// Whether the primitives are surfels.
    pub fn is_surfhead(&self) -> bool {
        matches!(self, AvatarKind::Surfhead { .. })
    }

    /// Name in logs, reports and figure labels.
    pub fn label(&self) -> &'static str {
        match self {
            AvatarKind::GaussianAvatars => "GaussianAvatars",
            AvatarKind::Surfhead { .. } => "SurFhead",
        }
    }
}
