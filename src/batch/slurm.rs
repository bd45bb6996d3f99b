//! The Slurm engine: one job per shared step and one job array for the subjects, submitted with `sbatch`.
//!
//! Each array task runs `avatarback batch task` for its subject under `srun` (so Slurm's signals reach it): a
//! fresh fit, or `fit --resume` when the subject's run folder exists. The array asks for the manifest's resources
//! (`--gres=gpu:N` when the backend is wgpu), `--signal=USR1@<seconds>` and `--requeue`: on the signal the fit
//! writes a checkpoint and exits with 75, and the script requeues its own task, whose next run resumes exactly.
//! Steps are jobs of their own; the array depends on them with `--dependency=afterok`. Every submission is
//! appended to `<out>/.batch/jobs.json`, which `batch status` reads back through `squeue` (or `sacct`).

use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;

use serde::{Deserialize, Serialize};

use super::plan::{batch_dir, log_path, Plan, PlannedStep};
use crate::device::Backend;

/// Why talking to Slurm failed.
#[derive(Debug, thiserror::Error)]
pub enum SlurmError {
    /// `sbatch` (or another client) could not be started.
    #[error("cannot run {program}: {source}")]
    Spawn {
        /// The program.
        program: String,
        /// Why.
        source: std::io::Error,
    },
    /// `sbatch` refused the job.
    #[error("sbatch refused {}: {msg}", .script.display())]
    Refused {
        /// The script.
        script: PathBuf,
        /// Its error output, one line.
        msg: String,
    },
}

/// One `batch submit` on Slurm.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Submission {
    /// The array's job id (`None` when every subject was finished or queued already).
    pub array_job: Option<String>,
    /// The subjects of the array: (array index, subject).
    pub tasks: Vec<(usize, String)>,
    /// The steps submitted: (step, job id).
    pub steps: Vec<(String, String)>,
}

impl Submission {
    /// The job id of each task, `<array>_<index>`, with its subject.
    pub fn task_ids(&self) -> Vec<(String, String)> {
        let Some(array) = &self.array_job else { return vec![] };
        self.tasks.iter().map(|(i, name)| (format!("{array}_{i}"), name.clone())).collect()
    }
}

/// `<out>/.batch/jobs.json`.
pub fn jobs_path(out: &Path) -> PathBuf {
    batch_dir(out).join("jobs.json")
}

/// Every submission recorded under `out`, oldest first.
pub fn read_submissions(out: &Path) -> Vec<Submission> {
    std::fs::read(jobs_path(out)).ok().and_then(|b| serde_json::from_slice(&b).ok()).unwrap_or_default()
}

/// Appends `sub` to `<out>/.batch/jobs.json`.
pub fn record_submission(out: &Path, sub: &Submission) -> anyhow::Result<()> {
    let mut all = read_submissions(out);
    all.push(sub.clone());
    crate::files::write_json(&jobs_path(out), &all)
}

/// `s` as one shell word.
pub fn shell_quote(s: &str) -> String {
    if !s.is_empty() && s.chars().all(|c| c.is_ascii_alphanumeric() || "/._-+=:,@%".contains(c)) {
        return s.to_string();
    }
    format!("'{}'", s.replace('\'', r"'\''"))
}

fn quote_path(p: &Path) -> String {
    shell_quote(&p.to_string_lossy())
}

/// The `#SBATCH` lines every job of the plan shares (resources, partition, account, extra options).
fn resource_lines(plan: &Plan, job_name: &str) -> String {
    let r = &plan.resources;
    let mut s =
        format!("#SBATCH --job-name={job_name}\n#SBATCH --cpus-per-task={}\n#SBATCH --mem={}\n", r.cpus, r.memory);
    if let Some(t) = &r.time {
        let _ = writeln!(s, "#SBATCH --time={t}");
    }
    if r.device == Backend::Wgpu {
        let _ = writeln!(s, "#SBATCH --gres=gpu:{}", r.gpus);
    }
    if let Some(p) = &plan.slurm.partition {
        let _ = writeln!(s, "#SBATCH --partition={p}");
    }
    if let Some(a) = &plan.slurm.account {
        let _ = writeln!(s, "#SBATCH --account={a}");
    }
    let _ = writeln!(s, "#SBATCH --chdir={}", quote_path(&plan.workdir));
    for extra in &plan.slurm.extra_args {
        let _ = writeln!(s, "#SBATCH {extra}");
    }
    s
}

/// `--array=` value: the indices, comma-separated (runs collapsed to `a-b`), `%N` to run at most N at once.
pub fn array_spec(indices: &[usize], throttle: Option<usize>) -> String {
    let mut parts: Vec<String> = Vec::new();
    let mut i = 0;
    while i < indices.len() {
        let start = indices[i];
        while i + 1 < indices.len() && indices[i + 1] == indices[i] + 1 {
            i += 1;
        }
        parts.push(if indices[i] == start { start.to_string() } else { format!("{start}-{}", indices[i]) });
        i += 1;
    }
    let mut spec = parts.join(",");
    if let Some(n) = throttle {
        let _ = write!(spec, "%{n}");
    }
    spec
}

