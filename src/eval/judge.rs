//! Judge packets for the AvatarBack perceptual score: per avatar, the renders at 135°, 180° and 225° beside the
//! real frontal reference, written with the rubric, the answer schema and ready requests by
//! [`crate::metrics::judge::write_packet`] under `judge/<avatar>/`. Scoring happens later (`avatarback judge`),
//! only with answers from a real judge. When `eval` runs again and renders the same images (same hashes), the
//! answers the previous packets received are kept and scored, so the report gains the judge's table.

use std::path::Path;

use burn::prelude::*;

use super::variants::Variant;
use super::views::front_reference;
use crate::avatar::config::EvalConfig;
use crate::avatar::evaluate::orbit_camera;
use crate::metrics::judge::{read_packet, score_packet, write_packet, PacketInputs, PacketScore, RenderParams};

/// The judge's views (AvatarBack eq. 10: 180° weighs 0.5, 135° and 225° 0.25 each).
pub const JUDGE_AZIMUTHS: [u32; 3] = [135, 180, 225];

/// How the packets' renders are made.
pub struct JudgeRender<'a> {
    /// Square render size in pixels.
    pub resolution: u32,
    /// The run's turntable settings (distance, focal length).
    pub orbit: &'a EvalConfig,
    /// Background colour.
    pub background: [f32; 3],
    /// Timestep the avatars are posed at.
    pub timestep: usize,
    /// The model the requests name.
    pub model: String,
}

/// A packet written by `eval`, and the judge's score when answers for exactly these images exist.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct JudgeEntry {
    /// The avatar's key.
    pub key: String,
    /// The packet folder, relative to the output folder.
    pub packet: String,
    /// The score of the answers carried over from the previous packet, if any.
    pub score: Option<JudgeSummary>,
}

/// The figures of a judged packet the report shows (the packet's `score.json` has everything).
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct JudgeSummary {
    /// "GPT-4o score" or "VLM-judge score (model …)".
    pub label: String,
    /// The model id the judge returned.
    pub judge_model: String,
    /// Repeats.
    pub repeats: usize,
    /// S = 0.5·S180 + 0.25·S135 + 0.25·S225: mean and std over repeats.
    pub overall: (f64, Option<f64>),
    /// View-weighted score of each criterion (clarity, structural integrity, texture quality, colour and
    /// lighting, overall perception): mean and std.
    pub per_criterion: Vec<(String, f64, Option<f64>)>,
}

impl From<&PacketScore> for JudgeSummary {
    fn from(s: &PacketScore) -> Self {
        let names = ["clarity", "structural_integrity", "texture_quality", "color_lighting", "overall"];
        Self {
            label: s.label.clone(),
            judge_model: s.judge_model.clone(),
            repeats: s.repeats,
            overall: (s.score.mean, s.score.std),
            per_criterion: names
                .iter()
                .zip(s.per_criterion.to_array())
                .map(|(n, c)| (n.to_string(), c.mean, c.std))
                .collect(),
        }
    }
}

/// Writes one packet per avatar under `<out>/judge/`; `previous` is the output folder being replaced, whose
/// packets' answers are carried over when their images are the same.
pub fn write_judge_packets(
    out: &Path,
    previous: &Path,
    variants: &[Variant],
    data: &Path,
    render: &JudgeRender,
    device: &Device,
) -> anyhow::Result<Vec<JudgeEntry>> {
    let front = front_reference(data)?.to_image();
    let background = Tensor::<1>::from_floats(render.background, device);
    let mut written = Vec::new();
    for v in variants {
        let centre = v.centre(render.timestep);
        let views = JUDGE_AZIMUTHS
            .iter()
            .map(|&az| {
                let camera = orbit_camera(centre, az as f32, render.resolution, render.orbit);
                (az, v.render(&camera, render.timestep, &background).to_image())
            })
            .collect();
        let mut extra = serde_json::Map::new();
        extra.insert("avatar".into(), v.source.display().to_string().into());
        extra.insert("timestep".into(), render.timestep.into());
        let focal = render.orbit.turntable_focal * render.resolution as f32 / render.orbit.turntable_resolution as f32;
        extra.insert("focal_px".into(), f64::from(focal).into());
        let inputs = PacketInputs {
            subject: v.label.clone(),
            front_ref: front.clone(),
            views,
            render: RenderParams {
                width: render.resolution,
                height: render.resolution,
                background: render.background,
                camera_distance: render.orbit.turntable_distance,
                extra,
            },
            model: render.model.clone(),
            seed: crate::metrics::judge::request::DEFAULT_SEED,
            code_version: format!("avatarback {}", env!("CARGO_PKG_VERSION")),
        };
        let rel = format!("judge/{}", v.key);
        write_packet(&out.join(&rel), &inputs)?;
        let score = carry_answers(&previous.join(&rel), &out.join(&rel))?;
        written.push(JudgeEntry { key: v.key.clone(), packet: rel, score: score.as_ref().map(JudgeSummary::from) });
    }
    Ok(written)
}

/// Copies the answers of the packet `old` into `new` and scores them, when both show the same images.
fn carry_answers(old: &Path, new: &Path) -> anyhow::Result<Option<PacketScore>> {
    let responses = old.join(crate::metrics::judge::packet::RESPONSES_DIR);
    let (Ok(a), Ok(b)) = (read_packet(old), read_packet(new)) else { return Ok(None) };
    let same = a.manifest.front_ref == b.manifest.front_ref && a.manifest.views == b.manifest.views;
    if !same || !responses.is_dir() {
        return Ok(None);
    }
    let target = new.join(crate::metrics::judge::packet::RESPONSES_DIR);
    std::fs::create_dir_all(&target)?;
    for e in std::fs::read_dir(&responses)?.flatten() {
        std::fs::copy(e.path(), target.join(e.file_name()))?;
    }
    Ok(Some(score_packet(new)?))
}
