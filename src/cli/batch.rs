//! `avatarback batch`: many subjects through an existing engine. `submit` validates a manifest (one line and exit
//! code 2 on bad input, nothing written or submitted) and hands the subjects to Slurm (one job array, steps as
//! jobs it depends on) or to a local process pool; `status` and `report` read the queue and the run folders back;
//! `task` is what each worker runs for one subject.

use std::path::PathBuf;

use anyhow::Context;

use crate::batch::local::{run_steps, run_subjects, LocalResult};
use crate::batch::plan::{plan_path, read_plan};
use crate::batch::slurm::{on_path, subject_queue};
use crate::batch::status::batch_status;
use crate::batch::submit::{config_drift, slurm_dry_run, subjects_to_run, submit_slurm};
use crate::batch::task::{read_state, run_task, TaskAction};
use crate::batch::{write_plan, Engine, Manifest, Plan};
use crate::error::input_error;

/// The `batch` subcommands.
#[derive(Debug, clap::Subcommand)]
pub enum BatchCommand {
    /// Check a manifest and run its subjects: one Slurm job array, or a local pool of -j N workers.
    Submit(SubmitArgs),
    /// One line per subject: pending, running at stage X iteration Y, done, failed with its error, interrupted.
    Status(OutArgs),
    /// Every finished subject's scores (baseline and AvatarBack, front and back) with mean and spread, written as
    /// OUT/report.{md,csv,json}; the Markdown is printed.
    Report(OutArgs),
    /// Fit one subject of a submitted batch, as every engine's worker does: a fresh fit, `fit --resume` when its run
    /// folder exists, nothing when it finished. Exit code 75: stopped on SIGUSR1 with a checkpoint.
    Task(TaskArgs),
}

/// Arguments of `batch submit`.
#[derive(Debug, clap::Args)]
pub struct SubmitArgs {
    /// The manifest (subjects.toml).
    #[arg(long)]
    pub manifest: PathBuf,
    /// Where the subjects run.
    #[arg(long, value_enum)]
    pub engine: Engine,
    /// Local: workers (default 1). Slurm: at most this many array tasks at once (`--array=…%N`).
    #[arg(short = 'j', long)]
    pub jobs: Option<usize>,
    /// Print the job scripts (Slurm) or the commands (local) instead of running them; nothing is written.
    #[arg(long)]
    pub dry_run: bool,
    /// Folder of the run folders (OUT/SUBJECT) and the batch's own files (OUT/.batch).
    #[arg(long, default_value = "runs")]
    pub out: PathBuf,
}

/// Arguments of `batch status` and `batch report`.
#[derive(Debug, clap::Args)]
pub struct OutArgs {
    /// The batch's output folder (as given to `batch submit`).
    #[arg(long, default_value = "runs")]
    pub out: PathBuf,
}

/// Arguments of `batch task`.
#[derive(Debug, clap::Args)]
pub struct TaskArgs {
    /// The batch's output folder.
    #[arg(long, default_value = "runs")]
    pub out: PathBuf,
    /// The subject by its position in the manifest (from 0; Kubernetes' JOB_COMPLETION_INDEX).
    #[arg(long, conflicts_with = "subject", required_unless_present = "subject")]
    pub index: Option<usize>,
    /// The subject by name.
    #[arg(long)]
    pub subject: Option<String>,
}

/// Runs a `batch` subcommand.
pub fn run(cmd: BatchCommand) -> anyhow::Result<()> {
    match cmd {
        BatchCommand::Submit(args) => submit(args),
        BatchCommand::Status(args) => status(args),
        BatchCommand::Report(args) => report(args),
        BatchCommand::Task(args) => task(args),
    }
}

fn submit(args: SubmitArgs) -> anyhow::Result<()> {
    let manifest = Manifest::load(&args.manifest).map_err(|e| input_error(&args.manifest, e.to_string()))?;
    manifest.check_out(&args.out).map_err(|e| input_error(&args.manifest, e.to_string()))?;
    if args.out.exists() && !args.out.is_dir() {
        return Err(input_error(&args.out, "--out exists and is not a folder"));
    }
    if args.jobs == Some(0) {
        return Err(input_error("-j", "must be at least 1"));
    }
    if args.engine == Engine::Slurm && !args.dry_run && !on_path("sbatch") {
        return Err(input_error("--engine slurm", "sbatch not found on PATH (--engine local runs on this machine)"));
    }
    let binary = std::env::current_exe().context("cannot locate the avatarback binary")?;
    let workdir = std::env::current_dir().context("cannot read the working directory")?;
    let plan = Plan::new(&manifest, &args.out, &binary, &workdir)?;
    let queue = if args.engine == Engine::Slurm { subject_queue(&plan.out) } else { None };
    let (indices, notes) = subjects_to_run(&plan, queue.as_ref());
    if args.dry_run {
        notes.iter().for_each(|n| eprintln!("{n}"));
        print!("{}", dry_run(&plan, args.engine, &indices, args.jobs)?);
        return Ok(());
    }
    config_drift(&plan, &manifest).iter().for_each(|w| eprintln!("warning: {w}"));
    notes.iter().for_each(|n| println!("{n}"));
    write_plan(&plan, &manifest)?;
    let status_hint = format!("avatarback batch status --out {}", args.out.display());
    match args.engine {
        Engine::Slurm => {
            let sub = submit_slurm(&plan, &indices, args.jobs)?;
            match &sub.array_job {
                Some(id) => {
                    println!("submitted job array {id} ({} subjects); follow it with `{status_hint}`", indices.len());
                }
                None => println!("nothing to submit: every subject is finished or queued"),
            }
            Ok(())
        }
        Engine::Local => run_local(&plan, &indices, args.jobs.unwrap_or(1), &status_hint),
        Engine::External => {
            println!(
                "plan written to {} ({} subjects); each worker runs `{} batch task --out {} --index I`, I = 0…{}",
                plan_path(&plan.out).display(),
                plan.subjects.len(),
                plan.binary.display(),
                plan.out.display(),
                plan.subjects.len() - 1
            );
            Ok(())
        }
    }
}

