//! `batch submit` after validation: which subjects still need a task, what changed since their runs began, and the
//! Slurm submission itself (steps first, then one array over the subjects that need it) or its dry run.

use std::collections::HashMap;
use std::path::Path;

use anyhow::Context;

use super::manifest::Manifest;
use super::plan::{batch_dir, Plan};
use super::slurm::{array_script, record_submission, sbatch, sbatch_line, step_script, QueueEntry, Submission};
use crate::avatar::config::FitConfig;

/// The engines `batch submit` drives.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Engine {
    /// One Slurm job array (`sbatch`), steps as jobs it depends on.
    Slurm,
    /// A process pool on this machine (`-j N` workers).
    Local,
    /// Write the plan only, for an engine avatarback does not drive (Kubernetes: docs/kubernetes.md); each worker
    /// runs `avatarback batch task --out OUT --index I`.
    External,
}

/// The subjects that need a task: not finished and not pending or running in the queue already. Returns their
/// indices and one note per subject left out.
pub fn subjects_to_run(
    plan: &Plan,
    queue: Option<&HashMap<String, (String, QueueEntry)>>,
) -> (Vec<usize>, Vec<String>) {
    let mut run = Vec::new();
    let mut notes = Vec::new();
    for (i, s) in plan.subjects.iter().enumerate() {
        if crate::pipeline::run::is_finished(&plan.run_dir(s)) {
            notes.push(format!("{}: finished already", s.name));
            continue;
        }
        match queue.and_then(|q| q.get(&s.name)) {
            Some((id, e)) if e.is_pending() || e.is_running() => {
                notes.push(format!("{}: already queued as job {id} ({})", s.name, e.state.to_lowercase()));
            }
            _ => run.push(i),
        }
    }
    (run, notes)
}

/// Subjects whose existing run folder holds another config than the manifest now gives: the run resumes with its
/// own (delete the folder to start it over).
pub fn config_drift(plan: &Plan, manifest: &Manifest) -> Vec<String> {
    manifest
        .subjects
        .iter()
        .filter_map(|s| {
            let path = plan.out.join(&s.name).join("config.toml");
            let stored = FitConfig::from_toml(&std::fs::read_to_string(&path).ok()?).ok()?;
            (stored != s.config).then(|| {
                format!(
                    "{}: {} differs from the manifest's config; the run continues with its own (delete the folder to start over)",
                    s.name,
                    path.display()
                )
            })
        })
        .collect()
}

/// What `--dry-run` prints for Slurm: every script and the `sbatch` line that would submit it.
pub fn slurm_dry_run(plan: &Plan, indices: &[usize], throttle: Option<usize>) -> String {
    let mut text = String::from("# dry run: nothing written, nothing submitted\n");
    let mut deps = Vec::new();
    for step in plan.steps.iter().filter(|s| !s.satisfied()) {
        let script = format!("{}/scripts/step-{}.sh", batch_dir(&plan.out).display(), step.name);
        text += &format!("\n# {}\n", sbatch_line(&script, &deps));
        text += &step_script(plan, step);
        deps.push(format!("$STEP_{}", step.name.replace(['-', '.'], "_").to_uppercase()));
    }
    if indices.is_empty() {
        text += "\n# every subject is finished or queued: no array to submit\n";
        return text;
    }
    let script = format!("{}/scripts/array.sh", batch_dir(&plan.out).display());
    text += &format!("\n# {}\n", sbatch_line(&script, &deps));
    text += &array_script(plan, indices, throttle);
    text
}

/// Submits the unsatisfied steps (each after the previous one) and the array over `indices` (after the steps),
/// writing the scripts under `<out>/.batch/scripts` and recording the submission.
pub fn submit_slurm(plan: &Plan, indices: &[usize], throttle: Option<usize>) -> anyhow::Result<Submission> {
    let mut sub = Submission { array_job: None, tasks: vec![], steps: vec![] };
    if indices.is_empty() {
        return Ok(sub);
    }
    let scripts = batch_dir(&plan.out).join("scripts");
    std::fs::create_dir_all(&scripts).with_context(|| format!("cannot create {}", scripts.display()))?;
    let mut after: Vec<String> = Vec::new();
    for step in plan.steps.iter().filter(|s| !s.satisfied()) {
        let path = scripts.join(format!("step-{}.sh", step.name));
        write_script(&path, &step_script(plan, step))?;
        let id = sbatch(&path, &after)?;
        println!("step {}: job {id}", step.name);
        sub.steps.push((step.name.clone(), id.clone()));
        after.push(id);
    }
    let path = scripts.join("array.sh");
    write_script(&path, &array_script(plan, indices, throttle))?;
    let id = sbatch(&path, &after)?;
    sub.tasks = indices.iter().map(|&i| (i, plan.subjects[i].name.clone())).collect();
    sub.array_job = Some(id);
    record_submission(&plan.out, &sub)?;
    Ok(sub)
}

fn write_script(path: &Path, text: &str) -> anyhow::Result<()> {
    use std::os::unix::fs::PermissionsExt;
    crate::files::write_atomically(path, text.as_bytes())?;
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o755))
        .with_context(|| format!("cannot make {} executable", path.display()))
}
