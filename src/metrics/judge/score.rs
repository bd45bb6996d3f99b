//! Offline scoring of a judge packet's responses into `score.json`.
//!
//! For each repeat k the three answers give S_θ = mean of the five criteria and S = 0.5·S₁₈₀ + 0.25·S₁₃₅ +
//! 0.25·S₂₂₅; the per-criterion scores are weighted over the views the same way (AvatarBack Table I), so S is also
//! their plain mean. Over the R repeats each figure is reported as mean ± sample standard deviation (n − 1; none
//! for R = 1). The returned model id names the judge: only a GPT-4o id (`gpt-4o` or a dated `gpt-4o-YYYY-MM-DD`
//! snapshot) makes a "GPT-4o score"; anything else is a "VLM-judge score (model …)". Responses from different
//! models are not mixed into one score. When scoring fails, an older `score.json` is removed, so a score never
//! outlives the responses it came from.

use std::collections::BTreeSet;
use std::path::Path;

use serde::Serialize;

use super::answer::{parse_response, JudgedView};
use super::packet::{read_packet, response_name, Packet, RESPONSES_DIR};
use super::rubric::Criteria;
use super::views::{view_weights, weighted, Views, VIEWS};
use super::JudgeError;

/// The score file's name inside the packet.
pub const SCORE_FILE: &str = "score.json";

/// Mean and sample standard deviation of one figure over the repeats.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Stat {
    /// Mean over the repeats.
    pub mean: f64,
    /// Sample standard deviation (n − 1); `None` with a single repeat.
    pub std: Option<f64>,
}

impl Stat {
    /// The statistic of `values` (not empty).
    pub fn of(values: &[f64]) -> Self {
        let n = values.len() as f64;
        let mean = values.iter().sum::<f64>() / n;
        let std =
            (values.len() > 1).then(|| (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt());
        Self { mean, std }
    }
}

/// One view's answer within a repeat.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ViewRecord {
    /// The response file, relative to the packet.
    pub file: String,
    /// The five scores.
    pub scores: Criteria<u8>,
    /// S_θ: their mean.
    pub view_score: f64,
    /// The judge's rationale.
    pub rationale: String,
    /// The response's `system_fingerprint`.
    pub system_fingerprint: Option<String>,
}

/// The figures of one repeat.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RepeatScore {
    /// Repeat index k.
    pub repeat: usize,
    /// S of this repeat.
    pub score: f64,
    /// S_θ of this repeat.
    pub per_view: Views<f64>,
    /// Σ_θ w_θ·score of each criterion.
    pub per_criterion: Criteria<f64>,
    /// The answers it came from.
    pub answers: Views<ViewRecord>,
}

/// `score.json`: the packet's perceptual score.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PacketScore {
    /// "GPT-4o score", or "VLM-judge score (model …)" for any other judge.
    pub label: String,
    /// Whether the judge is GPT-4o.
    pub gpt4o: bool,
    /// The subject or avatar name.
    pub subject: String,
    /// The model id the server returned.
    pub judge_model: String,
    /// The model the packet requested.
    pub requested_model: String,
    /// The distinct `system_fingerprint`s seen, in order (empty when the server sends none).
    pub system_fingerprints: Vec<String>,
    /// Number of repeats R.
    pub repeats: usize,
    /// S, mean ± std over the repeats.
    pub score: Stat,
    /// S_θ, mean ± std over the repeats.
    pub per_view: Views<Stat>,
    /// Per-criterion view-weighted scores, mean ± std over the repeats.
    pub per_criterion: Criteria<Stat>,
    /// The view weights used.
    pub view_weights: Views<f64>,
    /// The formula, in words.
    pub formula: String,
    /// The code version of the packet.
    pub code_version: String,
    /// Every repeat in full.
    pub runs: Vec<RepeatScore>,
}

/// Whether a returned model id is GPT-4o itself: `gpt-4o` or a dated snapshot `gpt-4o-YYYY-MM-DD` (not
/// `gpt-4o-mini` or other variants).
pub fn is_gpt4o(model: &str) -> bool {
    let Some(rest) = model.strip_prefix("gpt-4o") else { return false };
    if rest.is_empty() {
        return true;
    }
    let date = rest.strip_prefix('-').unwrap_or("x");
    date.len() == 10 && date.char_indices().all(|(i, c)| if i == 4 || i == 7 { c == '-' } else { c.is_ascii_digit() })
}

/// The label of a score by the judge `model`.
pub fn judge_label(model: &str) -> String {
    if is_gpt4o(model) {
        "GPT-4o score".into()
    } else {
        format!("VLM-judge score (model {model})")
    }
}

/// Scores the responses of the packet in `dir` and writes `dir/score.json`.
pub fn score_packet(dir: &Path) -> Result<PacketScore, JudgeError> {
    let result = read_packet(dir).and_then(|packet| score_responses(&packet));
    let score_path = dir.join(SCORE_FILE);
    match result {
        Ok(score) => {
            crate::files::write_json(&score_path, &score).map_err(|e| JudgeError::write(&score_path, e))?;
            Ok(score)
        }
        Err(e) => {
            if score_path.is_file() {
                let _ = std::fs::remove_file(&score_path);
            }
            Err(e)
        }
    }
}

