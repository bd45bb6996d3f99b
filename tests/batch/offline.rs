//! Batch tests without a cluster and without fits: stand-in `sbatch`, `squeue` and `sacct` scripts on `PATH`
//! record whether anything was submitted and answer the queue with known states.

use super::*;

/// A folder of executable stand-ins for Slurm's clients; `PATH` with it first.
fn fake_clients(dir: &Path, scripts: &[(&str, &str)]) -> String {
    use std::os::unix::fs::PermissionsExt;
    let bin = dir.join("fake-bin");
    std::fs::create_dir_all(&bin).unwrap();
    for (name, body) in scripts {
        let path = bin.join(name);
        std::fs::write(&path, format!("#!/bin/sh\n{body}\n")).unwrap();
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o755)).unwrap();
    }
    format!("{}:{}", bin.display(), std::env::var("PATH").unwrap_or_default())
}

/// `sbatch` that records each call in `<dir>/sbatch-called` and answers job 77.
fn recording_sbatch(dir: &Path) -> (String, PathBuf) {
    let marker = dir.join("sbatch-called");
    let path = fake_clients(dir, &[("sbatch", &format!("echo \"$@\" >> '{}'\necho 77", marker.display()))]);
    (path, marker)
}

/// Every way a manifest can be wrong ends in one line naming the manifest, exit code 2, and neither a submitted
/// job nor an output folder.
#[test]
fn bad_manifests_exit_2_with_one_line_and_submit_nothing() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("tiny.toml"), tiny_config().to_toml()).unwrap();
    let dataset = dir.path().join("dataset");
    std::fs::create_dir_all(&dataset).unwrap();
    std::fs::write(dataset.join("transforms_train.json"), "{}").unwrap();
    let (path, marker) = recording_sbatch(dir.path());
    let subject = |extra: &str| format!("[[subject]]\nname = \"a\"\nconfig = \"tiny.toml\"\n{extra}\n");
    let seeded = subject("population_seed = 1");
    let cases: Vec<(&str, String, PathBuf, &str)> = vec![
        ("unknown key", format!("colour = 1\n{seeded}"), dir.path().join("o1"), "unknown field `colour`"),
        (
            "unknown subject key",
            subject("population_seed = 1\nconfg = 1"),
            dir.path().join("o2"),
            "unknown field `confg`",
        ),
        (
            "unknown override",
            subject("population_seed = 1\noverrides = { train = { iteration = 3 } }"),
            dir.path().join("o3"),
            "overrides: unknown field `iteration`",
        ),
        ("missing dataset", subject("data = \"nowhere\""), dir.path().join("o4"), "nowhere not found"),
        ("duplicate names", format!("{seeded}{seeded}"), dir.path().join("o5"), "duplicate subject name \"a\""),
        ("out inside the dataset", subject("data = \"dataset\""), dataset.join("runs"), "is inside the dataset"),
        ("data and seed", subject("data = \"dataset\"\npopulation_seed = 1"), dir.path().join("o7"), "exactly one of"),
        (
            "missing config",
            "[[subject]]\nname = \"a\"\npopulation_seed = 1\nconfig = \"none.toml\"\n".into(),
            dir.path().join("o8"),
            "cannot read config",
        ),
        ("bad name", "[[subject]]\nname = \"../a\"\npopulation_seed = 1\n".into(), dir.path().join("o9"), "plain name"),
        ("bad memory", format!("[resources]\nmemory = \"lots\"\n{seeded}"), dir.path().join("o10"), "resources.memory"),
        ("no subjects", "[resources]\ncpus = 1\n".into(), dir.path().join("o11"), "no [[subject]]"),
    ];
    let manifest = dir.path().join("subjects.toml");
    for (what, text, out, expect) in cases {
        std::fs::write(&manifest, text).unwrap();
        for engine in ["slurm", "local"] {
            let result =
                avatarback(&["batch", "submit", "--manifest", p(&manifest), "--engine", engine, "--out", p(&out)])
                    .env("PATH", &path)
                    .output()
                    .unwrap();
            let stderr = String::from_utf8_lossy(&result.stderr);
            assert_eq!(result.status.code(), Some(2), "{what} ({engine}): {stderr}");
            assert!(stderr.starts_with("error: ") && stderr.lines().count() == 1, "{what}: {stderr}");
            assert!(stderr.contains(p(&manifest)) && stderr.contains(expect), "{what}: {stderr}");
            assert!(!marker.exists(), "{what}: sbatch was called");
            assert!(!out.exists(), "{what}: {} was written", out.display());
        }
    }
}