/// `--dry-run`: the Slurm scripts, or the commands of the local engine, or the plan.
fn dry_run(plan: &Plan, engine: Engine, indices: &[usize], jobs: Option<usize>) -> anyhow::Result<String> {
    Ok(match engine {
        Engine::Slurm => slurm_dry_run(plan, indices, jobs),
        Engine::Local => {
            let mut text = format!("# dry run: nothing written; {} worker(s)\n", jobs.unwrap_or(1));
            for step in plan.steps.iter().filter(|s| !s.satisfied()) {
                text += &format!("(cd {} && {})\n", step.workdir.display(), step.command.join(" "));
            }
            for &i in indices {
                let name = &plan.subjects[i].name;
                text +=
                    &format!("{} batch task --out {} --subject {name}\n", plan.binary.display(), plan.out.display());
            }
            text
        }
        Engine::External => serde_json::to_string_pretty(plan)? + "\n",
    })
}

fn run_local(plan: &Plan, indices: &[usize], jobs: usize, status_hint: &str) -> anyhow::Result<()> {
    run_steps(plan)?;
    let report = |r: &LocalResult| {
        let line = match r.code {
            Some(0) => format!("done in {:.0} s", r.seconds),
            Some(crate::preempt::EXIT_CODE) => "interrupted (SIGUSR1): checkpoint written".to_string(),
            code => {
                let error = read_state(&plan.out, &r.name).and_then(|s| s.error).unwrap_or_default();
                let how = code.map_or("killed".to_string(), |c| format!("exit {c}"));
                format!("failed ({how}): {error}")
            }
        };
        println!("{}: {line}", r.name);
    };
    let results = run_subjects(plan, indices, jobs, report);
    let failed = results.iter().filter(|r| r.code != Some(0)).count();
    if failed > 0 {
        anyhow::bail!("{failed} of {} subjects did not finish; see `{status_hint}`", results.len());
    }
    println!("{} subjects done; `avatarback batch report --out {}` tabulates them", results.len(), plan.out.display());
    Ok(())
}

fn status(args: OutArgs) -> anyhow::Result<()> {
    let (_, statuses) = batch_status(&args.out)?;
    let width = statuses.iter().map(|(n, _)| n.len()).max().unwrap_or(0);
    for (name, status) in statuses {
        println!("{name:<width$}  {status}");
    }
    Ok(())
}

fn report(args: OutArgs) -> anyhow::Result<()> {
    let plan = read_plan(&args.out)?;
    let report = crate::batch::report::build_report(&plan);
    crate::batch::report::write_report(&plan.out, &report)?;
    print!("{}", crate::batch::report::markdown(&report));
    eprintln!("wrote {}/report.{{md,csv,json}}", plan.out.display());
    Ok(())
}

fn task(args: TaskArgs) -> anyhow::Result<()> {
    let plan = read_plan(&args.out)?;
    let subject = match (args.index, &args.subject) {
        (Some(i), _) => plan.subjects.get(i).ok_or_else(|| {
            input_error("--index", format!("{i} is out of range: the plan has {} subjects", plan.subjects.len()))
        })?,
        (None, Some(name)) => plan.subject(name).map(|(_, s)| s).ok_or_else(|| {
            input_error("--subject", format!("no subject {name:?} in {}", plan_path(&plan.out).display()))
        })?,
        (None, None) => return Err(input_error("--index", "give --index or --subject")),
    };
    // Paths inside fit configs (the prior, the refiner) are relative to where `batch submit` ran.
    std::env::set_current_dir(&plan.workdir)
        .map_err(|e| input_error(&plan.workdir, format!("cannot enter the batch's working directory: {e}")))?;
    run_task(&plan, subject, fit_action)
}

/// Runs `avatarback fit` (in this process) for a task's action.
fn fit_action(action: &TaskAction) -> anyhow::Result<()> {
    let args = match action {
        TaskAction::AlreadyFinished(_) => return Ok(()),
        TaskAction::Resume(dir) => super::fit::Args {
            data: None,
            config: None,
            device: None,
            out: dir.parent().map(PathBuf::from).unwrap_or_default(),
            resume: Some(dir.clone()),
            head_model: None,
            init_from: None,
            quiet: true,
        },
        TaskAction::Fresh { config, data, head_model, out, device } => super::fit::Args {
            data: data.clone(),
            config: Some(config.clone()),
            device: Some(*device),
            out: out.clone(),
            resume: None,
            head_model: head_model.clone(),
            init_from: None,
            quiet: true,
        },
    };
    super::fit::run(args)
}
