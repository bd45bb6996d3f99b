//! `batch report`: every finished subject's scores, baseline and AvatarBack, front and back, as Markdown, CSV and
//! JSON, with the mean and the spread (sample standard deviation) over the subjects.
//!
//! A run with AvatarBack stages holds the baseline's scores in `baseline/metrics.json` and the completed avatar's
//! in `metrics.json`; a reconstruct-only run has the baseline's in `metrics.json` and no AvatarBack row. Front is
//! the novel-view validation split (camera 8 on the training timesteps) and the self-reenactment test split
//! (held-out timesteps); back is the back views no stage ever trains on.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use serde::Serialize;

use super::plan::Plan;
use crate::pipeline::Metrics;

/// The two methods of a row.
pub const METHODS: [&str; 2] = ["baseline", "avatarback"];

/// The score columns: key, heading, decimals.
pub const COLUMNS: [(&str, &str, usize); 6] = [
    ("front_val_psnr", "front val PSNR", 2),
    ("front_val_ssim", "front val SSIM", 4),
    ("front_test_psnr", "front test PSNR", 2),
    ("front_test_ssim", "front test SSIM", 4),
    ("back_psnr", "back PSNR", 2),
    ("back_ssim", "back SSIM", 4),
];

/// One method's scores of one subject, by column key.
pub type Scores = BTreeMap<String, Option<f64>>;

/// One subject's scores.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SubjectScores {
    /// The subject.
    pub name: String,
    /// The GaussianAvatars baseline.
    pub baseline: Scores,
    /// The completed (AvatarBack) avatar, when the run had those stages.
    pub avatarback: Option<Scores>,
}

/// Mean and spread of one column over the subjects that have it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Stat {
    /// Mean.
    pub mean: f64,
    /// Sample standard deviation (`None` below two subjects).
    pub std: Option<f64>,
    /// Subjects counted.
    pub n: usize,
}

/// The whole report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Report {
    /// Finished subjects, in manifest order.
    pub subjects: Vec<SubjectScores>,
    /// Per method, per column: mean and spread.
    pub summary: BTreeMap<String, BTreeMap<String, Stat>>,
    /// Subjects without a finished run.
    pub missing: Vec<String>,
}

fn scores(m: &Metrics) -> Scores {
    let split = |s: Option<crate::avatar::evaluate::SplitScores>| (s.map(|s| s.psnr), s.map(|s| s.ssim));
    let (vp, vs) = split(m.val);
    let (tp, ts) = split(m.test);
    let (bp, bs) = split(m.back);
    COLUMNS.iter().map(|c| c.0.to_string()).zip([vp, vs, tp, ts, bp, bs]).collect()
}

fn read_metrics(path: &Path) -> Option<Metrics> {
    serde_json::from_slice(&std::fs::read(path).ok()?).ok()
}

/// The scores of a finished run folder (`None` when it has not finished).
pub fn run_scores(run_dir: &Path) -> Option<(Scores, Option<Scores>)> {
    if !crate::pipeline::run::is_finished(run_dir) {
        return None;
    }
    let root = scores(&read_metrics(&run_dir.join("metrics.json"))?);
    match read_metrics(&run_dir.join("baseline").join("metrics.json")) {
        Some(baseline) => Some((scores(&baseline), Some(root))),
        None => Some((root, None)),
    }
}

/// Mean and sample standard deviation of `values`.
pub fn stat(values: &[f64]) -> Option<Stat> {
    let n = values.len();
    if n == 0 {
        return None;
    }
    let mean = values.iter().sum::<f64>() / n as f64;
    let std = (n > 1).then(|| (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt());
    Some(Stat { mean, std, n })
}

/// The report of every subject of `plan`.
pub fn build_report(plan: &Plan) -> Report {
    let mut subjects = Vec::new();
    let mut missing = Vec::new();
    for s in &plan.subjects {
        match run_scores(&plan.run_dir(s)) {
            Some((baseline, avatarback)) => subjects.push(SubjectScores { name: s.name.clone(), baseline, avatarback }),
            None => missing.push(s.name.clone()),
        }
    }
    let mut summary = BTreeMap::new();
    for method in METHODS {
        let rows: Vec<&Scores> = subjects.iter().filter_map(|s| method_scores(s, method)).collect();
        if rows.is_empty() {
            continue;
        }
        let columns = COLUMNS
            .iter()
            .filter_map(|(key, _, _)| {
                let values: Vec<f64> = rows.iter().filter_map(|r| r.get(*key).copied().flatten()).collect();
                Some((key.to_string(), stat(&values)?))
            })
            .collect();
        summary.insert(method.to_string(), columns);
    }
    Report { subjects, summary, missing }
}

fn method_scores<'a>(s: &'a SubjectScores, method: &str) -> Option<&'a Scores> {
    if method == METHODS[0] {
        Some(&s.baseline)
    } else {
        s.avatarback.as_ref()
    }
}

