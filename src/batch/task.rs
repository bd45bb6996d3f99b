//! One worker task: fit one subject of a plan, whichever engine started it and however often it was restarted.
//!
//! A finished run (`finished.json`) is left alone; a run folder with its `run.json` is continued with `fit
//! --resume` (bit-exact on the CPU); anything else starts the subject's fit afresh (a folder without `run.json` was
//! killed before its first file and is removed first). The task holds an exclusive lock on the subject for its
//! whole life, so two workers can never write one run folder, and records what it did in
//! `<out>/.batch/state/<subject>.json` for `batch status`.

use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::plan::{batch_dir, state_path, Plan, PlannedSubject};
use crate::device::Backend;

/// What the task runs.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum TaskAction {
    /// The run in this folder is complete: nothing to do.
    AlreadyFinished(PathBuf),
    /// `fit --resume <folder>`.
    Resume(PathBuf),
    /// `fit --config <config> [--data <data>] --out <out> --device <device>`.
    Fresh {
        /// The subject's complete config.
        config: PathBuf,
        /// Its dataset (`None`: the procedural capture).
        data: Option<PathBuf>,
        /// A converted FLAME model.
        head_model: Option<PathBuf>,
        /// The plan's output folder (the run lands in `<out>/<subject>`).
        out: PathBuf,
        /// The backend.
        device: Backend,
    },
}

impl TaskAction {
    /// The command line this action amounts to, for the log.
    pub fn describe(&self) -> String {
        match self {
            TaskAction::AlreadyFinished(d) => format!("{} is finished; nothing to do", d.display()),
            TaskAction::Resume(d) => format!("avatarback fit --resume {}", d.display()),
            TaskAction::Fresh { config, data, out, device, .. } => {
                let data = data.as_ref().map(|d| format!(" --data {}", d.display())).unwrap_or_default();
                format!("avatarback fit --config {}{data} --out {} --device {device}", config.display(), out.display())
            }
        }
    }
}

/// Decides what `subject`'s task runs, removing a run folder that was killed before it recorded its inputs.
pub fn decide(plan: &Plan, subject: &PlannedSubject) -> std::io::Result<TaskAction> {
    let run_dir = plan.run_dir(subject);
    if crate::pipeline::run::is_finished(&run_dir) {
        return Ok(TaskAction::AlreadyFinished(run_dir));
    }
    if run_dir.join("run.json").is_file() && run_dir.join("config.toml").is_file() {
        return Ok(TaskAction::Resume(run_dir));
    }
    if run_dir.exists() {
        std::fs::remove_dir_all(&run_dir)?;
    }
    Ok(TaskAction::Fresh {
        config: subject.config.clone(),
        data: subject.data.clone(),
        head_model: subject.head_model.clone(),
        out: plan.out.clone(),
        device: plan.resources.device,
    })
}

/// Where a subject's last task got to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Phase {
    /// A task is (or was, if it was killed) working on it.
    Running,
    /// The run finished.
    Done,
    /// The task stopped on SIGUSR1 with a checkpoint.
    Preempted,
    /// The fit failed; `error` says why.
    Failed,
}

/// `<out>/.batch/state/<subject>.json`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct TaskState {
    /// Where the task got to.
    pub phase: Phase,
    /// The task's process id.
    pub pid: u32,
    /// The host it ran on.
    pub host: String,
    /// The engine's job id (`SLURM_ARRAY_JOB_ID_SLURM_ARRAY_TASK_ID`, or `SLURM_JOB_ID`), when there is one.
    pub job: Option<String>,
    /// The error line of a failed fit.
    pub error: Option<String>,
    /// Seconds since the Unix epoch when this was written.
    pub time: u64,
}

