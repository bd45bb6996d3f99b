//! The batch manifest (`subjects.toml`): which subjects to fit, how, on what resources, after which shared steps.
//!
//! ```toml
//! [resources]                 # per subject: --cpus-per-task, --mem, --time, the backend (wgpu asks for a GPU)
//! cpus = 4
//! memory = "16G"
//! time = "1-00:00:00"
//! device = "cpu"
//!
//! [[step]]                    # shared steps, run once, in order, before any subject (Slurm: afterok)
//! name = "prior"
//! command = ["avatarback", "train-prior", "--out", "priors"]   # "avatarback" = this binary
//! creates = "priors/prior/generator.safetensors"               # present: the step is skipped
//!
//! [[subject]]
//! name = "alice"              # the run folder <out>/alice
//! data = "captures/alice"     # a dataset folder, or population_seed = N for a procedural subject
//! config = "configs/demo.toml"
//! overrides = { train = { iterations = 600 } }
//! ```
//!
//! Everything is checked before anything is written or submitted: unknown keys (here and in every subject's
//! config after its overrides), duplicate names, datasets that do not exist, a subject with both or neither of
//! `data` and `population_seed`, and (with [`Manifest::check_out`]) an output folder inside a dataset. Paths are
//! relative to the manifest's folder.

use std::collections::HashSet;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::avatar::config::FitConfig;
use crate::device::Backend;

/// Per-subject resources, shared by every subject of a manifest.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Resources {
    /// CPU cores per subject (`--cpus-per-task`).
    pub cpus: u32,
    /// Memory per subject in Slurm's syntax (`500M`, `16G`; `--mem`).
    pub memory: String,
    /// Time limit per task in Slurm's syntax (`HH:MM:SS`, `D-HH:MM:SS`); absent: the partition's default.
    pub time: Option<String>,
    /// Backend of every fit; `wgpu` also requests `gpus` GPUs (`--gres=gpu:N`).
    pub device: Backend,
    /// GPUs per task when `device = "wgpu"`.
    pub gpus: u32,
}

impl Default for Resources {
    fn default() -> Self {
        Self { cpus: 2, memory: "8G".into(), time: None, device: Backend::Cpu, gpus: 1 }
    }
}

/// Slurm-only settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SlurmOptions {
    /// Partition (`--partition`); absent: the cluster's default.
    pub partition: Option<String>,
    /// Account (`--account`).
    pub account: Option<String>,
    /// Seconds before the time limit at which Slurm sends SIGUSR1 (`--signal=USR1@N`): the fit checkpoints and
    /// requeues. Must exceed one iteration and the stages without checkpoints (`ssg`, `synthesize`).
    pub signal_seconds: u32,
    /// Job name of the array and prefix of the steps' job names.
    pub job_name: String,
    /// Further `#SBATCH` options, verbatim (e.g. `"--qos=long"`).
    pub extra_args: Vec<String>,
}

impl Default for SlurmOptions {
    fn default() -> Self {
        Self { partition: None, account: None, signal_seconds: 120, job_name: "avatarback".into(), extra_args: vec![] }
    }
}

/// The file as written.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ManifestFile {
    #[serde(default)]
    resources: Resources,
    #[serde(default)]
    slurm: SlurmOptions,
    #[serde(default, rename = "step")]
    steps: Vec<StepSpec>,
    #[serde(default, rename = "subject")]
    subjects: Vec<SubjectSpec>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct StepSpec {
    name: String,
    command: Vec<String>,
    creates: Option<PathBuf>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SubjectSpec {
    name: String,
    data: Option<PathBuf>,
    population_seed: Option<u64>,
    config: Option<PathBuf>,
    head_model: Option<PathBuf>,
    #[serde(default)]
    overrides: toml::Table,
}

/// A shared step: a command run once, in the manifest's folder, before the subjects.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    /// Its name (job name, log file).
    pub name: String,
    /// Program and arguments; a first word `avatarback` stands for the running binary.
    pub command: Vec<String>,
    /// A file the step makes; when it exists the step is skipped.
    pub creates: Option<PathBuf>,
}

/// One subject, resolved: its fit config (base config, overrides, name, population seed) and its inputs.
#[derive(Debug, Clone, PartialEq)]
pub struct Subject {
    /// Its name, which is also its run folder under `--out` and its config's `name`.
    pub name: String,
    /// The dataset folder; `None`: the procedural capture of `config.capture` (population seed set).
    pub data: Option<PathBuf>,
    /// A converted FLAME model for a real dataset.
    pub head_model: Option<PathBuf>,
    /// The complete, validated fit config.
    pub config: FitConfig,
}