fn method_label(method: &str) -> &str {
    if method == METHODS[0] {
        "baseline"
    } else {
        "AvatarBack"
    }
}

/// The Markdown table, one row per subject and method, then mean ± std per method.
pub fn markdown(r: &Report) -> String {
    let mut s = String::from("| subject | method |");
    COLUMNS.iter().for_each(|c| s += &format!(" {} |", c.1));
    s += "\n|---|---|";
    s += &"---:|".repeat(COLUMNS.len());
    s.push('\n');
    let cell = |v: Option<f64>, d: usize| v.map_or("n/a".to_string(), |v| format!("{v:.d$}"));
    for subject in &r.subjects {
        for method in METHODS {
            let Some(scores) = method_scores(subject, method) else { continue };
            let _ = write!(s, "| {} | {} |", subject.name, method_label(method));
            COLUMNS.iter().for_each(|c| s += &format!(" {} |", cell(scores.get(c.0).copied().flatten(), c.2)));
            s.push('\n');
        }
    }
    for (method, columns) in &r.summary {
        let n = columns.values().map(|st| st.n).max().unwrap_or(0);
        let _ = write!(s, "| mean ± std (n = {n}) | {} |", method_label(method));
        for (key, _, d) in COLUMNS {
            let text = columns.get(key).map_or("n/a".to_string(), |st| match st.std {
                Some(sd) => format!("{:.d$} ± {sd:.d$}", st.mean),
                None => format!("{:.d$}", st.mean),
            });
            let _ = write!(s, " {text} |");
        }
        s.push('\n');
    }
    s += "\nFront: novel-view validation (camera 8, training timesteps) and self-reenactment (held-out timesteps); \
          back: the back views no stage trains on. PSNR in dB; std is the sample standard deviation.\n";
    if !r.missing.is_empty() {
        let _ = writeln!(s, "\nNot finished (not in the table): {}.", r.missing.join(", "));
    }
    s
}

/// The CSV: `kind,subject,method,<columns>`; kind is `subject`, `mean` or `std`; empty cells for missing values.
pub fn csv(r: &Report) -> String {
    let mut s = String::from("kind,subject,method");
    COLUMNS.iter().for_each(|c| s += &format!(",{}", c.0));
    s.push('\n');
    let cell = |v: Option<f64>| v.map_or(String::new(), |v| v.to_string());
    for subject in &r.subjects {
        for method in METHODS {
            let Some(scores) = method_scores(subject, method) else { continue };
            let _ = write!(s, "subject,{},{method}", subject.name);
            COLUMNS.iter().for_each(|c| s += &format!(",{}", cell(scores.get(c.0).copied().flatten())));
            s.push('\n');
        }
    }
    for (method, columns) in &r.summary {
        for (kind, pick) in [("mean", (|st: &Stat| Some(st.mean)) as fn(&Stat) -> Option<f64>), ("std", |st| st.std)] {
            let _ = write!(s, "{kind},,{method}");
            COLUMNS.iter().for_each(|c| s += &format!(",{}", cell(columns.get(c.0).and_then(pick))));
            s.push('\n');
        }
    }
    s
}

/// Writes `report.md`, `report.csv` and `report.json` into `dir`.
pub fn write_report(dir: &Path, r: &Report) -> anyhow::Result<()> {
    crate::files::write_atomically(&dir.join("report.md"), markdown(r).as_bytes())?;
    crate::files::write_atomically(&dir.join("report.csv"), csv(r).as_bytes())?;
    crate::files::write_json(&dir.join("report.json"), r)
}
