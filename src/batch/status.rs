//! `batch status`: one line per subject from the engine's queue and the run folders.
//!
//! The run folder says how far a fit got (the first stage without `done.json` and its newest checkpoint), the
//! subject's state file what its last task did (failed with which error, preempted), and the queue (`squeue`,
//! `sacct`) whether a task is pending or running now. [`classify`] combines them, the run's `finished.json` first:
//! done, running at stage X and iteration Y, pending, failed with its error line, interrupted (killed, cancelled,
//! timed out: resubmitting resumes it), or not started.

use std::fmt;
use std::path::Path;

use super::plan::{read_plan, Plan};
use super::slurm::{subject_queue, QueueEntry};
use super::task::{read_state, Phase, TaskState};
use crate::avatar::checkpoint::checkpoint_steps;
use crate::avatar::config::FitConfig;
use crate::pipeline::stage::{is_done, planned_stages};
use crate::pipeline::training::checkpoint_dir;
use crate::pipeline::Metrics;

/// How far a run folder got.
#[derive(Debug, Clone, PartialEq)]
pub struct Progress {
    /// The first stage not done (`None`: every stage done, outputs being written).
    pub stage: Option<String>,
    /// Its newest checkpoint's iteration.
    pub iteration: Option<u64>,
    /// Its iterations in all, for a training stage.
    pub of: Option<u64>,
}

impl fmt::Display for Progress {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let Some(stage) = &self.stage else { return f.write_str("writing the outputs") };
        match (self.iteration, self.of) {
            (Some(i), Some(n)) => write!(f, "{stage} iteration {i} of {n}"),
            (Some(i), None) => write!(f, "{stage} iteration {i}"),
            (None, _) => write!(f, "{stage}, from the start"),
        }
    }
}

/// The progress recorded in `run_dir`, if it holds a run's config.
pub fn progress(run_dir: &Path) -> Option<Progress> {
    let config = FitConfig::from_toml(&std::fs::read_to_string(run_dir.join("config.toml")).ok()?).ok()?;
    for stage in planned_stages(&config) {
        if !is_done(run_dir, &stage) {
            let iteration = checkpoint_steps(&checkpoint_dir(run_dir, &stage)).first().copied();
            let of = stage_iterations(&config, &stage);
            return Some(Progress { stage: Some(stage), iteration, of });
        }
    }
    Some(Progress { stage: None, iteration: None, of: None })
}

/// Iterations of a training stage.
fn stage_iterations(config: &FitConfig, stage: &str) -> Option<u64> {
    if stage == crate::pipeline::reconstruct::NAME {
        return Some(config.train.iterations);
    }
    let refine = crate::pipeline::avatarback::refine::NAME;
    (stage == refine || stage.strip_prefix(refine).is_some_and(|r| r.starts_with('-')))
        .then_some(config.avatarback.refine.iterations)
}

/// A subject's status.
#[derive(Debug, Clone, PartialEq)]
pub enum SubjectStatus {
    /// Finished; the front (validation) and back PSNR of its final avatar.
    Done {
        /// Front PSNR (dB).
        front: Option<f64>,
        /// Back PSNR (dB).
        back: Option<f64>,
    },
    /// A task is fitting it.
    Running {
        /// How far it got.
        progress: Option<Progress>,
        /// The engine's job id.
        job: Option<String>,
    },
    /// Queued, waiting to (re)start.
    Pending {
        /// The job id.
        job: String,
        /// Slurm's reason.
        reason: Option<String>,
        /// Where it will resume, if it ran before.
        resume: Option<Progress>,
    },
    /// The last task's fit failed.
    Failed {
        /// Its error line.
        error: String,
    },
    /// Stopped part-way (preempted, killed, cancelled, timed out); resubmitting resumes it.
    Interrupted {
        /// Why, in a word or two.
        why: String,
        /// How far it got.
        progress: Option<Progress>,
    },
    /// No task has run.
    NotStarted,
}

