//! The tiny procedural capture the avatar-training tests share (96×66 pixels, 3 timesteps, one held out), made once
//! per test process under the target's temporary folder; captures older test processes left behind are removed.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use avatarback::data::capture::{make_procedural_subject, CaptureConfig};

/// The capture's folder (made on first use).
pub fn dir() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let root = Path::new(env!("CARGO_TARGET_TMPDIR"));
        remove_stale_captures(root);
        let dir = root.join(format!("avatarback-test-capture-{}", std::process::id()));
        let cfg =
            CaptureConfig { scale: 0.12, timesteps: 3, test_timesteps: 1, back_views: 2, ..CaptureConfig::small(3) };
        make_procedural_subject(&cfg, &dir).expect("capture");
        dir
    })
}

/// Deletes captures left by earlier test processes (older than an hour, so concurrent runs keep theirs).
fn remove_stale_captures(root: &Path) {
    let hour = std::time::Duration::from_secs(3600);
    for entry in std::fs::read_dir(root).into_iter().flatten().flatten() {
        let stale = entry.metadata().and_then(|m| m.modified()).map(|t| t.elapsed().unwrap_or_default() > hour);
        if entry.file_name().to_string_lossy().starts_with("avatarback-test-capture-") && stale.unwrap_or(false) {
            let _ = std::fs::remove_dir_all(entry.path());
        }
    }
}