/// `--dry-run` prints the scripts with the manifest's resources, the step dependency, the preemption options and
/// a throttle from `-j`; the scripts are valid bash; nothing is submitted or written.
#[test]
fn slurm_dry_run_prints_valid_scripts_and_submits_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let manifest = write_batch(dir.path());
    let text = std::fs::read_to_string(&manifest).unwrap().replace(
        "[resources]\ncpus = 1\nmemory = \"500M\"\ntime = \"00:20:00\"",
        "[resources]\ncpus = 4\nmemory = \"16G\"\ntime = \"02:00:00\"\ndevice = \"wgpu\"\ngpus = 2\n\n\
         [slurm]\npartition = \"gpu\"\nsignal_seconds = 300\nextra_args = [\"--qos=long\"]",
    );
    std::fs::write(&manifest, text).unwrap();
    let (path, marker) = recording_sbatch(dir.path());
    let out = dir.path().join("runs");
    let args =
        ["batch", "submit", "--manifest", p(&manifest), "--engine", "slurm", "-j", "2", "--dry-run", "--out", p(&out)];
    let printed = ok(avatarback(&args).env("PATH", &path).output().unwrap());
    for line in [
        "#SBATCH --array=0-2%2",
        "#SBATCH --cpus-per-task=4",
        "#SBATCH --mem=16G",
        "#SBATCH --time=02:00:00",
        "#SBATCH --gres=gpu:2",
        "#SBATCH --partition=gpu",
        "#SBATCH --qos=long",
        "#SBATCH --signal=USR1@300",
        "#SBATCH --requeue",
        "NAMES=(s0 s1 s2)",
        "batch task --out \"$OUT\" --subject \"$name\"",
        "scontrol requeue",
        "--dependency=afterok:$STEP_PREP",
        "sh -c 'echo prepared > prep.txt'",
    ] {
        assert!(printed.contains(line), "missing {line:?} in:\n{printed}");
    }
    let script = dir.path().join("printed.sh");
    std::fs::write(&script, &printed).unwrap();
    let syntax = Command::new("bash").arg("-n").arg(&script).output().unwrap();
    assert!(syntax.status.success(), "{}", String::from_utf8_lossy(&syntax.stderr));
    assert!(!marker.exists() && !out.exists(), "the dry run submitted or wrote something");
}

/// The shipped example (`configs/subjects.toml`, the README's four subjects with the demo config) validates, prior
/// and refiner included, and becomes one array of four tasks.
#[test]
fn the_shipped_example_manifest_is_valid() {
    let dir = tempfile::tempdir().unwrap();
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/subjects.toml");
    let out = dir.path().join("runs");
    let args = ["batch", "submit", "--manifest", p(&manifest), "--engine", "slurm", "--dry-run", "--out", p(&out)];
    let printed = ok(avatarback(&args).current_dir(env!("CARGO_MANIFEST_DIR")).output().unwrap());
    assert!(printed.contains("#SBATCH --array=0-3\n") && printed.contains("#SBATCH --signal=USR1@300"), "{printed}");
    assert!(printed.contains("NAMES=(demo short-1000002 bob-1000000 long-1000010)"), "{printed}");
}

fn scores(psnr: f64) -> Option<SplitScores> {
    Some(SplitScores { psnr, ssim: psnr / 100.0, images: 2 })
}

/// Metrics with the given PSNRs (val, test, back) and SSIM = PSNR / 100.
fn metrics((val, test, back): (f64, f64, f64)) -> Metrics {
    Metrics {
        psnr_mode: "mean_of_channels".into(),
        ssim_variant: "3dgs".into(),
        val: scores(val),
        test: scores(test),
        back: scores(back),
        back_per_view: vec![],
        gaussians: 100,
        primitives: "gaussians".into(),
        faces_covered: 10,
        faces: 20,
    }
}

/// A finished run folder: `metrics.json` (AvatarBack's when `baseline/` is given) and `finished.json`.
fn finished_run(run: &Path, root: Metrics, baseline: Option<Metrics>) {
    std::fs::create_dir_all(run.join("baseline")).unwrap();
    std::fs::write(run.join("metrics.json"), serde_json::to_vec(&root).unwrap()).unwrap();
    if let Some(b) = baseline {
        std::fs::write(run.join("baseline/metrics.json"), serde_json::to_vec(&b).unwrap()).unwrap();
    }
    std::fs::write(run.join("finished.json"), "{}").unwrap();
}