/// A validated manifest.
#[derive(Debug, Clone)]
pub struct Manifest {
    /// The manifest file, absolute.
    pub path: PathBuf,
    /// Per-subject resources.
    pub resources: Resources,
    /// Slurm settings.
    pub slurm: SlurmOptions,
    /// Shared steps, in order.
    pub steps: Vec<Step>,
    /// The subjects, in order (their index is the array index).
    pub subjects: Vec<Subject>,
}

/// Why a manifest is refused (one line; the caller names the file).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ManifestError {
    /// The file cannot be read.
    #[error("cannot read: {0}")]
    Read(String),
    /// Malformed TOML, a wrong type or an unknown key, with its line and column.
    #[error("{0}")]
    Syntax(String),
    /// No `[[subject]]`.
    #[error("no [[subject]] entries")]
    NoSubjects,
    /// A subject or step name that cannot be a folder or file name.
    #[error("name {0:?} is not a plain name (letters, digits, '.', '-', '_', not starting with '.')")]
    BadName(String),
    /// Two subjects (or two steps) with one name.
    #[error("duplicate {kind} name {name:?}")]
    Duplicate {
        /// `subject` or `step`.
        kind: &'static str,
        /// The repeated name.
        name: String,
    },
    /// A subject with both or neither of `data` and `population_seed`.
    #[error("subject {0:?}: give exactly one of `data` (a dataset folder) and `population_seed`")]
    Source(String),
    /// A dataset folder that is not there.
    #[error("subject {name:?}: dataset {} not found (no transforms_train.json)", .path.display())]
    MissingDataset {
        /// The subject.
        name: String,
        /// The folder as resolved.
        path: PathBuf,
    },
    /// A file a subject names (head model) that is not there.
    #[error("subject {name:?}: {} not found", .path.display())]
    MissingFile {
        /// The subject.
        name: String,
        /// The file as resolved.
        path: PathBuf,
    },
    /// The subject's config, alone or with its overrides, is not a valid fit config.
    #[error("subject {name:?}: {msg}")]
    Config {
        /// The subject.
        name: String,
        /// What is wrong.
        msg: String,
    },
    /// A step without a command.
    #[error("step {0:?}: command is empty")]
    EmptyCommand(String),
    /// A resource value Slurm would not take.
    #[error("{field}: {msg}")]
    Resource {
        /// The key.
        field: &'static str,
        /// What is wrong.
        msg: String,
    },
    /// `--out` lies inside a subject's dataset.
    #[error("--out {} is inside the dataset of subject {name:?} ({})", .out.display(), .data.display())]
    OutInsideDataset {
        /// The output folder.
        out: PathBuf,
        /// The subject.
        name: String,
        /// Its dataset.
        data: PathBuf,
    },
}

impl Manifest {
    /// Reads and validates `path`; subject configs are resolved and checked, datasets must exist.
    pub fn load(path: &Path) -> Result<Self, ManifestError> {
        let text = std::fs::read_to_string(path).map_err(|e| ManifestError::Read(e.to_string()))?;
        let file: ManifestFile =
            toml::from_str(&text).map_err(|e| ManifestError::Syntax(crate::error::toml_error_line(&text, &e)))?;
        let path = std::path::absolute(path).map_err(|e| ManifestError::Read(e.to_string()))?;
        let dir = path.parent().unwrap_or(Path::new("/")).to_path_buf();
        check_resources(&file.resources, &file.slurm)?;
        let steps = resolve_steps(file.steps, &dir)?;
        let subjects = resolve_subjects(file.subjects, &dir)?;
        Ok(Self { path, resources: file.resources, slurm: file.slurm, steps, subjects })
    }

    /// Refuses an output folder inside (or equal to) a subject's dataset.
    pub fn check_out(&self, out: &Path) -> Result<(), ManifestError> {
        let out_real = real_path(out);
        for s in &self.subjects {
            let Some(data) = &s.data else { continue };
            if out_real.starts_with(real_path(data)) {
                return Err(ManifestError::OutInsideDataset {
                    out: out.to_path_buf(),
                    name: s.name.clone(),
                    data: data.clone(),
                });
            }
        }
        Ok(())
    }
}

/// `p` with symbolic links and `..` resolved as far as it exists, the rest appended.
fn real_path(p: &Path) -> PathBuf {
    let abs = std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf());
    let mut existing = abs.as_path();
    let mut rest = Vec::new();
    loop {
        if let Ok(real) = existing.canonicalize() {
            return rest.iter().rev().fold(real, |acc, c| acc.join(c));
        }
        match (existing.parent(), existing.file_name()) {
            (Some(parent), Some(name)) => {
                rest.push(name.to_os_string());
                existing = parent;
            }
            _ => return abs,
        }
    }
}

