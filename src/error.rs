//! Errors that reach the user: bad input files and bad arguments.
//!
//! Everything that comes from outside the program (a PLY, a camera JSON, a dataset folder, a checkpoint, a weights
//! file) is validated at the edge and reported as an [`InputError`] naming the file and the problem. The binary maps
//! an `InputError` (or an I/O error on a file, such as an unwritable output or a full disk) anywhere in an error
//! chain to exit code 2, a preempted run to 75 ([`crate::preempt`]); other failures exit with 1. Neither prints a panic trace.

use std::path::{Path, PathBuf};

/// A problem with something the user gave us, tied to the file (or argument) it came from.
#[derive(Debug, thiserror::Error)]
#[error("{}: {msg}", .path.display())]
pub struct InputError {
    /// The offending file, or the argument name for command-line values.
    pub path: PathBuf,
    /// What is wrong, in one line.
    pub msg: String,
}

impl InputError {
    /// An error about `path` with the message `msg`.
    pub fn new(path: impl AsRef<Path>, msg: impl Into<String>) -> Self {
        Self { path: path.as_ref().to_path_buf(), msg: msg.into() }
    }
}

/// Shorthand to build an `anyhow::Error` carrying an [`InputError`].
pub fn input_error(path: impl AsRef<Path>, msg: impl Into<String>) -> anyhow::Error {
    InputError::new(path, msg).into()
}

/// Exit code for an error chain: [`crate::preempt::EXIT_CODE`] for a run stopped on SIGUSR1, 2 when any cause is an [`InputError`] or an I/O error (a file that cannot be read
/// or written: missing, unwritable, a full disk), 1 otherwise.
pub fn exit_code(err: &anyhow::Error) -> i32 {
    if err.chain().any(|e| e.downcast_ref::<crate::preempt::Preempted>().is_some()) {
        return crate::preempt::EXIT_CODE;
    }
    let user_side = |e: &(dyn std::error::Error + 'static)| {
        e.downcast_ref::<InputError>().is_some() || e.downcast_ref::<std::io::Error>().is_some()
    };
    if err.chain().any(user_side) {
        2
    } else {
        1
    }
}

/// A TOML parse or schema error of `text` as one line: `line L, column C: message` (the `toml` crate's own
/// rendering spans several lines with a snippet of the file).
pub fn toml_error_line(text: &str, err: &toml::de::Error) -> String {
    let message = one_line(err.message());
    match err.span() {
        Some(span) => {
            let before = &text[..span.start.min(text.len())];
            let line = before.matches('\n').count() + 1;
            let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
            format!("line {line}, column {column}: {message}")
        }
        None => message,
    }
}

/// `text` with its lines joined by spaces (messages that reach the user are one line).
pub fn one_line(text: &str) -> String {
    text.lines().map(str::trim).filter(|l| !l.is_empty()).collect::<Vec<_>>().join(" ")
}
