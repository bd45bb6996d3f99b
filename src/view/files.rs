//! The run folder's files as the viewer serves them under `/files/`: a decoded relative path is resolved inside
//! the folder or refused, and a file's content type follows from its extension.
//!
//! Refused: absolute paths, empty, `.` and `..` components, backslashes, and anything whose canonical path (every
//! symlink followed) leaves the folder. Only regular files are served, never folder listings.

use std::path::{Path, PathBuf};

/// Why a path was not served.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PathRefusal {
    /// The path tries to leave the run folder (absolute, `..`, a symlink out, ...).
    #[error("{0}")]
    Outside(&'static str),
    /// Nothing (or no regular file) is there.
    #[error("no such file in the run folder")]
    NotFound,
}

/// The file `rel` (decoded, relative) of the folder whose canonical path is `root`.
pub fn resolve(root: &Path, rel: &str) -> Result<PathBuf, PathRefusal> {
    if rel.starts_with('/') {
        return Err(PathRefusal::Outside("absolute paths are refused"));
    }
    if rel.contains('\\') {
        return Err(PathRefusal::Outside("backslashes are refused"));
    }
    if rel.split('/').any(|c| c.is_empty() || c == "." || c == "..") {
        return Err(PathRefusal::Outside("empty, `.` and `..` path components are refused"));
    }
    let canonical = root.join(rel).canonicalize().map_err(|_| PathRefusal::NotFound)?;
    if !canonical.starts_with(root) {
        return Err(PathRefusal::Outside("the path leads outside the run folder"));
    }
    if !canonical.is_file() {
        return Err(PathRefusal::NotFound);
    }
    Ok(canonical)
}

/// The `Content-Type` of a file named `path`.
pub fn content_type(path: &Path) -> &'static str {
    let ext = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
    match ext.as_deref() {
        Some("html" | "htm") => "text/html; charset=utf-8",
        Some("js") => "text/javascript; charset=utf-8",
        Some("css") => "text/css; charset=utf-8",
        Some("json") => "application/json",
        Some("png") => "image/png",
        Some("jpg" | "jpeg") => "image/jpeg",
        Some("gif") => "image/gif",
        Some("svg") => "image/svg+xml",
        Some("mp4") => "video/mp4",
        Some("txt" | "md" | "toml" | "log" | "csv" | "obj") => "text/plain; charset=utf-8",
        _ => "application/octet-stream",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn escapes_are_refused_and_files_inside_are_found() {
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path().canonicalize().unwrap();
        std::fs::create_dir_all(root.join("run/sub")).unwrap();
        std::fs::write(root.join("run/sub/a.png"), b"x").unwrap();
        std::fs::write(root.join("secret.txt"), b"s").unwrap();
        let run = root.join("run");
        assert_eq!(resolve(&run, "sub/a.png").unwrap(), run.join("sub/a.png"));
        for bad in ["../secret.txt", "sub/../../secret.txt", "/etc/passwd", "sub//a.png", "./sub/a.png", "sub\\a.png"] {
            assert!(matches!(resolve(&run, bad), Err(PathRefusal::Outside(_))), "{bad}");
        }
        assert_eq!(resolve(&run, "sub"), Err(PathRefusal::NotFound));
        assert_eq!(resolve(&run, "nope.png"), Err(PathRefusal::NotFound));
        assert_eq!(content_type(Path::new("x/Comparison.PNG")), "image/png");
    }
}
