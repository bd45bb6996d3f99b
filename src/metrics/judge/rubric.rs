//! The judge's prompt: AvatarBack's five criteria (supplement Table S2) put as questions, an explicit integer scale
//! from 1 to 10 with anchors, and the instruction to answer with one JSON object only.
//!
//! The paper states the criteria and their equal weights but not the scale or the wording around them; the 1–10
//! integer scale is the project's choice (the published scores, up to 8.64, fit it). The text of [`rubric_markdown`]
//! is the system message of every request, byte for byte, and is also written to the packet as `rubric.md`; the
//! user message of each request is [`view_prompt`] followed by the two images.

use serde::{Deserialize, Serialize};

/// One value per criterion, in the order of Table S2; serialises with the answer schema's keys.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Criteria<T> {
    /// Clarity: sharp, clear details.
    pub clarity: T,
    /// Structural integrity: the back agrees with the front's structure.
    pub structural_integrity: T,
    /// Texture quality: realistic, detailed hair and skin.
    pub texture_quality: T,
    /// Colour and lighting consistency with the front.
    pub color_lighting: T,
    /// Overall perception: realistic, natural, consistent.
    pub overall: T,
}

impl<T> Criteria<T> {
    /// The five values from an array in [`CRITERIA`] order.
    pub fn from_array([clarity, structural_integrity, texture_quality, color_lighting, overall]: [T; 5]) -> Self {
        Self { clarity, structural_integrity, texture_quality, color_lighting, overall }
    }

    /// The five values as an array in [`CRITERIA`] order.
    pub fn to_array(&self) -> [&T; 5] {
        [&self.clarity, &self.structural_integrity, &self.texture_quality, &self.color_lighting, &self.overall]
    }
}

/// One criterion of Table S2.
#[derive(Debug, Clone, Copy)]
pub struct Criterion {
    /// The key in the answer's `scores` object.
    pub key: &'static str,
    /// The criterion's name in the paper's tables.
    pub title: &'static str,
    /// The questions put to the judge.
    pub question: &'static str,
}

/// The five criteria, each weighing 20 % of a view's score.
pub const CRITERIA: [Criterion; 5] = [
    Criterion {
        key: "clarity",
        title: "Clarity",
        question: "Are the reconstructed details (hair strands, skin, contours) sharp and clear? Is the render as \
                   clear as the frontal reference?",
    },
    Criterion {
        key: "structural_integrity",
        title: "Structural integrity",
        question: "Does the structure of the back of the head agree with the subject's structure seen in the \
                   frontal reference? Are proportions and symmetry kept?",
    },
    Criterion {
        key: "texture_quality",
        title: "Texture quality",
        question: "Are the hair and skin textures realistic and detailed? Do they match the visual style of the \
                   frontal reference?",
    },
    Criterion {
        key: "color_lighting",
        title: "Colour & lighting consistency",
        question: "Are the skin and hair colours consistent with the frontal reference? Is the lighting coherent \
                   with the frontal view?",
    },
    Criterion {
        key: "overall",
        title: "Overall perception",
        question: "Does the render look realistic and natural as a whole? Is it visually consistent with the \
                   frontal reference?",
    },
];

/// The anchors of the 1–10 scale: (lowest score, highest score, meaning).
pub const SCALE: [(u8, u8, &str); 5] = [
    (1, 2, "failed: no recognisable head or hair at this angle, large holes, or severe artefacts"),
    (3, 4, "poor: the shape or surface is clearly wrong (flattened or missing volume, heavy blur, smeared colours)"),
    (5, 6, "fair: plausible at a glance, but obvious blur, seams, noise or mismatches with the reference"),
    (7, 8, "good: realistic and consistent with the reference, with minor flaws that a careful look finds"),
    (9, 10, "excellent: as sharp, realistic and consistent as a real photograph of this subject from behind"),
];

/// How the judge is told where the render was taken from.
pub fn view_description(azimuth: u32) -> &'static str {
    match azimuth {
        180 => "directly from behind",
        _ => "from behind and to one side (a rear three-quarter view, 45° away from the rear)",
    }
}

/// The system message of every request, also written as `rubric.md`.
pub fn rubric_markdown() -> String {
    let mut s = String::new();
    s.push_str("# Judging the back of a reconstructed 3D head avatar\n\n");
    s.push_str(
        "You grade renders of a 3D head avatar that was reconstructed from video of the subject's front. Each \
         request shows two images:\n\n\
         1. the **frontal reference**: a real photograph of the subject from the front (azimuth 0°);\n\
         2. the **render**: the reconstructed avatar seen from behind, at the azimuth the request states \
         (180° = directly from behind; 135° and 225° = rear three-quarter views).\n\n\
         Grade the render. Use the reference to know the subject: hairstyle, hair and skin colour, head shape, \
         lighting. The flat background of the render is not part of the avatar; ignore it. Grade each criterion on \
         its own.\n\n",
    );
    s.push_str("## Criteria\n\n");
    for (i, c) in CRITERIA.iter().enumerate() {
        s.push_str(&format!("{}. `{}` — **{}**: {}\n", i + 1, c.key, c.title, c.question));
    }
    s.push_str("\n## Scale\n\nEvery score is a whole number from 1 (worst) to 10 (best):\n\n");
    s.push_str("| score | meaning |\n|---|---|\n");
    for (lo, hi, meaning) in SCALE {
        s.push_str(&format!("| {lo}–{hi} | {meaning} |\n"));
    }
    s.push_str(
        "\nUse the whole scale; there is no default score. Within a band, the higher number means fewer or \
         smaller flaws.\n\n",
    );
    s.push_str("## Answer\n\nReply with one JSON object and nothing else: no prose, no code fences. Its shape:\n\n");
    s.push_str(
        "    {\"view\": <the azimuth of the render in degrees: 135, 180 or 225>,\n     \"scores\": {\"clarity\": <1-10>, \
         \"structural_integrity\": <1-10>, \"texture_quality\": <1-10>, \"color_lighting\": <1-10>, \"overall\": <1-10>},\n     \
         \"rationale\": \"<one to three sentences on the main strengths and flaws>\"}\n",
    );
    s
}

/// The text part of a view's user message (the two images follow it).
pub fn view_prompt(azimuth: u32) -> String {
    format!(
        "Image 1 is the frontal reference. Image 2 is the render at azimuth {azimuth}° ({}). Grade image 2 on \
         the five criteria and answer with the JSON object only, with \"view\": {azimuth}.",
        view_description(azimuth)
    )
}