/// The job-array script for the subjects at `indices` of the plan.
pub fn array_script(plan: &Plan, indices: &[usize], throttle: Option<usize>) -> String {
    let out = &plan.out;
    let names: Vec<String> = plan.subjects.iter().map(|s| shell_quote(&s.name)).collect();
    let mut s = String::from("#!/bin/bash\n");
    let _ = writeln!(s, "# avatarback batch: one array task per subject of {}.", plan.manifest.display());
    s += &resource_lines(plan, &plan.slurm.job_name);
    let _ = writeln!(s, "#SBATCH --array={}", array_spec(indices, throttle));
    let _ = writeln!(s, "#SBATCH --signal=USR1@{}", plan.slurm.signal_seconds);
    s += "#SBATCH --requeue\n#SBATCH --open-mode=append\n";
    let _ = writeln!(s, "#SBATCH --output={}", quote_path(&batch_dir(out).join("logs").join("slurm-%A_%a.out")));
    let _ = write!(
        s,
        r#"
OUT={out}
BIN={bin}
NAMES=({names})
name="${{NAMES[$SLURM_ARRAY_TASK_ID]}}"
exec >>"$OUT/.batch/logs/$name.log" 2>&1
echo "== $(date -Is) task ${{SLURM_ARRAY_JOB_ID}}_${{SLURM_ARRAY_TASK_ID}} (restart ${{SLURM_RESTART_COUNT:-0}}) on $(hostname)"
# The subject's fit, or `fit --resume` when its run folder exists (see `avatarback batch task --help`).
srun --ntasks=1 --cpus-per-task="$SLURM_CPUS_PER_TASK" "$BIN" batch task --out "$OUT" --subject "$name"
rc=$?
if [ "$rc" -eq {preempted} ]; then
    # SIGUSR1 before the time limit: the checkpoint is written; run again from it.
    echo "preempted: checkpoint written; requeueing"
    scontrol requeue "${{SLURM_ARRAY_JOB_ID}}_${{SLURM_ARRAY_TASK_ID}}"
fi
exit "$rc"
"#,
        out = quote_path(out),
        bin = quote_path(&plan.binary),
        names = names.join(" "),
        preempted = crate::preempt::EXIT_CODE,
    );
    s
}

/// The script of one shared step: skipped when its `creates` file exists, otherwise its command under `srun`.
pub fn step_script(plan: &Plan, step: &PlannedStep) -> String {
    let mut s = String::from("#!/bin/bash\n");
    let _ = writeln!(s, "# avatarback batch: shared step {:?} of {}.", step.name, plan.manifest.display());
    s += &resource_lines(plan, &format!("{}-{}", plan.slurm.job_name, step.name));
    s += "#SBATCH --open-mode=append\n";
    let _ = writeln!(s, "#SBATCH --output={}", quote_path(&log_path(&plan.out, &format!("step-{}", step.name))));
    s += "set -eu\n";
    let _ = writeln!(s, "cd {}", quote_path(&step.workdir));
    if let Some(c) = &step.creates {
        let c = quote_path(c);
        let _ = writeln!(s, "if [ -e {c} ]; then echo \"step {}: {c} exists; skipped\"; exit 0; fi", step.name);
    }
    let command: Vec<String> = step.command.iter().map(|w| shell_quote(w)).collect();
    let _ = writeln!(s, "srun --ntasks=1 --cpus-per-task=\"$SLURM_CPUS_PER_TASK\" {}", command.join(" "));
    s
}

/// `sbatch --parsable [--dependency=afterok:…] <script>`; returns the job id.
pub fn sbatch(script: &Path, after: &[String]) -> Result<String, SlurmError> {
    let mut cmd = Command::new("sbatch");
    cmd.arg("--parsable");
    if !after.is_empty() {
        cmd.arg(format!("--dependency=afterok:{}", after.join(":")));
    }
    let output = cmd.arg(script).output().map_err(|source| SlurmError::Spawn { program: "sbatch".into(), source })?;
    let stdout = String::from_utf8_lossy(&output.stdout);
    let id = stdout.trim().split(';').next().unwrap_or("").to_string();
    if !output.status.success() || id.is_empty() {
        let msg = crate::error::one_line(&String::from_utf8_lossy(&output.stderr));
        return Err(SlurmError::Refused { script: script.to_path_buf(), msg });
    }
    Ok(id)
}

/// The `sbatch` command line for a script, as `--dry-run` prints it.
pub fn sbatch_line(script: &str, after: &[String]) -> String {
    let dep = if after.is_empty() { String::new() } else { format!(" --dependency=afterok:{}", after.join(":")) };
    format!("sbatch --parsable{dep} {script}")
}