/// A manifest of procedural subjects `names` (seeds 1, 2, …) with the tiny config.
fn procedural_manifest(dir: &Path, names: &[&str]) -> PathBuf {
    std::fs::write(dir.join("tiny.toml"), tiny_config().to_toml()).unwrap();
    let text: String = names
        .iter()
        .enumerate()
        .map(|(i, n)| format!("[[subject]]\nname = \"{n}\"\npopulation_seed = {}\nconfig = \"tiny.toml\"\n", i + 1))
        .collect();
    let manifest = dir.join("subjects.toml");
    std::fs::write(&manifest, text).unwrap();
    manifest
}

/// A run folder part-way through `reconstruct`: its config and a checkpoint at `step`.
fn partial_run(run: &Path, step: u64) {
    std::fs::create_dir_all(run.join("reconstruct/checkpoints")).unwrap();
    std::fs::write(run.join("config.toml"), tiny_config().to_toml()).unwrap();
    std::fs::write(run.join(format!("reconstruct/checkpoints/ckpt-{step:08}.json")), "{}").unwrap();
}

/// `batch status` against a queue with known answers and fabricated run folders and task states: one line per
/// subject saying done (with its scores), running at stage and iteration, failed with its error, pending,
/// interrupted where it got to, or not started.
#[test]
fn status_reads_the_queue_the_run_folders_and_the_task_states() {
    let dir = tempfile::tempdir().unwrap();
    let names = ["a", "b", "c", "d", "e", "f"];
    let manifest = procedural_manifest(dir.path(), &names);
    let queue = dir.path().join("queue.txt");
    std::fs::write(
        &queue,
        "77_1|RUNNING|None\n77_2|FAILED|NonZeroExitCode\n77_3|PENDING|Priority\n77_4|CANCELLED|None\n",
    )
    .unwrap();
    let marker = dir.path().join("sbatch-called");
    let path = fake_clients(
        dir.path(),
        &[
            ("sbatch", &format!("echo \"$@\" >> '{}'\necho 77", marker.display())),
            ("squeue", &format!("cat '{}'", queue.display())),
            ("sacct", "exit 1"),
        ],
    );
    let out = dir.path().join("runs");
    let submit = ["batch", "submit", "--manifest", p(&manifest), "--engine", "slurm", "--out", p(&out)];
    let printed = ok(avatarback(&submit).env("PATH", &path).output().unwrap());
    assert!(printed.contains("submitted job array 77 (6 subjects)"), "{printed}");
    assert!(std::fs::read_to_string(&marker).unwrap().contains("array.sh"));

    finished_run(&out.join("a"), metrics((21.0, 20.0, 13.5)), None);
    partial_run(&out.join("b"), 15);
    let failed = TaskState { error: Some("boom: the disk is full".into()), ..TaskState::now(Phase::Failed, None) };
    write_state(&out, "c", &failed).unwrap();
    partial_run(&out.join("e"), 10);
    let mut gone = std::process::Command::new("true").spawn().unwrap();
    let dead_pid = gone.id();
    gone.wait().unwrap();
    write_state(&out, "e", &TaskState { pid: dead_pid, host: host_name(), ..TaskState::now(Phase::Running, None) })
        .unwrap();

    let status = ok(avatarback(&["batch", "status", "--out", p(&out)]).env("PATH", &path).output().unwrap());
    let want = [
        "a  done: front 21.00 dB, back 13.50 dB",
        "b  running: reconstruct iteration 15 of 40 (job 77_1)",
        "c  failed: boom: the disk is full",
        "d  pending (job 77_3: Priority)",
        "e  interrupted (cancelled) at reconstruct iteration 10 of 40; `batch submit` again resumes it",
        "f  not started",
    ];
    assert_eq!(status.lines().collect::<Vec<_>>(), want, "{status}");
}

