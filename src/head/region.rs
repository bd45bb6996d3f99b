//! Semantic regions of the head mesh, one label per face.
//!
//! The avatar trainer and the evaluation use them to tell the frontal face from the scalp and the back of the head
//! (the part AvatarBack completes); the capture shader uses them to pick materials.

/// What part of the head a face belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Region {
    /// Forehead to chin, cheeks, nose (visible from the frontal rig).
    Face,
    /// The lips.
    Lips,
    /// The band between the lips that opens with the jaw (procedural model) or the mouth cavity.
    MouthInterior,
    /// The eyeballs.
    Eyes,
    /// The ears.
    Ears,
    /// Top of the head (hair-covered).
    Scalp,
    /// Back of the head, seen only from azimuths 90°–270°.
    BackOfHead,
    /// The neck.
    Neck,
    /// The GaussianAvatars teeth.
    Teeth,
    /// Anything not classified.
    Other,
}

impl Region {
    /// All regions, in a fixed order.
    pub const ALL: [Region; 10] = [
        Region::Face,
        Region::Lips,
        Region::MouthInterior,
        Region::Eyes,
        Region::Ears,
        Region::Scalp,
        Region::BackOfHead,
        Region::Neck,
        Region::Teeth,
        Region::Other,
    ];

    /// Lower-case name ("back_of_head", …).
    pub fn name(self) -> &'static str {
        match self {
            Region::Face => "face",
            Region::Lips => "lips",
            Region::MouthInterior => "mouth_interior",
            Region::Eyes => "eyes",
            Region::Ears => "ears",
            Region::Scalp => "scalp",
            Region::BackOfHead => "back_of_head",
            Region::Neck => "neck",
            Region::Teeth => "teeth",
            Region::Other => "other",
        }
    }

    /// Whether the frontal 120° rig sees this region well (face, lips, mouth, eyes).
    pub fn is_frontal(self) -> bool {
        matches!(self, Region::Face | Region::Lips | Region::MouthInterior | Region::Eyes | Region::Teeth)
    }
}
