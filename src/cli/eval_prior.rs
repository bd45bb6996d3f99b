//! `avatarback eval-prior`: the prior's held-out measurement (docs in `ssg::heldout`): per held-out seed, back-view
//! and held-out front-view scores of the generator at w_avg and after inverting the frontal rig's views, as JSON,
//! a Markdown table and one sheet per subject (rows: ground truth, w_avg, inverted).

use std::path::PathBuf;

use crate::data::population::GeneratorFrame;
use crate::device::{open, Backend};
use crate::files::{write_json, write_png};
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
    /// Output folder.
    #[arg(long, default_value = "runs/eval-prior")]
    pub out: PathBuf,
    /// Compute backend.
    #[arg(long, value_enum, default_value = "cpu")]
    pub device: Backend,
}

fn markdown(results: &[SubjectResult]) -> String {
    let mut md = String::from(
        "| seed | hair | back PSNR w_avg | back PSNR inverted | back SSIM w_avg | back SSIM inverted | front PSNR inverted |\n\
         | --- | --- | --- | --- | --- | --- | --- |\n",
    );
    for r in results {
        md += &format!(
            "| {} | {} | {:.2} | {:.2} | {:.4} | {:.4} | {:.2} |\n",
            r.seed,
            r.hairstyle,
            r.w_avg.back_psnr,
            r.inverted.back_psnr,
            r.w_avg.back_ssim,
            r.inverted.back_ssim,
            r.inverted.front_psnr
        );
    }
    let n = results.len().max(1) as f64;
    let mean = |f: fn(&SubjectResult) -> f64| results.iter().map(f).sum::<f64>() / n;
    md += &format!(
        "| mean | | {:.2} | {:.2} | {:.4} | {:.4} | {:.2} |\n",
        mean(|r| r.w_avg.back_psnr),
        mean(|r| r.inverted.back_psnr),
        mean(|r| r.w_avg.back_ssim),
        mean(|r| r.inverted.back_ssim),
        mean(|r| r.inverted.front_psnr)
    );
    md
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
