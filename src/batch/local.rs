//! The local engine: the same plan on one machine, a plain process pool.
//!
//! Shared steps run first, one after the other (a failed step stops the batch, as `afterok` would on Slurm);
//! then `jobs` workers take the subjects in manifest order, each running `avatarback batch task` for one subject
//! at a time as a child process whose output goes to the subject's log. A child that dies (killed, out of memory)
//! leaves its run folder resumable, and the next `batch submit` continues it.

use std::fs::File;
use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

use anyhow::Context;

use super::plan::{log_path, Plan, PlannedStep};

/// How one subject's task ended.
#[derive(Debug, Clone, PartialEq)]
pub struct LocalResult {
    /// The subject.
    pub name: String,
    /// The task's exit code (`None`: killed by a signal or never started).
    pub code: Option<i32>,
    /// Wall-clock seconds.
    pub seconds: f64,
}

/// Runs every step whose `creates` file is missing, in order; the first failure is the error.
pub fn run_steps(plan: &Plan) -> anyhow::Result<()> {
    for step in &plan.steps {
        if step.satisfied() {
            println!(
                "step {}: skipped ({} exists)",
                step.name,
                step.creates.as_deref().unwrap_or(Path::new("")).display()
            );
            continue;
        }
        let log = log_path(&plan.out, &format!("step-{}", step.name));
        let status = step_command(step)
            .stdout(open_log(&log)?)
            .stderr(open_log(&log)?)
            .status()
            .with_context(|| format!("step {}: cannot run {}", step.name, step.command[0]))?;
        if !status.success() {
            anyhow::bail!("step {} failed ({status}); see {}", step.name, log.display());
        }
        println!("step {}: done", step.name);
    }
    Ok(())
}

fn step_command(step: &PlannedStep) -> Command {
    let mut cmd = Command::new(&step.command[0]);
    cmd.args(&step.command[1..]).current_dir(&step.workdir).stdin(Stdio::null());
    cmd
}

/// Runs the tasks of the subjects at `indices` with `jobs` workers; `on_done` sees each result as it comes.
pub fn run_subjects(
    plan: &Plan,
    indices: &[usize],
    jobs: usize,
    on_done: impl Fn(&LocalResult) + Sync,
) -> Vec<LocalResult> {
    let next = AtomicUsize::new(0);
    let results = Mutex::new(Vec::new());
    std::thread::scope(|scope| {
        for _ in 0..jobs.clamp(1, indices.len().max(1)) {
            scope.spawn(|| {
                while let Some(&i) = indices.get(next.fetch_add(1, Ordering::SeqCst)) {
                    let result = run_one(plan, &plan.subjects[i].name);
                    on_done(&result);
                    results.lock().expect("no worker panics holding the lock").push((i, result));
                }
            });
        }
    });
    let mut results = results.into_inner().expect("workers finished");
    results.sort_by_key(|(i, _)| *i);
    results.into_iter().map(|(_, r)| r).collect()
}

/// One `avatarback batch task` child for `name`, its output appended to the subject's log.
fn run_one(plan: &Plan, name: &str) -> LocalResult {
    let start = Instant::now();
    let log = log_path(&plan.out, name);
    let spawn = || -> anyhow::Result<std::process::ExitStatus> {
        let status = Command::new(&plan.binary)
            .args(["batch", "task", "--out"])
            .arg(&plan.out)
            .args(["--subject", name])
            .current_dir(&plan.workdir)
            .stdin(Stdio::null())
            .stdout(open_log(&log)?)
            .stderr(open_log(&log)?)
            .status()?;
        Ok(status)
    };
    let code = spawn().ok().and_then(|s| s.code());
    LocalResult { name: name.to_string(), code, seconds: start.elapsed().as_secs_f64() }
}

fn open_log(path: &Path) -> anyhow::Result<File> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    File::options().create(true).append(true).open(path).with_context(|| format!("cannot open {}", path.display()))
}