impl TaskState {
    /// A state of this process, now.
    pub fn now(phase: Phase, error: Option<String>) -> Self {
        let time = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs());
        Self { phase, pid: std::process::id(), host: host_name(), job: engine_job(), error, time }
    }

    /// Whether the process that wrote this state is still alive (only knowable on the same host).
    pub fn process_alive(&self) -> Option<bool> {
        if self.host != host_name() {
            return None;
        }
        // SAFETY: kill(2) with signal 0 only checks that the process exists.
        let rc = unsafe { libc::kill(self.pid as libc::pid_t, 0) };
        Some(rc == 0 || std::io::Error::last_os_error().raw_os_error() == Some(libc::EPERM))
    }
}

/// This machine's host name.
pub fn host_name() -> String {
    let mut buf = [0u8; 256];
    // SAFETY: gethostname writes at most buf.len() bytes into buf.
    let rc = unsafe { libc::gethostname(buf.as_mut_ptr().cast(), buf.len()) };
    if rc != 0 {
        return "unknown".into();
    }
    let end = buf.iter().position(|&b| b == 0).unwrap_or(buf.len());
    String::from_utf8_lossy(&buf[..end]).into_owned()
}

fn engine_job() -> Option<String> {
    let var = |k: &str| std::env::var(k).ok().filter(|v| !v.is_empty());
    match (var("SLURM_ARRAY_JOB_ID"), var("SLURM_ARRAY_TASK_ID")) {
        (Some(a), Some(t)) => Some(format!("{a}_{t}")),
        _ => var("SLURM_JOB_ID"),
    }
}

/// Writes `<out>/.batch/state/<subject>.json`.
pub fn write_state(out: &Path, subject: &str, state: &TaskState) -> anyhow::Result<()> {
    crate::files::write_json(&state_path(out, subject), state)
}

/// The subject's recorded state, if a task ever ran.
pub fn read_state(out: &Path, subject: &str) -> Option<TaskState> {
    serde_json::from_slice(&std::fs::read(state_path(out, subject)).ok()?).ok()
}

/// An exclusive lock on one subject, held while its task lives (released by the kernel if the task dies).
#[derive(Debug)]
pub struct SubjectLock {
    _file: std::fs::File,
}

/// Takes the subject's lock, or fails at once when another task holds it.
pub fn lock_subject(out: &Path, subject: &str) -> anyhow::Result<SubjectLock> {
    let dir = batch_dir(out).join("locks");
    std::fs::create_dir_all(&dir)?;
    let path = dir.join(format!("{subject}.lock"));
    let file = std::fs::OpenOptions::new().create(true).truncate(false).write(true).open(&path)?;
    // SAFETY: flock(2) on a descriptor this function owns.
    let rc = unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) };
    if rc != 0 {
        anyhow::bail!("subject {subject} is already being fitted by another task (lock {} held)", path.display());
    }
    Ok(SubjectLock { _file: file })
}

/// Runs one subject's task: lock, state `running`, [`decide`], `fit(action)`, final state. Returns `fit`'s result.
pub fn run_task(
    plan: &Plan,
    subject: &PlannedSubject,
    fit: impl FnOnce(&TaskAction) -> anyhow::Result<()>,
) -> anyhow::Result<()> {
    let _lock = lock_subject(&plan.out, &subject.name)?;
    write_state(&plan.out, &subject.name, &TaskState::now(Phase::Running, None))?;
    let result = decide(plan, subject).map_err(anyhow::Error::from).and_then(|action| {
        println!("{}: {}", subject.name, action.describe());
        match action {
            TaskAction::AlreadyFinished(_) => Ok(()),
            _ => fit(&action),
        }
    });
    let state = match &result {
        Ok(()) => TaskState::now(Phase::Done, None),
        Err(e) if e.chain().any(|c| c.downcast_ref::<crate::preempt::Preempted>().is_some()) => {
            TaskState::now(Phase::Preempted, None)
        }
        Err(e) => TaskState::now(Phase::Failed, Some(crate::error::one_line(&format!("{e:#}")))),
    };
    write_state(&plan.out, &subject.name, &state)?;
    result
}
