//! Progress bars: one style for every long-running step (stages, captures, population renders, prior training).

use indicatif::{ProgressBar, ProgressStyle};

/// A bar of `len` steps starting at `pos`, labelled `prefix`; hidden when `show` is false (tests, quiet runs).
pub fn bar(show: bool, prefix: &str, len: u64, pos: u64) -> ProgressBar {
    if !show {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new(len);
    let style = ProgressStyle::with_template("{prefix} {bar:30} {pos}/{len} [{elapsed_precise} < {eta_precise}] {msg}")
        .unwrap_or_else(|_| ProgressStyle::default_bar());
    bar.set_style(style);
    bar.set_prefix(prefix.to_string());
    bar.set_position(pos);
    bar
}
