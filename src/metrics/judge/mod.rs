//! The VLM-judge perceptual score of AvatarBack (main text eq. 10, supplement Table S2), done reproducibly.
//!
//! The paper asks GPT-4o to grade renders of the back of the head at 135°, 180° and 225° (0° = facing the camera) on
//! five criteria and combines them as S = 0.5·S₁₈₀ + 0.25·S₁₃₅ + 0.25·S₂₂₅, each S_θ the plain mean of the five
//! criteria. No model ships offline, so the work is split in three steps that each stand alone:
//!
//! 1. [`write_packet`] writes a self-contained *judge packet* per avatar: the front reference, the three renders,
//!    the exact prompt ([`rubric`]), the answer's JSON Schema ([`schema`]), one ready chat-completions body per view
//!    ([`request`]) and a manifest with the images' SHA-256.
//! 2. Anyone posts the requests to an OpenAI-compatible server — [`client::send_packet`] does it, or any other
//!    client — and the raw responses land in `responses/r<k>_view<θ>.json`.
//! 3. [`score_packet`] validates every answer against the schema and computes the weighted score, mean ± std over
//!    repeats, recording the judge's returned model id; a judge that is not GPT-4o is named for what it is.
//!
//! Without responses there is no score: nothing here ever makes a number up.

pub mod answer;
pub mod client;
pub mod packet;
pub mod request;
pub mod rubric;
pub mod schema;
pub mod score;
pub mod views;

use std::path::PathBuf;

pub use client::{send_packet, ClientConfig};
pub use packet::{read_packet, write_packet, Packet, PacketInputs, PacketManifest, RenderParams};
pub use rubric::Criteria;
pub use score::{judge_label, score_packet, PacketScore, Stat};
pub use views::{Views, VIEWS};

/// What went wrong while writing, sending or scoring a judge packet.
#[derive(Debug, thiserror::Error)]
pub enum JudgeError {
    /// The caller's [`PacketInputs`] are unusable (missing view, empty image, mismatched sizes).
    #[error("judge packet inputs: {0}")]
    Inputs(String),
    /// A file of the packet (manifest, image, request, response) is missing or wrong.
    #[error("{}: {msg}", .path.display())]
    File {
        /// The offending file.
        path: PathBuf,
        /// What is wrong with it, in one line.
        msg: String,
    },
    /// A file or folder could not be written.
    #[error("{}: cannot write: {msg}", .path.display())]
    Write {
        /// What was being written.
        path: PathBuf,
        /// The underlying failure.
        msg: String,
    },
    /// No API key in the environment, so the judge was not asked and no score exists.
    #[error("judge not run: no API key (set OPENAI_API_KEY or AVATARBACK_JUDGE_API_KEY; any non-empty value for a local server without keys)")]
    NoApiKey,
    /// The endpoint could not be reached or answered with an HTTP error.
    #[error("judge request {what} to {url} failed: {msg}")]
    Http {
        /// Which request (packet and view).
        what: String,
        /// The URL posted to.
        url: String,
        /// The transport error or the HTTP status with the server's message.
        msg: String,
    },
    /// The endpoint did not answer in time.
    #[error("judge request {what} to {url} timed out after {seconds} s")]
    Timeout {
        /// Which request (packet and view).
        what: String,
        /// The URL posted to.
        url: String,
        /// The limit that passed.
        seconds: f64,
    },
    /// The endpoint answered, but not with a valid judgement.
    #[error("judge answer for {what} from {url} is malformed: {msg}")]
    Answer {
        /// Which request (packet and view).
        what: String,
        /// The URL posted to.
        url: String,
        /// What is wrong with the answer.
        msg: String,
    },
}

impl JudgeError {
    /// A [`JudgeError::File`] about `path`.
    pub fn file(path: impl Into<PathBuf>, msg: impl Into<String>) -> Self {
        Self::File { path: path.into(), msg: msg.into() }
    }

    /// A [`JudgeError::Write`] about `path`, from any displayable failure (the full `anyhow` chain included).
    pub fn write(path: impl Into<PathBuf>, err: impl std::fmt::Display) -> Self {
        Self::Write { path: path.into(), msg: crate::error::one_line(&format!("{err:#}")) }
    }
}
