//! `avatarback eval-prior`: the prior's held-out measurement (docs in `ssg::heldout`): per held-out seed, back-view
//! and held-out front-view scores of the generator at w_avg and after inverting the frontal rig's views, as JSON,
//! a Markdown table and one sheet per subject (rows: ground truth, w_avg, inverted, and refined with `--refiner`).

use std::path::PathBuf;

use crate::data::population::GeneratorFrame;
use crate::device::{open, Backend};
use crate::files::{write_json, write_png};
use crate::pipeline::avatarback::synthesize::checked_refiner;
use crate::prior::Generator;
use crate::ssg::heldout::{back_azimuths, evaluate_held_out, HeldOutOptions, SubjectResult};
use crate::ssg::invert::InvertConfig;

/// Arguments of `avatarback eval-prior`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Generator weights.
    #[arg(long)]
    pub prior: PathBuf,
    /// Held-out subjects to measure.
    #[arg(long, default_value_t = 8)]
    pub subjects: usize,
    /// Index of the first held-out subject.
    #[arg(long, default_value_t = 0)]
    pub first: u64,
    /// Stage-1 (latent) steps.
    #[arg(long, default_value_t = 300)]
    pub latent_steps: usize,
    /// Stage-2 (weights) steps.
    #[arg(long, default_value_t = 200)]
    pub weight_steps: usize,
    /// A refiner (GCFSR weights) to score on the inverted generator's back views (with vs without).
    #[arg(long)]
    pub refiner: Option<PathBuf>,
    /// A `fit` run of a held-out subject's capture, as SEED=RUN_DIR (repeatable): its baseline and final avatar
    /// are scored from the same back cameras.
    #[arg(long = "run", value_name = "SEED=RUN_DIR")]
    pub runs: Vec<String>,
    /// Output folder.
    #[arg(long, default_value = "runs/eval-prior")]
    pub out: PathBuf,
    /// Compute backend.
    #[arg(long, value_enum, default_value = "cpu")]
    pub device: Backend,
}

fn markdown(results: &[SubjectResult]) -> String {
    let refined = results.iter().all(|r| r.refined.is_some()) && !results.is_empty();
    let mut md = String::from(
        "| seed | hair | back PSNR w_avg | back PSNR inverted | back SSIM w_avg | back SSIM inverted | front PSNR inverted |",
    );
    md += if refined { " back PSNR refined | back SSIM refined |\n" } else { "\n" };
    md += &"| --- ".repeat(if refined { 9 } else { 7 });
    md += "|\n";
    let row = |label: &str, hair: &str, v: [f64; 7]| {
        let mut line =
            format!("| {label} | {hair} | {:.2} | {:.2} | {:.4} | {:.4} | {:.2} |", v[0], v[1], v[2], v[3], v[4]);
        if refined {
            line += &format!(" {:.2} | {:.4} |", v[5], v[6]);
        }
        line + "\n"
    };
    let values = |r: &SubjectResult| {
        let (rp, rs) = r.refined.map_or((f64::NAN, f64::NAN), |s| (s.back_psnr, s.back_ssim));
        [
            r.w_avg.back_psnr,
            r.inverted.back_psnr,
            r.w_avg.back_ssim,
            r.inverted.back_ssim,
            r.inverted.front_psnr,
            rp,
            rs,
        ]
    };
    for r in results {
        md += &row(&r.seed.to_string(), &r.hairstyle, values(r));
    }
    let n = results.len().max(1) as f64;
    let mut mean = [0.0; 7];
    for r in results {
        mean.iter_mut().zip(values(r)).for_each(|(m, v)| *m += v / n);
    }
    md += &row("mean", "", mean);
    md + &fitted_table(results)
}

/// Back views of `fit`'s avatars beside the inverted prior's, for the subjects with a run.
fn fitted_table(results: &[SubjectResult]) -> String {
    let with_runs: Vec<&SubjectResult> = results.iter().filter(|r| r.fitted.is_some()).collect();
    if with_runs.is_empty() {
        return String::new();
    }
    let mut md = String::from(
        "\n| seed | hair | back PSNR / SSIM baseline avatar | AvatarBack avatar | inverted prior | inverted + refiner |\n\
         | --- | --- | --- | --- | --- | --- |\n",
    );
    let cell = |p: f64, s: f64| format!("{p:.2} / {s:.4}");
    for r in with_runs {
        let [base, done] = r.fitted.expect("filtered");
        let refined = r.refined.map_or("n/a".to_string(), |x| cell(x.back_psnr, x.back_ssim));
        md += &format!(
            "| {} | {} | {} | {} | {} | {} |\n",
            r.seed,
            r.hairstyle,
            cell(base.back_psnr, base.back_ssim),
            cell(done.back_psnr, done.back_ssim),
            cell(r.inverted.back_psnr, r.inverted.back_ssim),
            refined
        );
    }
    md
}

/// `SEED=RUN_DIR` → (seed, folder); the folder must hold a finished run with a baseline.
fn parse_run(arg: &str) -> anyhow::Result<(u64, PathBuf)> {
    let bad = |msg: &str| crate::error::input_error("--run", format!("{arg:?}: {msg}"));
    let (seed, dir) = arg.split_once('=').ok_or_else(|| bad("expected SEED=RUN_DIR"))?;
    let seed: u64 = seed.parse().map_err(|_| bad("the seed is not a number"))?;
    let dir = PathBuf::from(dir);
    if !dir.join("baseline/point_cloud.ply").is_file() || !dir.join("point_cloud.ply").is_file() {
        return Err(bad("not a finished AvatarBack run (no baseline/point_cloud.ply and point_cloud.ply)"));
    }
    Ok((seed, dir))
}

/// Runs the measurement and writes its files.
pub fn run(args: Args) -> anyhow::Result<()> {
    let device = open(args.device)?.autodiff();
    let g = Generator::load(&args.prior, &device)?;
    let mut invert = InvertConfig::default();
    invert.latent.steps = args.latent_steps;
    invert.weights.steps = args.weight_steps;
    let opts = HeldOutOptions {
        first: args.first,
        subjects: args.subjects,
        invert,
        supersample: 3,
        frame: GeneratorFrame::PROCEDURAL,
        refiner: args.refiner.as_ref().map(|p| checked_refiner(p, g.output_resolution(), &device)).transpose()?,
        runs: args.runs.iter().map(|r| parse_run(r)).collect::<anyhow::Result<_>>()?,
    };
    let (results, sheets) = evaluate_held_out(&g, &opts)?;
    let md = markdown(&results);
    crate::files::write_dir_atomically(&args.out, |dir| {
        write_json(
            &dir.join("heldout.json"),
            &serde_json::json!({ "back_azimuths_deg": back_azimuths(), "subjects": results }),
        )?;
        crate::files::write_atomically(&dir.join("heldout.md"), md.as_bytes())?;
        for (r, sheet) in results.iter().zip(&sheets) {
            write_png(&dir.join(format!("seed-{}.png", r.seed)), sheet)?;
        }
        Ok(())
    })?;
    print!("{md}");
    Ok(())
}