/// `batch report` against hand-computed values: four finished subjects (three with AvatarBack, one
/// reconstruct-only), one unfinished; means and sample standard deviations per method and column.
#[test]
fn report_tabulates_both_methods_with_mean_and_spread() {
    let dir = tempfile::tempdir().unwrap();
    let manifest = procedural_manifest(dir.path(), &["a", "b", "c", "d", "e"]);
    let out = dir.path().join("runs");
    let args = ["batch", "submit", "--manifest", p(&manifest), "--engine", "external", "--out", p(&out)];
    ok(avatarback(&args).output().unwrap());
    // (baseline, AvatarBack) PSNRs as (val, test, back).
    finished_run(&out.join("a"), metrics((20.5, 19.0, 14.0)), Some(metrics((20.0, 19.0, 12.0))));
    finished_run(&out.join("b"), metrics((22.0, 20.5, 15.0)), Some(metrics((22.0, 20.0, 13.0))));
    finished_run(&out.join("c"), metrics((27.0, 24.0, 19.0)), Some(metrics((27.0, 24.0, 11.0))));
    finished_run(&out.join("d"), metrics((23.0, 21.0, 16.0)), None);
    partial_run(&out.join("e"), 5);

    let markdown = ok(avatarback(&["batch", "report", "--out", p(&out)]).output().unwrap());
    let json = read_json(&out.join("report.json"));
    let stat = |method: &str, column: &str| &json["summary"][method][column];
    let close = |v: &serde_json::Value, want: f64| (v.as_f64().unwrap() - want).abs() < 1e-9;
    // baseline val: 20, 22, 27, 23 → mean 23, sample std √(26/3); back: 12, 13, 11, 16 → 13, √(14/3).
    assert!(close(&stat("baseline", "front_val_psnr")["mean"], 23.0));
    assert!(close(&stat("baseline", "front_val_psnr")["std"], (26.0f64 / 3.0).sqrt()));
    assert!(close(&stat("baseline", "back_psnr")["std"], (14.0f64 / 3.0).sqrt()));
    assert!(close(&stat("baseline", "front_val_ssim")["mean"], 0.23));
    assert_eq!(stat("baseline", "back_psnr")["n"], 4);
    // AvatarBack back: 14, 15, 19 → mean 16, std √7 (d has no AvatarBack row).
    assert!(close(&stat("avatarback", "back_psnr")["mean"], 16.0));
    assert!(close(&stat("avatarback", "back_psnr")["std"], 7.0f64.sqrt()));
    assert_eq!(stat("avatarback", "back_psnr")["n"], 3);
    assert_eq!(json["missing"], serde_json::json!(["e"]));

    assert!(markdown.contains("| a | AvatarBack | 20.50 | 0.2050 | 19.00 | 0.1900 | 14.00 | 0.1400 |"), "{markdown}");
    assert!(markdown.contains("| mean ± std (n = 4) | baseline | 23.00 ± 2.94 | 0.2300 ± 0.0294 |"), "{markdown}");
    assert!(markdown.contains("| 16.00 ± 2.65 | 0.1600 ± 0.0265 |"), "{markdown}");
    assert!(markdown.contains("Not finished (not in the table): e."), "{markdown}");
    assert_eq!(std::fs::read_to_string(out.join("report.md")).unwrap(), markdown);

    let csv = std::fs::read_to_string(out.join("report.csv")).unwrap();
    let row = |prefix: &str| -> Vec<String> {
        csv.lines()
            .find(|l| l.starts_with(prefix))
            .unwrap_or_else(|| panic!("no {prefix} in {csv}"))
            .split(',')
            .map(String::from)
            .collect()
    };
    assert_eq!(row("kind,")[7], "back_psnr");
    assert_eq!(csv.lines().filter(|l| l.starts_with("subject,")).count(), 7);
    assert!((row("std,,avatarback")[7].parse::<f64>().unwrap() - 7.0f64.sqrt()).abs() < 1e-12);
    assert_eq!(row("subject,d,baseline")[3], "23");
}

/// A failed shared step stops the local batch before any subject starts, as `afterok` does on Slurm.
#[test]
fn a_failed_step_stops_the_subjects() {
    let dir = tempfile::tempdir().unwrap();
    let manifest = procedural_manifest(dir.path(), &["a"]);
    let text = std::fs::read_to_string(&manifest).unwrap();
    std::fs::write(&manifest, format!("[[step]]\nname = \"broken\"\ncommand = [\"sh\", \"-c\", \"exit 3\"]\n\n{text}"))
        .unwrap();
    let out = dir.path().join("runs");
    let result = avatarback(&["batch", "submit", "--manifest", p(&manifest), "--engine", "local", "--out", p(&out)])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&result.stderr);
    assert_eq!(result.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("step broken failed"), "{stderr}");
    assert!(!out.join("a").exists(), "the subject ran after a failed step");
    let status = ok(avatarback(&["batch", "status", "--out", p(&out)]).output().unwrap());
    assert_eq!(status.trim(), "a  not started");
}
