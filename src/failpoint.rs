//! Fault injection for the crash-and-resume tests: named points in the code where the process can kill itself.
//!
//! `AVATARBACK_KILL_AT=<point>` makes the process send itself SIGKILL when it reaches `<point>`, so a test can
//! crash the real binary at an exact moment (half-way through writing a file, inside densification, during
//! evaluation, between stages) instead of racing a timer. Points are `write:<file name>` (after half of the file's
//! bytes reached its temporary file), `densify@<iteration>`, `eval@<iteration>` and `stage-done:<stage>`. Unset,
//! every point is one cached comparison.

use std::sync::OnceLock;

/// The environment variable that names the point to die at.
pub const KILL_AT_VAR: &str = "AVATARBACK_KILL_AT";

fn target() -> Option<&'static str> {
    static TARGET: OnceLock<Option<String>> = OnceLock::new();
    TARGET.get_or_init(|| std::env::var(KILL_AT_VAR).ok().filter(|s| !s.is_empty())).as_deref()
}

/// Whether any kill point is armed (lets callers skip building point names).
pub fn armed() -> bool {
    target().is_some()
}

/// Dies with SIGKILL if `point` is the armed one.
pub fn reached(point: &str) {
    if target() == Some(point) {
        kill_self();
    }
}

/// [`reached`] for a point built lazily (only formatted when a point is armed).
pub fn reached_with(point: impl FnOnce() -> String) {
    if armed() {
        reached(&point());
    }
}

#[cfg(unix)]
fn kill_self() -> ! {
    // SAFETY: kill(2) on our own pid has no memory-safety preconditions.
    unsafe {
        libc::kill(libc::getpid(), libc::SIGKILL);
    }
    loop {
        std::thread::park();
    }
}

#[cfg(not(unix))]
fn kill_self() -> ! {
    std::process::abort()
}