/// Reads, validates and scores every response of `packet` (writes nothing).
pub fn score_responses(packet: &Packet) -> Result<PacketScore, JudgeError> {
    let repeats = count_repeats(packet)?;
    let mut judged = Vec::with_capacity(repeats);
    for k in 0..repeats {
        judged.push(Views::try_from_fn(|az| read_response(packet, k, az))?);
    }
    let judge_model = judged[0].v135.model.clone();
    for (k, views) in judged.iter().enumerate() {
        for (az, j) in views.iter() {
            if j.model != judge_model {
                let path = packet.response_path(k, az);
                return Err(JudgeError::file(
                    path,
                    format!(
                        "answered by model {:?}, other responses by {judge_model:?}; one score, one judge",
                        j.model
                    ),
                ));
            }
        }
    }
    let runs: Vec<RepeatScore> = judged.iter().enumerate().map(|(k, v)| score_repeat(k, v)).collect();
    let mut fingerprints: Vec<String> = Vec::new();
    for fp in judged.iter().flat_map(|v| [&v.v135, &v.v180, &v.v225]).filter_map(|j| j.system_fingerprint.clone()) {
        if !fingerprints.contains(&fp) {
            fingerprints.push(fp);
        }
    }
    let stat = |f: &dyn Fn(&RepeatScore) -> f64| Stat::of(&runs.iter().map(f).collect::<Vec<_>>());
    let per_criterion = Criteria::from_array(std::array::from_fn(|c| stat(&|r| *r.per_criterion.to_array()[c])));
    Ok(PacketScore {
        label: judge_label(&judge_model),
        gpt4o: is_gpt4o(&judge_model),
        subject: packet.manifest.subject.clone(),
        requested_model: packet.manifest.model.clone(),
        judge_model,
        system_fingerprints: fingerprints,
        repeats,
        score: stat(&|r| r.score),
        per_view: Views::from_fn(|az| stat(&|r| *r.per_view.get(az).expect("a judged view"))),
        per_criterion,
        view_weights: view_weights(),
        formula: "S = 0.5*S180 + 0.25*S135 + 0.25*S225; S_view = mean of the five criteria (1-10 each)".into(),
        code_version: packet.manifest.code_version.clone(),
        runs,
    })
}

/// The figures of repeat `k` from its three judged views.
pub fn score_repeat(k: usize, views: &Views<JudgedView>) -> RepeatScore {
    let per_view = views.map(|_, j| j.answer.scores.to_array().iter().map(|&&s| f64::from(s)).sum::<f64>() / 5.0);
    let per_criterion = Criteria::from_array(std::array::from_fn(|c| {
        weighted(&views.map(|_, j| f64::from(*j.answer.scores.to_array()[c])))
    }));
    RepeatScore {
        repeat: k,
        score: weighted(&per_view),
        per_view,
        per_criterion,
        answers: views.map(|az, j| ViewRecord {
            file: format!("{RESPONSES_DIR}/{}", response_name(k, az)),
            scores: j.answer.scores,
            view_score: *per_view.get(az).expect("a judged view"),
            rationale: j.answer.rationale.clone(),
            system_fingerprint: j.system_fingerprint.clone(),
        }),
    }
}

/// Reads and validates one response file.
fn read_response(packet: &Packet, k: usize, azimuth: u32) -> Result<JudgedView, JudgeError> {
    let path = packet.response_path(k, azimuth);
    let text = std::fs::read_to_string(&path).map_err(|e| JudgeError::file(&path, format!("cannot read: {e}")))?;
    parse_response(&text, azimuth).map_err(|msg| JudgeError::file(&path, msg))
}

/// The number of complete repeats in `responses/`: files `r<k>_view<θ>.json` for k = 0..R and every θ; any other
/// (visible) file there, a gap or a missing view is an error naming the file.
fn count_repeats(packet: &Packet) -> Result<usize, JudgeError> {
    let dir = packet.dir.join(RESPONSES_DIR);
    let entries = std::fs::read_dir(&dir).map_err(|e| {
        JudgeError::file(&dir, format!("no responses ({e}); run `avatarback judge send` or save the answers here"))
    })?;
    let mut seen = BTreeSet::new();
    for entry in entries {
        let entry = entry.map_err(|e| JudgeError::file(&dir, format!("cannot list: {e}")))?;
        let name = entry.file_name().to_string_lossy().into_owned();
        if name.starts_with('.') {
            continue;
        }
        let key = parse_response_name(&name).ok_or_else(|| {
            JudgeError::file(entry.path(), "unexpected file: responses are named r<k>_view<135|180|225>.json")
        })?;
        seen.insert(key);
    }
    let repeats = seen.iter().map(|&(k, _)| k + 1).max().unwrap_or(0);
    if repeats == 0 {
        return Err(JudgeError::file(&dir, "no responses; run `avatarback judge send` or save the answers here"));
    }
    for k in 0..repeats {
        for az in VIEWS {
            if !seen.contains(&(k, az)) {
                return Err(JudgeError::file(
                    packet.response_path(k, az),
                    "missing: every repeat needs all three views",
                ));
            }
        }
    }
    Ok(repeats)
}

/// `(k, θ)` from `r<k>_view<θ>.json`.
fn parse_response_name(name: &str) -> Option<(usize, u32)> {
    let (k, az) = name.strip_prefix('r')?.strip_suffix(".json")?.split_once("_view")?;
    let k: usize = k.parse().ok().filter(|_| k.chars().all(|c| c.is_ascii_digit()))?;
    let az: u32 = az.parse().ok().filter(|a| VIEWS.contains(a))?;
    (response_name(k, az) == name).then_some((k, az))
}
