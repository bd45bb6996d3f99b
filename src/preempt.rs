//! Preemption: a cluster engine warns a job before it stops it, and `fit` turns the warning into a checkpoint.
//!
//! Slurm's `--signal=USR1@120` sends SIGUSR1 to the job's tasks two minutes before their time limit (and
//! `scancel --signal=USR1` does the same at any moment). [`install`] makes SIGUSR1 set a flag instead of ending the
//! process; the training loop polls [`requested`] after every iteration, writes a checkpoint at the next iteration
//! boundary and stops, and `fit` then fails with [`Preempted`], which the binary maps to exit code [`EXIT_CODE`]. A
//! job script that sees that code requeues the task, whose next run resumes bit-exactly with `fit --resume`.
//!
//! The handler only stores to an atomic, the one thing a signal handler may safely do.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};

/// Exit code of a process that stopped on SIGUSR1 after writing its checkpoint (`EX_TEMPFAIL`: try again).
pub const EXIT_CODE: i32 = 75;

static REQUESTED: AtomicBool = AtomicBool::new(false);

/// `fit` stopped on SIGUSR1 after writing a checkpoint; the run continues with `fit --resume`.
#[derive(Debug, thiserror::Error)]
#[error("preempted (SIGUSR1): checkpoint written; continue with `avatarback fit --resume {}`", .run_dir.display())]
pub struct Preempted {
    /// The run folder to resume.
    pub run_dir: PathBuf,
}

/// Makes SIGUSR1 request a stop at the next iteration boundary instead of ending the process. Idempotent.
#[cfg(unix)]
pub fn install() {
    extern "C" fn on_signal(_: libc::c_int) {
        REQUESTED.store(true, Ordering::SeqCst);
    }
    // SAFETY: a zeroed sigaction with a handler that only stores to an atomic; SA_RESTART keeps interrupted
    // system calls (file writes, sleeps) going instead of failing with EINTR.
    unsafe {
        let mut action: libc::sigaction = std::mem::zeroed();
        action.sa_sigaction = on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t;
        action.sa_flags = libc::SA_RESTART;
        libc::sigemptyset(&mut action.sa_mask);
        libc::sigaction(libc::SIGUSR1, &action, std::ptr::null_mut());
    }
}

/// Without Unix signals there is nothing to install.
#[cfg(not(unix))]
pub fn install() {}

/// Whether a stop was requested (SIGUSR1 arrived, or [`request`] was called).
pub fn requested() -> bool {
    REQUESTED.load(Ordering::SeqCst)
}

/// Requests a stop from inside the process, as the signal would.
pub fn request() {
    REQUESTED.store(true, Ordering::SeqCst);
}

/// Forgets a request (for a process that runs several fits, such as a test).
pub fn clear() {
    REQUESTED.store(false, Ordering::SeqCst);
}

#[cfg(all(test, unix))]
mod tests {
    use super::*;

    #[test]
    fn sigusr1_sets_the_flag_instead_of_ending_the_process() {
        install();
        clear();
        assert!(!requested());
        // SAFETY: raise(3) delivers the signal to this thread; the handler above is installed.
        let rc = unsafe { libc::raise(libc::SIGUSR1) };
        assert_eq!(rc, 0);
        assert!(requested(), "the handler did not run");
        clear();
        assert!(!requested());
    }
}