/// Whether `name` can be a folder name and a shell word without quoting surprises.
fn is_plain_name(name: &str) -> bool {
    !name.is_empty()
        && name.len() <= 100
        && !name.starts_with('.')
        && name.chars().all(|c| c.is_ascii_alphanumeric() || matches!(c, '.' | '-' | '_'))
}

fn check_names<'a>(kind: &'static str, names: impl Iterator<Item = &'a str>) -> Result<(), ManifestError> {
    let mut seen = HashSet::new();
    for name in names {
        if !is_plain_name(name) {
            return Err(ManifestError::BadName(name.to_string()));
        }
        if !seen.insert(name) {
            return Err(ManifestError::Duplicate { kind, name: name.to_string() });
        }
    }
    Ok(())
}

fn check_resources(r: &Resources, slurm: &SlurmOptions) -> Result<(), ManifestError> {
    let bad = |field, msg: &str| Err(ManifestError::Resource { field, msg: msg.to_string() });
    if r.cpus == 0 {
        return bad("resources.cpus", "must be at least 1");
    }
    let (digits, unit) = r.memory.split_at(r.memory.find(|c: char| !c.is_ascii_digit()).unwrap_or(r.memory.len()));
    if digits.is_empty() || !["", "K", "M", "G", "T"].contains(&unit) {
        return bad("resources.memory", "must be a number with an optional unit K, M, G or T (e.g. \"16G\")");
    }
    if let Some(t) = &r.time {
        if t.is_empty() || !t.chars().all(|c| c.is_ascii_digit() || c == ':' || c == '-') {
            return bad("resources.time", "must be Slurm's [D-]HH:MM:SS or minutes");
        }
    }
    if r.device == Backend::Wgpu && r.gpus == 0 {
        return bad("resources.gpus", "must be at least 1 with device = \"wgpu\"");
    }
    if slurm.signal_seconds == 0 {
        return bad("slurm.signal_seconds", "must be positive");
    }
    if !is_plain_name(&slurm.job_name) {
        return bad("slurm.job_name", "must be a plain name");
    }
    Ok(())
}

fn resolve_steps(specs: Vec<StepSpec>, dir: &Path) -> Result<Vec<Step>, ManifestError> {
    check_names("step", specs.iter().map(|s| s.name.as_str()))?;
    specs
        .into_iter()
        .map(|s| {
            if s.command.first().is_none_or(String::is_empty) {
                return Err(ManifestError::EmptyCommand(s.name));
            }
            Ok(Step { name: s.name, command: s.command, creates: s.creates.map(|c| dir.join(c)) })
        })
        .collect()
}

fn resolve_subjects(specs: Vec<SubjectSpec>, dir: &Path) -> Result<Vec<Subject>, ManifestError> {
    if specs.is_empty() {
        return Err(ManifestError::NoSubjects);
    }
    check_names("subject", specs.iter().map(|s| s.name.as_str()))?;
    specs.into_iter().map(|s| resolve_subject(s, dir)).collect()
}

fn resolve_subject(spec: SubjectSpec, dir: &Path) -> Result<Subject, ManifestError> {
    let name = spec.name.clone();
    let data = match (&spec.data, spec.population_seed) {
        (Some(d), None) => {
            let path = dir.join(d);
            if !path.join("transforms_train.json").is_file() {
                return Err(ManifestError::MissingDataset { name, path });
            }
            Some(path)
        }
        (None, Some(_)) => None,
        _ => return Err(ManifestError::Source(name)),
    };
    let head_model = spec.head_model.as_ref().map(|p| dir.join(p));
    if let Some(p) = head_model.as_ref().filter(|p| !p.is_file()) {
        return Err(ManifestError::MissingFile { name, path: p.clone() });
    }
    let config =
        super::subject_config::resolve(&spec.name, spec.config.as_deref(), &spec.overrides, spec.population_seed, dir)
            .map_err(|msg| ManifestError::Config { name: name.clone(), msg })?;
    Ok(Subject { name, data, head_model, config })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_must_be_plain() {
        for bad in ["", ".hidden", "a/b", "a b", "x;rm"] {
            assert!(!is_plain_name(bad), "{bad:?}");
        }
        for good in ["alice", "s-01", "subj_2.v1"] {
            assert!(is_plain_name(good), "{good:?}");
        }
    }
}
