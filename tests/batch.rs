//! `avatarback batch` end to end: the local engine against plain `fit`, preemption by SIGUSR1, a real single-node
//! Slurm cluster that requeues, preempts and SIGKILLs tasks mid-run, bad manifests, the dry run, `status` against a
//! queue with known answers, and `report` against hand-computed means and spreads.
//!
//! The fits are tiny (a reconstruct-only config of 40 iterations on a procedural capture at 8 % size), so a
//! subject takes seconds; what these tests check is scheduling, resuming and bookkeeping, not quality.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::sync::OnceLock;
use std::time::Duration;

use avatarback::avatar::checkpoint::checkpoint_steps;
use avatarback::avatar::evaluate::SplitScores;
use avatarback::avatar::FitConfig;
use avatarback::batch::slurm::{parse_queue, read_submissions};
use avatarback::batch::task::{host_name, write_state, Phase, TaskState};
use avatarback::pipeline::Metrics;
use common::slurm::{wait_for, Slurm};

const BIN: &str = env!("CARGO_BIN_EXE_avatarback");
const ITERATIONS: u64 = 40;
/// The manifest's subjects: name and population seed (s1 also overrides `train.lambda_dssim`).
const SUBJECTS: [(&str, u64); 3] = [("s0", 1_000_003), ("s1", 1_000_004), ("s2", 1_000_000)];

/// Reconstruct only, 40 iterations, a checkpoint every 5, a two-timestep capture at 8 % size, tiny figures.
fn tiny_config() -> FitConfig {
    let mut cfg = FitConfig::demo();
    cfg.name = "tiny".into();
    cfg.stages = vec!["reconstruct".into()];
    let c = &mut cfg.capture;
    (c.scale, c.timesteps, c.test_timesteps, c.back_views, c.supersample, c.progress) = (0.08, 2, 1, 2, 1, false);
    let t = &mut cfg.train;
    (t.iterations, t.position_lr_max_steps, t.densify_from_iter, t.sh_increase_interval) =
        (ITERATIONS, ITERATIONS, 100_000, 10);
    (cfg.checkpoint.interval, cfg.checkpoint.keep) = (5, 2);
    (cfg.eval.interval, cfg.eval.turntable_frames, cfg.eval.turntable_resolution) = (0, 2, 16);
    cfg
}

const MANIFEST: &str = r#"
[resources]
cpus = 1
memory = "500M"
time = "00:20:00"

[[step]]
name = "prep"
command = ["sh", "-c", "echo prepared > prep.txt"]
creates = "prep.txt"

[[subject]]
name = "s0"
population_seed = 1000003
config = "tiny.toml"

[[subject]]
name = "s1"
population_seed = 1000004
config = "tiny.toml"
overrides = { train = { lambda_dssim = 0.1 } }

[[subject]]
name = "s2"
population_seed = 1000000
config = "tiny.toml"
"#;

/// Writes `tiny.toml` and `subjects.toml` into `dir`; returns the manifest.
fn write_batch(dir: &Path) -> PathBuf {
    std::fs::write(dir.join("tiny.toml"), tiny_config().to_toml()).unwrap();
    let manifest = dir.join("subjects.toml");
    std::fs::write(&manifest, MANIFEST).unwrap();
    manifest
}

fn avatarback(args: &[&str]) -> Command {
    let mut cmd = Command::new(BIN);
    cmd.args(args).env_remove(avatarback::failpoint::KILL_AT_VAR);
    cmd
}

/// stdout of a command that must succeed.
fn ok(out: Output) -> String {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "failed ({:?}): {stderr}\n{}", out.status, String::from_utf8_lossy(&out.stdout));
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn p(path: &Path) -> &str {
    path.to_str().unwrap()
}

/// The manifest fitted by the local engine with two workers: the reference every other run is compared with.
struct Reference {
    out: PathBuf,
    dir: PathBuf,
}

fn reference() -> &'static Reference {
    static REFERENCE: OnceLock<Reference> = OnceLock::new();
    REFERENCE.get_or_init(|| {
        let root = Path::new(env!("CARGO_TARGET_TMPDIR"));
        remove_stale(root, "batch-reference-");
        let dir = root.join(format!("batch-reference-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let manifest = write_batch(&dir);
        let out = dir.join("local");
        let args = ["batch", "submit", "--manifest", p(&manifest), "--engine", "local", "-j", "2", "--out", p(&out)];
        let stdout = ok(avatarback(&args).output().unwrap());
        assert!(stdout.contains("3 subjects done"), "{stdout}");
        Reference { out, dir }
    })
}

/// Removes folders left by earlier test processes (older than an hour, so concurrent runs keep theirs).
fn remove_stale(root: &Path, prefix: &str) {
    let hour = Duration::from_secs(3600);
    for entry in std::fs::read_dir(root).into_iter().flatten().flatten() {
        let stale = entry.metadata().and_then(|m| m.modified()).map(|t| t.elapsed().unwrap_or_default() > hour);
        if entry.file_name().to_string_lossy().starts_with(prefix) && stale.unwrap_or(false) {
            let _ = std::fs::remove_dir_all(entry.path());
        }
    }
}

fn read_json(path: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))).unwrap()
}

