//! Errors that reach the user: bad input files and bad arguments.
//!
//! Everything that comes from outside the program (a PLY, a camera JSON, a dataset folder, a checkpoint, a weights
//! file) is validated at the edge and reported as an [`InputError`] naming the file and the problem. The binary maps
//! an `InputError` anywhere in an error chain to exit code 2; other failures exit with 1. Neither prints a panic trace.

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

/// Exit code for an error chain: 2 when any cause is an [`InputError`], 1 otherwise.
pub fn exit_code(err: &anyhow::Error) -> i32 {
    if err.chain().any(|e| e.downcast_ref::<InputError>().is_some()) {
        2
    } else {
        1
    }
}