impl fmt::Display for SubjectStatus {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let db = |v: &Option<f64>| v.map_or("n/a".to_string(), |v| format!("{v:.2} dB"));
        match self {
            SubjectStatus::Done { front, back } => write!(f, "done: front {}, back {}", db(front), db(back)),
            SubjectStatus::Running { progress, job } => {
                f.write_str("running")?;
                if let Some(p) = progress {
                    write!(f, ": {p}")?;
                }
                job.as_ref().map_or(Ok(()), |j| write!(f, " (job {j})"))
            }
            SubjectStatus::Pending { job, reason, resume } => {
                write!(f, "pending (job {job}")?;
                if let Some(r) = reason {
                    write!(f, ": {r}")?;
                }
                f.write_str(")")?;
                resume.as_ref().filter(|p| p.iteration.is_some()).map_or(Ok(()), |p| write!(f, ", resumes at {p}"))
            }
            SubjectStatus::Failed { error } => write!(f, "failed: {error}"),
            SubjectStatus::Interrupted { why, progress } => {
                write!(f, "interrupted ({why})")?;
                if let Some(p) = progress {
                    write!(f, " at {p}")?;
                }
                f.write_str("; `batch submit` again resumes it")
            }
            SubjectStatus::NotStarted => f.write_str("not started"),
        }
    }
}

/// What is known about one subject.
#[derive(Debug, Clone, Default)]
pub struct Observed {
    /// The run wrote `finished.json`.
    pub finished: bool,
    /// Its `metrics.json`.
    pub metrics: Option<Metrics>,
    /// Its newest task in the queue: (job id, entry).
    pub queue: Option<(String, QueueEntry)>,
    /// Its state file.
    pub state: Option<TaskState>,
    /// Whether the state's process still lives (`None`: another host).
    pub alive: Option<bool>,
    /// How far its run folder got.
    pub progress: Option<Progress>,
}

/// The status those observations add up to.
pub fn classify(o: Observed) -> SubjectStatus {
    if o.finished {
        let m = o.metrics.as_ref();
        return SubjectStatus::Done {
            front: m.and_then(|m| m.val).map(|s| s.psnr),
            back: m.and_then(|m| m.back).map(|s| s.psnr),
        };
    }
    if let Some((job, entry)) = &o.queue {
        if entry.is_running() {
            return SubjectStatus::Running { progress: o.progress, job: Some(job.clone()) };
        }
        if entry.is_pending() {
            return SubjectStatus::Pending { job: job.clone(), reason: entry.reason.clone(), resume: o.progress };
        }
    }
    let queue_word = o.queue.as_ref().map(|(_, e)| e.state.to_lowercase().replace('_', " "));
    match &o.state {
        Some(s) if s.phase == Phase::Running && (o.alive == Some(true) || (o.alive.is_none() && o.queue.is_none())) => {
            SubjectStatus::Running { progress: o.progress, job: s.job.clone() }
        }
        Some(s) if s.phase == Phase::Failed => {
            SubjectStatus::Failed { error: s.error.clone().unwrap_or_else(|| "no error recorded".into()) }
        }
        Some(s) if s.phase == Phase::Preempted => {
            SubjectStatus::Interrupted { why: "preempted".into(), progress: o.progress }
        }
        Some(_) => {
            SubjectStatus::Interrupted { why: queue_word.unwrap_or_else(|| "killed".into()), progress: o.progress }
        }
        None if queue_word.is_some() || o.progress.is_some() => {
            SubjectStatus::Interrupted { why: queue_word.unwrap_or_else(|| "stopped".into()), progress: o.progress }
        }
        None => SubjectStatus::NotStarted,
    }
}

/// Every subject's status under `out` (queue read when the batch was submitted to Slurm and `squeue` is there).
pub fn batch_status(out: &Path) -> anyhow::Result<(Plan, Vec<(String, SubjectStatus)>)> {
    let plan = read_plan(out)?;
    let queue = subject_queue(&plan.out).unwrap_or_default();
    let statuses = plan
        .subjects
        .iter()
        .map(|s| {
            let run_dir = plan.run_dir(s);
            let state = read_state(&plan.out, &s.name);
            let observed = Observed {
                finished: crate::pipeline::run::is_finished(&run_dir),
                metrics: std::fs::read(run_dir.join("metrics.json")).ok().and_then(|b| serde_json::from_slice(&b).ok()),
                queue: queue.get(&s.name).cloned(),
                alive: state.as_ref().and_then(TaskState::process_alive),
                state,
                progress: progress(&run_dir),
            };
            (s.name.clone(), classify(observed))
        })
        .collect();
    Ok((plan, statuses))
}