/// Every output of a finished run that must not depend on the engine or on interruptions.
const COMPARED: [&str; 4] = ["metrics.json", "avatar.safetensors", "point_cloud.ply", "reconstruct/curve.json"];

fn assert_same_run(a: &Path, b: &Path) {
    for file in COMPARED {
        let (x, y) = (std::fs::read(a.join(file)).unwrap(), std::fs::read(b.join(file)).unwrap());
        assert!(x == y, "{file} differs between {} and {}", a.display(), b.display());
    }
}

/// The local engine runs the step, then every subject with its own population seed and overrides, exactly as a
/// plain `fit` of the same config (checked by the SIGUSR1 test); a second submit finds everything finished.
#[test]
fn local_engine_fits_every_subject_with_its_seed_and_overrides() {
    let r = reference();
    assert_eq!(std::fs::read_to_string(r.dir.join("prep.txt")).unwrap(), "prepared\n");
    for (name, seed) in SUBJECTS {
        let run = r.out.join(name);
        assert!(run.join("finished.json").is_file(), "{name} did not finish");
        let cfg = FitConfig::from_toml(&std::fs::read_to_string(run.join("config.toml")).unwrap()).unwrap();
        assert_eq!((cfg.name.as_str(), cfg.capture.population_seed), (name, Some(seed)));
        assert_eq!(cfg.train.lambda_dssim, if name == "s1" { 0.1 } else { 0.2 }, "{name}: overrides");
    }
    let metrics: Vec<Vec<u8>> =
        SUBJECTS.iter().map(|(n, _)| std::fs::read(r.out.join(n).join("metrics.json")).unwrap()).collect();
    assert!(metrics[0] != metrics[1] && metrics[1] != metrics[2], "different subjects scored the same");

    let status = ok(avatarback(&["batch", "status", "--out", p(&r.out)]).output().unwrap());
    assert_eq!(status.lines().filter(|l| l.contains(" done: front ")).count(), 3, "{status}");

    let before = std::fs::metadata(r.out.join("s0/metrics.json")).unwrap().modified().unwrap();
    let manifest = r.dir.join("subjects.toml");
    let again =
        ok(avatarback(&["batch", "submit", "--manifest", p(&manifest), "--engine", "local", "--out", p(&r.out)])
            .output()
            .unwrap());
    assert_eq!(again.matches("finished already").count(), 3, "{again}");
    assert_eq!(std::fs::metadata(r.out.join("s0/metrics.json")).unwrap().modified().unwrap(), before);
}

/// SIGUSR1 (Slurm's warning before a time limit) makes `fit` write a checkpoint at the next iteration and exit with
/// 75; `fit --resume` continues from exactly that checkpoint to the avatar the batch made without interruption.
#[test]
fn sigusr1_makes_fit_checkpoint_exit_75_and_resume_to_the_same_avatar() {
    let r = reference();
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = tiny_config();
    cfg.name = "s0".into();
    cfg.capture.population_seed = Some(SUBJECTS[0].1);
    let cfg_path = dir.path().join("s0.toml");
    std::fs::write(&cfg_path, cfg.to_toml()).unwrap();
    let out = dir.path().join("runs");
    let child = avatarback(&["fit", "--quiet", "--config", p(&cfg_path), "--out", p(&out)])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let run = out.join("s0");
    let ckpts = run.join("reconstruct/checkpoints");
    wait_for(Duration::from_secs(120), || !checkpoint_steps(&ckpts).is_empty()).expect("no checkpoint appeared");
    // SAFETY: kill(2) on the pid of the child spawned above.
    assert_eq!(unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGUSR1) }, 0);
    let killed = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&killed.stderr);
    assert_eq!(killed.status.code(), Some(avatarback::preempt::EXIT_CODE), "{stderr}");
    assert!(stderr.contains("preempted (SIGUSR1)") && stderr.lines().count() == 1, "{stderr}");
    let step = checkpoint_steps(&ckpts)[0];
    assert!((5..ITERATIONS).contains(&step), "checkpoint at {step}");
    assert!(!run.join("metrics.json").exists() && !run.join("finished.json").exists());

    ok(avatarback(&["fit", "--quiet", "--resume", p(&run)]).output().unwrap());
    let done = read_json(&run.join("reconstruct/done.json"));
    assert_eq!(done["resumed_from_step"], step);
    assert_eq!(done["iterations_last_session"], ITERATIONS - step);
    assert_same_run(&r.out.join("s0"), &run);
}