/// A job's state as the queue reports it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct QueueEntry {
    /// `PENDING`, `RUNNING`, `COMPLETED`, `CANCELLED`, …
    pub state: String,
    /// Why it is pending (`Resources`, `BeginTime`, `Dependency`, …), when Slurm says.
    pub reason: Option<String>,
}

impl QueueEntry {
    /// Waiting to start (or to start again).
    pub fn is_pending(&self) -> bool {
        matches!(self.state.as_str(), "PENDING" | "REQUEUED" | "REQUEUE_HOLD" | "REQUEUE_FED" | "RESV_DEL_HOLD")
    }

    /// Running (or starting, finishing, suspended).
    pub fn is_running(&self) -> bool {
        matches!(
            self.state.as_str(),
            "RUNNING" | "CONFIGURING" | "COMPLETING" | "SUSPENDED" | "STAGE_OUT" | "SIGNALING"
        )
    }
}

/// Parses `squeue -h -r -o %i|%T|%r` (or `sacct -n -P -X -o JobID,State`) output: job id → entry.
pub fn parse_queue(text: &str) -> HashMap<String, QueueEntry> {
    text.lines()
        .filter_map(|line| {
            let mut f = line.trim().split('|');
            let id = f.next()?.trim();
            // sacct writes `CANCELLED by 0`.
            let state = f.next()?.split_whitespace().next()?.to_string();
            let reason = f.next().map(str::trim).filter(|r| !r.is_empty() && *r != "None").map(String::from);
            (!id.is_empty()).then(|| (id.to_string(), QueueEntry { state, reason }))
        })
        .collect()
}

/// The queue's view of `ids` (`squeue`, then `sacct` for ids it no longer knows); `None` without either.
pub fn queue_states(ids: &[String]) -> Option<HashMap<String, QueueEntry>> {
    if ids.is_empty() {
        return Some(HashMap::new());
    }
    let list = ids.join(",");
    let run = |program: &str, args: &[&str]| -> Option<String> {
        let out = Command::new(program).args(args).output().ok()?;
        out.status.success().then(|| String::from_utf8_lossy(&out.stdout).into_owned())
    };
    let squeue = run("squeue", &["-h", "-r", "--states=all", "-o", "%i|%T|%r", "-j", &list]);
    let mut states = squeue.as_deref().map(parse_queue).unwrap_or_default();
    if ids.iter().any(|id| !states.contains_key(id)) {
        if let Some(text) = run("sacct", &["-n", "-P", "-X", "-o", "JobID,State", "-j", &list]) {
            for (id, entry) in parse_queue(&text) {
                states.entry(id).or_insert(entry);
            }
        }
    }
    (squeue.is_some() || !states.is_empty()).then_some(states)
}

/// For each subject, the queue entry of its newest submitted task (subjects never submitted are absent).
pub fn subject_queue(out: &Path) -> Option<HashMap<String, (String, QueueEntry)>> {
    let mut newest: HashMap<String, String> = HashMap::new();
    for sub in read_submissions(out) {
        for (id, name) in sub.task_ids() {
            newest.insert(name, id);
        }
    }
    let ids: Vec<String> = newest.values().cloned().collect();
    let states = queue_states(&ids)?;
    Some(newest.into_iter().filter_map(|(name, id)| Some((name, (id.clone(), states.get(&id)?.clone())))).collect())
}

/// Whether a program is on `PATH`.
pub fn on_path(program: &str) -> bool {
    std::env::var_os("PATH")
        .is_some_and(|paths| std::env::split_paths(&paths).any(|dir| is_executable(&dir.join(program))))
}

fn is_executable(p: &Path) -> bool {
    use std::os::unix::fs::PermissionsExt;
    p.metadata().is_ok_and(|m| m.is_file() && m.permissions().mode() & 0o111 != 0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn array_indices_collapse_into_ranges() {
        assert_eq!(array_spec(&[0, 1, 2], None), "0-2");
        assert_eq!(array_spec(&[0, 2, 3, 4, 7], Some(2)), "0,2-4,7%2");
        assert_eq!(array_spec(&[5], None), "5");
    }

    #[test]
    fn queue_lines_of_squeue_and_sacct_parse() {
        let q = parse_queue("12_0|RUNNING|None\n12_1|PENDING|BeginTime\n13|CANCELLED by 0\n\n");
        assert_eq!(q["12_0"], QueueEntry { state: "RUNNING".into(), reason: None });
        assert_eq!(q["12_1"].reason.as_deref(), Some("BeginTime"));
        assert!(q["12_1"].is_pending() && q["12_0"].is_running());
        assert_eq!(q["13"].state, "CANCELLED");
    }

    #[test]
    fn shell_words_are_quoted_only_when_needed() {
        assert_eq!(shell_quote("/runs/a-1"), "/runs/a-1");
        assert_eq!(shell_quote("it's here"), r"'it'\''s here'");
        assert_eq!(shell_quote(""), "''");
    }
}
