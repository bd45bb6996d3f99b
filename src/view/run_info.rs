//! `/api/run.json`: what the page needs to know about the run — its avatars (with the labels the toggle shows),
//! timesteps, Gaussian counts, background, the renderer's 2D dilation, the scores of `metrics.json` (the run's and
//! its baseline's) and which of the run's figures exist.

use std::path::Path;

use serde_json::{json, Value};

use super::splats::SplatSource;
use crate::avatar::Avatar;
use crate::pipeline::run_avatar::{OpenRun, Variant};

/// The toggle's label of `variant` in `run`.
pub fn variant_label(run: &OpenRun, variant: Variant) -> &'static str {
    match variant {
        Variant::Baseline => run.config.avatar.kind().label(),
        Variant::Final if run.is_avatarback() => "AvatarBack",
        Variant::Final if run.config.avatar.kind().is_surfhead() => "SurFhead (final)",
        Variant::Final => "GaussianAvatars (final)",
    }
}

/// The run description served as `/api/run.json`.
pub fn run_json(run: &OpenRun, source: &SplatSource) -> Value {
    let variants: Vec<Value> = source
        .variants()
        .into_iter()
        .map(|v| {
            let avatar = source.avatar(v).expect("listed variant");
            json!({
                "key": v.to_string(),
                "label": variant_label(run, v),
                "gaussians": avatar.len(),
                "timesteps": avatar.num_timesteps(),
            })
        })
        .collect();
    let timesteps = source.variants().iter().filter_map(|&v| source.avatar(v)).map(Avatar::num_timesteps).min();
    let opts = run.render_options();
    let final_metrics = read_json(&run.dir.join("metrics.json"));
    let baseline_metrics =
        if run.is_avatarback() { read_json(&run.dir.join("baseline/metrics.json")) } else { final_metrics.clone() };
    let file = |rel: &str| run.dir.join(rel).is_file().then(|| format!("/files/{rel}"));
    json!({
        "name": run.config.name,
        "avatarback": run.is_avatarback(),
        "variants": variants,
        "timesteps": timesteps.unwrap_or(0),
        "background": run.background(),
        "render": { "eps2d": opts.eps2d, "antialiased": opts.antialiased },
        "metrics": { "baseline": baseline_metrics, "final": final_metrics },
        "files": {
            "comparison": file("comparison.png"),
            "turntable": file("turntable.png"),
            "report": file("eval/report.html"),
        },
    })
}

/// A JSON file's value, `null` when it is missing or unreadable.
fn read_json(path: &Path) -> Value {
    std::fs::read(path).ok().and_then(|b| serde_json::from_slice(&b).ok()).unwrap_or(Value::Null)
}
