//! The report's tables as plain rows of text, laid out as the papers' tables are (frontal fidelity on the
//! novel-view camera and the held-out timesteps; the back of the head against ground truth and as a distribution;
//! back-view PSNR per azimuth), shared by the Markdown and the HTML writers.

use crate::eval::record::{EvalRecord, Protocol, VariantRecord};
use crate::eval::scores::{MaskedPair, ScoreSet};
use crate::eval::splits::SplitRecord;

/// A table: title, header cells, rows of cells, and a note under it.
pub struct Table {
    /// Caption.
    pub title: String,
    /// Column headers.
    pub header: Vec<String>,
    /// Rows.
    pub rows: Vec<Vec<String>>,
    /// What the numbers are.
    pub note: String,
}

/// The score set a protocol's tables show.
fn headline(pair: &MaskedPair, protocol: Protocol) -> ScoreSet {
    if protocol.masked() {
        pair.masked
    } else {
        pair.unmasked
    }
}

fn headline_lpips(set: &ScoreSet) -> String {
    set.lpips.map_or_else(|| "–".into(), |l| format!("{:.4}", l.zero_one_quirk))
}

fn split_cells(split: Option<&SplitRecord>, protocol: Protocol) -> Vec<String> {
    match split {
        Some(s) => {
            let h = headline(&s.mean, protocol);
            vec![format!("{:.2}", h.psnr_mean_of_channels), format!("{:.4}", h.ssim), headline_lpips(&h)]
        }
        None => vec!["–".into(); 3],
    }
}

fn count(split: Option<&SplitRecord>) -> usize {
    split.map_or(0, |s| s.images)
}

/// Frontal fidelity (GaussianAvatars' Table layout): novel view and self-reenactment.
pub fn frontal(record: &EvalRecord) -> Table {
    let p = record.conventions.protocol;
    let rows = record
        .variants
        .iter()
        .map(|v| {
            let mut row = vec![v.label.clone()];
            row.extend(split_cells(v.val.as_ref(), p));
            row.extend(split_cells(v.test.as_ref(), p));
            row
        })
        .collect();
    let first = record.variants.first();
    Table {
        title: "Frontal fidelity".into(),
        header: ["Method", "NVS PSNR ↑", "NVS SSIM ↑", "NVS LPIPS ↓", "Self-reenact PSNR ↑", "SSIM ↑", "LPIPS ↓"]
            .map(String::from)
            .to_vec(),
        rows,
        note: format!(
            "{} protocol ({}); PSNR = mean of per-channel PSNRs; LPIPS with [0,1] inputs (the range quirk the \
             published tables share; the correct [-1,1] values are in metrics.json). Novel view: {} images; \
             self-reenactment: {} images.",
            protocol_name(p),
            if p.masked() { "inside the foreground mask" } else { "whole images" },
            count(first.and_then(|v| v.val.as_ref())),
            count(first.and_then(|v| v.test.as_ref())),
        ),
    }
}

/// The back of the head: scores against held-out ground truth, and the distribution metrics.
pub fn back(record: &EvalRecord) -> Table {
    let p = record.conventions.protocol;
    let (fd, kd) = record
        .variants
        .iter()
        .find_map(|v| v.distribution.as_ref())
        .map_or(("FID".to_string(), "KID".to_string()), |d| (d.fd_label.clone(), d.kd_label.clone()));
    let rows = record.variants.iter().map(|v| back_row(v, p)).collect();
    let info = &record.distribution;
    let reference = info.reference.as_ref().map_or_else(|| "none".into(), |(name, n)| format!("{name}, N = {n}"));
    Table {
        title: "Back of the head".into(),
        header: vec![
            "Method".into(),
            "Back PSNR ↑".into(),
            "Back SSIM ↑".into(),
            "Back LPIPS ↓".into(),
            format!("{fd} ↓"),
            format!("{kd} ×10³ ↓"),
            "N renders".into(),
        ],
        rows,
        note: format!(
            "PSNR/SSIM/LPIPS against the capture's held-out back views ({} images). Distribution metrics: {}; {}.{}",
            count(record.variants.first().and_then(|v| v.back.as_ref())),
            info.features,
            info.note,
            if info.reference.is_some() {
                format!(
                    " Renders at azimuths {}° over timesteps {:?}, {}² pixels; reference: {}; KID over {} subsets of {} \
                     (seed {}).",
                    info.azimuths_deg.iter().map(|a| format!("{a:.0}")).collect::<Vec<_>>().join("/"),
                    info.timesteps,
                    info.resolution,
                    reference,
                    info.kid.0,
                    info.kid.1,
                    info.kid.2
                )
            } else {
                String::new()
            }
        ),
    }
}

