//! `avatarback judge`: ask a VLM judge about judge packets (`send`) or score answers saved by hand (`score`).
//!
//! The packets themselves come from `avatarback eval --judge-packets`; see [`crate::metrics::judge`]. A missing API
//! key, an HTTP error, a timeout or a malformed answer ends the command with one line and a non-zero exit code,
//! and no score is written.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::Result;

use crate::error::input_error;
use crate::metrics::judge::{self, ClientConfig, JudgeError, PacketScore};

/// The judge subcommands.
#[derive(Debug, clap::Subcommand)]
pub enum JudgeCommand {
    /// Post each packet's requests to an OpenAI-compatible server, store the responses, then score them.
    Send(SendArgs),
    /// Score responses already in each packet's `responses/` folder (offline).
    Score(ScoreArgs),
}

/// Arguments of `judge send`.
#[derive(Debug, clap::Args)]
pub struct SendArgs {
    /// Judge packet folders.
    #[arg(long, num_args = 1.., required = true)]
    pub packets: Vec<PathBuf>,
    /// API base URL (…/v1); defaults to $OPENAI_BASE_URL, else `https://api.openai.com/v1`.
    #[arg(long)]
    pub endpoint: Option<String>,
    /// Model to request instead of the one in the packet (e.g. a local vLLM's served model name).
    #[arg(long)]
    pub model: Option<String>,
    /// Times each view is asked; the score reports mean ± std over them.
    #[arg(long, default_value_t = 1)]
    pub repeats: usize,
    /// Limit for one request, in seconds.
    #[arg(long, default_value_t = 120.0)]
    pub timeout_s: f64,
}

/// Arguments of `judge score`.
#[derive(Debug, clap::Args)]
pub struct ScoreArgs {
    /// Judge packet folders.
    #[arg(long, num_args = 1.., required = true)]
    pub packets: Vec<PathBuf>,
}

/// Runs a judge subcommand.
pub fn run(cmd: JudgeCommand) -> Result<()> {
    match cmd {
        JudgeCommand::Send(args) => run_send(args),
        JudgeCommand::Score(args) => run_score(args),
    }
}

fn run_send(args: SendArgs) -> Result<()> {
    if args.repeats == 0 {
        return Err(input_error("--repeats", "must be at least 1"));
    }
    if !(args.timeout_s.is_finite() && args.timeout_s > 0.0 && args.timeout_s <= 86_400.0) {
        return Err(input_error("--timeout-s", format!("{} is not in (0, 86400]", args.timeout_s)));
    }
    let timeout = Duration::from_secs_f64(args.timeout_s);
    let cfg = ClientConfig::from_env(args.endpoint.as_deref(), args.model, args.repeats, timeout).map_err(cli_error)?;
    for dir in &args.packets {
        let score = judge::send_packet(dir, &cfg).map_err(cli_error)?;
        report(dir, &score);
    }
    Ok(())
}

fn run_score(args: ScoreArgs) -> Result<()> {
    for dir in &args.packets {
        let score = judge::score_packet(dir).map_err(cli_error)?;
        report(dir, &score);
    }
    Ok(())
}

/// One line per scored packet.
fn report(dir: &std::path::Path, s: &PacketScore) {
    let spread = s.score.std.map(|sd| format!(" ± {sd:.3}")).unwrap_or_default();
    println!(
        "{}: {} S = {:.3}{spread} (R = {}, judge {}) -> {}",
        dir.display(),
        s.label,
        s.score.mean,
        s.repeats,
        s.judge_model,
        dir.join(judge::score::SCORE_FILE).display()
    );
}

/// A judge error for the binary: problems with the user's files exit with 2, the rest with 1.
fn cli_error(e: JudgeError) -> anyhow::Error {
    match e {
        JudgeError::File { path, msg } => input_error(path, msg),
        JudgeError::Write { path, msg } => input_error(path, format!("cannot write: {msg}")),
        other => anyhow::Error::new(other),
    }
}
