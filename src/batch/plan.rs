//! The plan: a validated manifest written out where every worker can read it, and the batch folder's layout.
//!
//! `batch submit` resolves the manifest once and writes `<out>/.batch/`: `plan.json` (absolute paths to the
//! binary, the working directory, the steps and each subject's inputs), `configs/<subject>.toml` (each subject's
//! complete fit config), `logs/` (one log per subject and per step), `state/<subject>.json` (what its last task
//! did) and, for Slurm, the job scripts and `jobs.json`. A worker (`batch task`, on any engine) needs nothing but
//! `--out` and its subject, so a requeued or resubmitted task does exactly what the first one would have.

use std::path::{Path, PathBuf};

use anyhow::Context;
use serde::{Deserialize, Serialize};

use super::manifest::{Manifest, Resources, SlurmOptions};
use crate::error::input_error;

/// `<out>/.batch`: the batch's own files (a subject name never starts with a dot, so it never collides).
pub fn batch_dir(out: &Path) -> PathBuf {
    out.join(".batch")
}

/// `<out>/.batch/plan.json`.
pub fn plan_path(out: &Path) -> PathBuf {
    batch_dir(out).join("plan.json")
}

/// `<out>/.batch/configs/<subject>.toml`.
pub fn config_path(out: &Path, subject: &str) -> PathBuf {
    batch_dir(out).join("configs").join(format!("{subject}.toml"))
}

/// `<out>/.batch/logs/<name>.log` (a subject's, or `step-<name>.log` for a step).
pub fn log_path(out: &Path, name: &str) -> PathBuf {
    batch_dir(out).join("logs").join(format!("{name}.log"))
}

/// `<out>/.batch/state/<subject>.json`.
pub fn state_path(out: &Path, subject: &str) -> PathBuf {
    batch_dir(out).join("state").join(format!("{subject}.json"))
}

/// A shared step as the workers run it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlannedStep {
    /// The step's name.
    pub name: String,
    /// Program and arguments (`avatarback` replaced by the binary's absolute path).
    pub command: Vec<String>,
    /// Where it runs (the manifest's folder).
    pub workdir: PathBuf,
    /// The file whose presence means the step is done.
    pub creates: Option<PathBuf>,
}

impl PlannedStep {
    /// Whether the step's `creates` file exists (then it is skipped).
    pub fn satisfied(&self) -> bool {
        self.creates.as_ref().is_some_and(|p| p.exists())
    }
}

/// A subject as the workers fit it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlannedSubject {
    /// The subject (its run folder `<out>/<name>`).
    pub name: String,
    /// Its complete fit config, `<out>/.batch/configs/<name>.toml`.
    pub config: PathBuf,
    /// Its dataset folder (`None`: the procedural capture its config describes).
    pub data: Option<PathBuf>,
    /// A converted FLAME model.
    pub head_model: Option<PathBuf>,
}

/// Everything a worker needs, with absolute paths.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    /// The manifest it came from.
    pub manifest: PathBuf,
    /// The output folder: run folders `<out>/<subject>` and `<out>/.batch`.
    pub out: PathBuf,
    /// The working directory of `batch submit`; tasks run there, so paths inside fit configs (the prior, the
    /// refiner) mean what they meant to `fit`.
    pub workdir: PathBuf,
    /// The `avatarback` binary the tasks run.
    pub binary: PathBuf,
    /// Per-subject resources.
    pub resources: Resources,
    /// Slurm settings.
    pub slurm: SlurmOptions,
    /// Shared steps, in order.
    pub steps: Vec<PlannedStep>,
    /// Subjects, in manifest order (array index = position).
    pub subjects: Vec<PlannedSubject>,
}

impl Plan {
    /// The plan of `manifest` for the output folder `out`, run by `binary` from `workdir`.
    pub fn new(manifest: &Manifest, out: &Path, binary: &Path, workdir: &Path) -> anyhow::Result<Self> {
        let out = std::path::absolute(out).with_context(|| format!("cannot resolve {}", out.display()))?;
        let manifest_dir = manifest.path.parent().unwrap_or(Path::new("/")).to_path_buf();
        let steps = manifest
            .steps
            .iter()
            .map(|s| {
                let mut command = s.command.clone();
                if command[0] == "avatarback" {
                    command[0] = binary.to_string_lossy().into_owned();
                }
                PlannedStep { name: s.name.clone(), command, workdir: manifest_dir.clone(), creates: s.creates.clone() }
            })
            .collect();
        let subjects = manifest
            .subjects
            .iter()
            .map(|s| PlannedSubject {
                name: s.name.clone(),
                config: config_path(&out, &s.name),
                data: s.data.clone(),
                head_model: s.head_model.clone(),
            })
            .collect();
        Ok(Self {
            manifest: manifest.path.clone(),
            out,
            workdir: workdir.to_path_buf(),
            binary: binary.to_path_buf(),
            resources: manifest.resources.clone(),
            slurm: manifest.slurm.clone(),
            steps,
            subjects,
        })
    }

    /// The subject called `name`, with its index.
    pub fn subject(&self, name: &str) -> Option<(usize, &PlannedSubject)> {
        self.subjects.iter().enumerate().find(|(_, s)| s.name == name)
    }

    /// `<out>/<subject>`.
    pub fn run_dir(&self, subject: &PlannedSubject) -> PathBuf {
        self.out.join(&subject.name)
    }
}

/// Writes the plan, every subject's config and the log and state folders under `<out>/.batch`.
pub fn write_plan(plan: &Plan, manifest: &Manifest) -> anyhow::Result<()> {
    let root = batch_dir(&plan.out);
    for sub in ["configs", "logs", "state"] {
        std::fs::create_dir_all(root.join(sub))
            .with_context(|| format!("cannot create {}", root.join(sub).display()))?;
    }
    for s in &manifest.subjects {
        crate::files::write_atomically(&config_path(&plan.out, &s.name), s.config.to_toml().as_bytes())?;
    }
    crate::files::write_json(&plan_path(&plan.out), plan)
}

/// The plan `batch submit` wrote under `out`.
pub fn read_plan(out: &Path) -> anyhow::Result<Plan> {
    let path = plan_path(out);
    let text = std::fs::read_to_string(&path)
        .map_err(|e| input_error(&path, format!("no batch here (run `avatarback batch submit` first): {e}")))?;
    serde_json::from_str(&text).map_err(|e| input_error(&path, e.to_string()))
}