fn back_row(v: &VariantRecord, p: Protocol) -> Vec<String> {
    let mut row = vec![v.label.clone()];
    row.extend(split_cells(v.back.as_ref(), p));
    match &v.distribution {
        Some(d) => {
            row.push(format!("{:.2}", d.fd));
            row.push(format!("{:.2} ± {:.2}", d.kd_mean * 1e3, d.kd_std * 1e3));
            row.push(d.n_renders.to_string());
        }
        None => row.extend(["–", "–", "–"].map(String::from)),
    }
    row
}

/// Back-view PSNR per azimuth (mean over timesteps), one column per avatar.
pub fn per_azimuth(record: &EvalRecord) -> Table {
    let p = record.conventions.protocol;
    let azimuths: Vec<f32> =
        record.variants.first().map(|v| v.back_by_azimuth.iter().map(|a| a.azimuth_deg).collect()).unwrap_or_default();
    let rows = azimuths
        .iter()
        .enumerate()
        .map(|(i, az)| {
            let mut row = vec![format!("{az:.0}°")];
            for v in &record.variants {
                row.push(v.back_by_azimuth.get(i).map_or_else(
                    || "–".into(),
                    |a| {
                        let h = headline(&a.mean, p);
                        format!("{:.2} / {}", h.psnr_mean_of_channels, headline_lpips(&h))
                    },
                ));
            }
            row
        })
        .collect();
    let mut header = vec!["Azimuth".to_string()];
    header.extend(record.variants.iter().map(|v| format!("{} PSNR / LPIPS", v.label)));
    Table {
        title: "Back views per azimuth".into(),
        header,
        rows,
        note: "0° faces the camera; 180° is the back of the head. Mean over the timesteps of each azimuth.".into(),
    }
}

/// The VLM judge's scores (AvatarBack's Table I layout: criteria × avatars), when a judge answered the packets.
pub fn judge(record: &EvalRecord) -> Option<Table> {
    let scored: Vec<(&str, &crate::eval::judge::JudgeSummary)> = record
        .variants
        .iter()
        .filter_map(|v| {
            let entry = record.judge.iter().find(|j| j.key == v.key)?;
            Some((v.label.as_str(), entry.score.as_ref()?))
        })
        .collect();
    let first = scored.first()?.1;
    let stat = |m: f64, s: Option<f64>| s.map_or_else(|| format!("{m:.3}"), |s| format!("{m:.3} ± {s:.3}"));
    let names =
        ["Clarity", "Structural integrity", "Texture quality", "Colour & lighting consistency", "Overall perception"];
    let mut rows: Vec<Vec<String>> = names
        .iter()
        .enumerate()
        .map(|(i, n)| {
            let mut row = vec![format!("{n} ↑")];
            row.extend(scored.iter().map(|(_, j)| j.per_criterion.get(i).map_or("–".into(), |c| stat(c.1, c.2))));
            row
        })
        .collect();
    let mut overall = vec!["Overall score ↑".to_string()];
    overall.extend(scored.iter().map(|(_, j)| stat(j.overall.0, j.overall.1)));
    rows.push(overall);
    let mut header = vec!["Criterion".to_string()];
    header.extend(scored.iter().map(|(l, _)| (*l).to_string()));
    Some(Table {
        title: first.label.clone(),
        header,
        rows,
        note: format!(
            "Judge {} over {} repeat(s); S = 0.5·S180 + 0.25·S135 + 0.25·S225, each view the mean of the five \
             criteria on a 1–10 scale.",
            first.judge_model, first.repeats
        ),
    })
}

/// The protocol's name in captions.
pub fn protocol_name(p: Protocol) -> &'static str {
    match p {
        Protocol::Ga => "GaussianAvatars",
        Protocol::Surfhead => "SurFhead",
    }
}
