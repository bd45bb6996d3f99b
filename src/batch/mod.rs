//! `avatarback batch`: many subjects on an existing cluster engine (Slurm) or one machine, without a scheduler
//! of our own.
//!
//! One subject's fit is one task. [`manifest`] reads and checks `subjects.toml` (subjects, shared steps,
//! resources), [`subject_config`] each subject's config with its overrides; [`plan`] writes what every worker needs under `<out>/.batch`; [`task`] is
//! what a worker runs for one subject (a fresh fit, `fit --resume`, or nothing when finished), the same on every
//! engine; [`submit`] picks the subjects that still need a task and drives [`slurm`] (job scripts, `sbatch`,
//! the queue) or [`local`] (a process pool); [`status`] and [`report`] read the queue and the run folders back.
//! Preemption is [`crate::preempt`]: Slurm's SIGUSR1 becomes a checkpoint, exit code 75 and a requeue.

pub mod local;
pub mod manifest;
pub mod plan;
pub mod report;
pub mod slurm;
pub mod status;
pub mod subject_config;
pub mod submit;
pub mod task;

pub use manifest::{Manifest, ManifestError};
pub use plan::{read_plan, write_plan, Plan};
pub use submit::Engine;