/// The real thing on a real single-node Slurm: the manifest as one job array after its step. Mid-run, s0's task
/// is requeued by the engine (`scontrol requeue`), s1's gets SIGUSR1 (`scancel --signal=USR1`: it checkpoints,
/// exits 75, and its script requeues it), s2's is cancelled with SIGKILL and the manifest resubmitted (only s2 goes
/// into the new array). Every subject must finish, each having resumed from a checkpoint, with outputs
/// byte-identical to the local engine's uninterrupted runs.
#[test]
fn slurm_array_survives_requeue_preemption_and_sigkill_with_identical_results() {
    let Some(slurm) = Slurm::start() else { return };
    let dir = tempfile::tempdir().unwrap();
    let manifest = write_batch(dir.path());
    let out = dir.path().join("slurm");
    let submit = || {
        let args = ["batch", "submit", "--manifest", p(&manifest), "--engine", "slurm", "--out", p(&out)];
        ok(slurm.command(BIN).args(args).env_remove(avatarback::failpoint::KILL_AT_VAR).output().unwrap())
    };
    submit();
    let first = read_submissions(&out).pop().unwrap();
    assert_eq!(first.steps.len(), 1, "the step was not submitted");
    assert_eq!(first.tasks.len(), 3);
    let task = |i: usize| format!("{}_{i}", first.array_job.as_deref().unwrap());
    let state_of = |id: &str| {
        parse_queue(&slurm.run("squeue", &["-h", "-r", "--states=all", "-o", "%i|%T|%r", "-j", id])).remove(id)
    };
    let mid_run = |name: &str| {
        let ckpts = out.join(name).join("reconstruct/checkpoints");
        wait_for(Duration::from_secs(150), || !checkpoint_steps(&ckpts).is_empty())
            .unwrap_or_else(|_| panic!("{name} never reached its first checkpoint"));
        assert!(!out.join(name).join("finished.json").exists(), "{name} finished before it could be interrupted");
    };

    // s0 and s1 start together (the node has 2 CPUs); s2 waits for a free one.
    mid_run("s0");
    mid_run("s1");
    slurm.run("scontrol", &["requeue", &task(0)]);
    slurm.run("scancel", &["--signal=USR1", &task(1)]);
    mid_run("s2");
    slurm.run("scancel", &["--signal=KILL", &task(2)]);
    wait_for(Duration::from_secs(60), || state_of(&task(2)).is_some_and(|e| !e.is_pending() && !e.is_running()))
        .expect("s2 was not cancelled");

    let resubmitted = submit();
    let second = read_submissions(&out).pop().unwrap();
    let log = |name: &str| std::fs::read_to_string(out.join(format!(".batch/logs/{name}.log"))).unwrap();
    assert_eq!(second.tasks, vec![(2, "s2".to_string())], "{resubmitted}\ns0: {}\ns1: {}", log("s0"), log("s1"));
    assert!(second.steps.is_empty(), "the step ran again although prep.txt exists");
    let all_finished = || SUBJECTS.iter().all(|(n, _)| out.join(n).join("finished.json").is_file());
    wait_for(Duration::from_secs(180), all_finished).expect("not every subject finished");

    let r = reference();
    for (name, _) in SUBJECTS {
        let run = out.join(name);
        let from = read_json(&run.join("reconstruct/done.json"))["resumed_from_step"].as_u64();
        assert!(from.is_some_and(|s| s < ITERATIONS), "{name} was not resumed from a checkpoint ({from:?})");
        assert_same_run(&r.out.join(name), &run);
    }
    assert!(log("s0").contains("(restart 1)"), "s0 was not requeued: {}", log("s0"));
    assert!(log("s1").contains("preempted: checkpoint written; requeueing"), "s1: {}", log("s1"));
    assert!(log("s2").contains(&format!("task {}_2 ", second.array_job.as_deref().unwrap())), "s2: {}", log("s2"));

    let status = ok(slurm.command(BIN).args(["batch", "status", "--out", p(&out)]).output().unwrap());
    assert_eq!(status.lines().filter(|l| l.contains(" done: front ")).count(), 3, "{status}");
    ok(avatarback(&["batch", "report", "--out", p(&out)]).output().unwrap());
    let csv = std::fs::read_to_string(out.join("report.csv")).unwrap();
    assert_eq!(csv.lines().filter(|l| l.starts_with("subject,")).count(), 3, "{csv}");
}

/// The tests that need no cluster and run no fit: bad input, the dry run, `status` and `report` on fabricated runs.
#[path = "batch/offline.rs"]
mod offline;
