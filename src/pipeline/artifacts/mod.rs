//! Typed artifacts that stages leave on disk and reload when a resumed run passes over them: the inverted
//! generator, the pseudo views with their cameras and masks, and the alignment between the avatar's and the
//! generator's frames. Each has `save(dir)` and `load(dir)`; `load` of what `save` wrote is exact (floats keep
//! their bits), and a missing or malformed file is an [`ArtifactError`] naming it.

mod alignment;
mod generator;
mod pseudo_views;

use std::path::{Path, PathBuf};

pub use alignment::Alignment;
pub use generator::InvertedGenerator;
pub use pseudo_views::{PseudoView, PseudoViews};

/// Why an artifact could not be loaded or saved.
#[derive(Debug, thiserror::Error)]
pub enum ArtifactError {
    /// A file the artifact consists of is absent.
    #[error("{}: missing (the stage that writes it has not completed)", .0.display())]
    Missing(PathBuf),
    /// A file exists but does not hold what it should.
    #[error("{}: {msg}", .path.display())]
    Malformed {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        msg: String,
    },
    /// Reading or writing failed.
    #[error("{}: {source}", .path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
}

impl ArtifactError {
    fn malformed(path: &Path, msg: impl std::fmt::Display) -> Self {
        Self::Malformed { path: path.to_path_buf(), msg: msg.to_string() }
    }
}

/// Reads a whole file, mapping absence and I/O failures to [`ArtifactError`].
fn read(path: &Path) -> Result<Vec<u8>, ArtifactError> {
    std::fs::read(path).map_err(|e| match e.kind() {
        std::io::ErrorKind::NotFound => ArtifactError::Missing(path.to_path_buf()),
        _ => ArtifactError::Io { path: path.to_path_buf(), source: e },
    })
}

/// Parses a JSON file.
fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, ArtifactError> {
    serde_json::from_slice(&read(path)?).map_err(|e| ArtifactError::malformed(path, e))
}

/// Writes a JSON file atomically.
fn write_json<T: serde::Serialize>(path: &Path, value: &T) -> Result<(), ArtifactError> {
    let bytes = serde_json::to_vec_pretty(value).map_err(|e| ArtifactError::malformed(path, e))?;
    write(path, &bytes)
}

/// Writes bytes atomically, creating the folder.
fn write(path: &Path, bytes: &[u8]) -> Result<(), ArtifactError> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| ArtifactError::Io { path: dir.to_path_buf(), source: e })?;
    }
    crate::files::write_atomically(path, bytes)
        .map_err(|e| ArtifactError::Io { path: path.to_path_buf(), source: std::io::Error::other(format!("{e:#}")) })
}
