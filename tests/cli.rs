//! Bad input through the real binary, for every command: exactly one line on stderr that names the file and the
//! problem, exit code 2, no panic, and nothing partial left behind — malformed and unknown config fields, broken
//! datasets, bad PLY and safetensors files, an unwritable `--out`, a full disk (a child limited by RLIMIT_FSIZE),
//! an `--out` that is a file, and `capture --out` into a folder that is not a capture.

mod common;
use common::{copy_dir, files_under};

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use avatarback::data::capture::{make_procedural_subject, CaptureConfig};

const BIN: &str = env!("CARGO_BIN_EXE_avatarback");

/// A tiny valid dataset made once per process.
fn dataset() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("avatarback-cli-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let cfg = CaptureConfig {
            seed: 3,
            scale: 0.08,
            timesteps: 2,
            test_timesteps: 1,
            back_views: 1,
            supersample: 1,
            ..CaptureConfig::default()
        };
        make_procedural_subject(&cfg, &dir).expect("capture");
        dir
    })
}

/// Runs the binary (optionally under `ulimit -f <blocks>` with SIGXFSZ ignored, so writes fail with EFBIG).
fn run(args: &[&str], file_limit_kb: Option<u64>) -> (Option<i32>, String) {
    let out = match file_limit_kb {
        None => Command::new(BIN).args(args).output().unwrap(),
        Some(kb) => {
            let script = format!("trap '' XFSZ; ulimit -f {kb}; exec \"$0\" \"$@\"");
            Command::new("bash").arg("-c").arg(script).arg(BIN).args(args).output().unwrap()
        }
    };
    (out.status.code(), String::from_utf8_lossy(&out.stderr).into_owned())
}

/// Asserts the bad-input contract for one invocation.
fn rejects(what: &str, args: &[&str], limit: Option<u64>, names: &str, says: &str) {
    let (code, err) = run(args, limit);
    assert_eq!(code, Some(2), "{what}: exit code {code:?}, stderr {err}");
    assert!(!err.contains("panicked"), "{what}: panic: {err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{what}: not one line:\n{err}");
    assert!(err.starts_with("error: "), "{what}: {err}");
    assert!(err.contains(names), "{what}: `{err}` does not name `{names}`");
    assert!(err.to_lowercase().contains(&says.to_lowercase()), "{what}: `{err}` does not say `{says}`");
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn fit_rejects_bad_configs_and_datasets_in_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let runs = dir.path().join("runs");
    let write = |name: &str, text: &str| {
        let p = dir.path().join(name);
        std::fs::write(&p, text).unwrap();
        p
    };
    let malformed = write("malformed.toml", "name = \"x\"\nseed = \"not a number\"\n");
    let syntax = write("syntax.toml", "name = \"x\"\n[train\niterations = 3\n");
    let unknown = write("unknown.toml", "name = \"x\"\n\n[train]\niterationz = 3\n");
    let demo = avatarback::avatar::config::DEMO_TOML.replace(
        "stages = [\"reconstruct\", \"ssg\", \"synthesize\", \"refine\"]",
        "stages = [\"reconstruct\", \"teleport\"]",
    );
    assert!(demo.contains("teleport"), "the demo config's stages line changed");
    let stage = write("stage.toml", &demo);
    let fine = avatarback::avatar::config::DEMO_TOML.replace("\nsupersample = 4\n", "\nsupersample = 0\n");
    assert!(fine.contains("supersample = 0"), "the demo config's supersample line changed");
    let supersample = write("supersample.toml", &fine);
    let cases: [(&Path, &str, &str); 5] = [
        (&malformed, "malformed.toml", "line 2"),
        (&syntax, "syntax.toml", "line 2"),
        (&unknown, "unknown.toml", "iterationz"),
        (&stage, "stage.toml", "teleport"),
        (&supersample, "supersample.toml", "avatarback.supersample"),
    ];
    for (path, name, says) in cases {
        rejects(name, &["fit", "--quiet", "--config", s(path), "--out", s(&runs)], None, name, says);
    }
    rejects("absent config", &["fit", "--config", s(&dir.path().join("absent.toml"))], None, "absent.toml", "read");

    // Broken datasets: each is a copy of a good one with one thing wrong.
    let broken = |name: &str, edit: &dyn Fn(&Path)| {
        let d = dir.path().join(name);
        copy_dir(dataset(), &d);
        edit(&d);
        d
    };
    let bad_json = broken("bad_json", &|d| std::fs::write(d.join("transforms_train.json"), "{\"frames\": [").unwrap());
    let no_image = broken("no_image", &|d| std::fs::remove_file(d.join("images/00000_00.png")).unwrap());
    let bad_npz = broken("bad_npz", &|d| std::fs::write(d.join("flame_param/00000.npz"), b"garbage").unwrap());
    let nan_npz = broken("nan_npz", &|d| {
        use avatarback::data::npy::{read_npz, write_npz, NpyArray};
        let p = d.join("flame_param/00000.npz");
        let mut npz = read_npz(&p).unwrap();
        let n = npz["expr"].shape.iter().product::<usize>();
        let mut v = vec![0.0f32; n];
        v[n - 1] = f32::NAN;
        npz.insert("expr".into(), NpyArray::f32(&npz["expr"].shape.clone(), v));
        write_npz(&p, &npz).unwrap();
    });
    let cases: [(&Path, &str, &str); 4] = [
        (&bad_json, "transforms_train.json", "malformed"),
        (&no_image, "00000_00.png", "missing"),
        (&bad_npz, "00000.npz", "npz"),
        (&nan_npz, "00000.npz", "NaN"),
    ];
    for (data, names, says) in cases {
        rejects(names, &["fit", "--quiet", "--data", s(data), "--out", s(&runs)], None, names, says);
        assert!(files_under(&runs).is_empty(), "{names}: a run folder was left behind: {:?}", files_under(&runs));
    }
}

#[test]
fn fit_rejects_unwritable_outputs_and_a_full_disk() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("plain-file");
    std::fs::write(&file, "x").unwrap();
    let under_file = file.join("runs");
    let data = s(dataset());
    rejects("--out under a file", &["fit", "--quiet", "--data", data, "--out", s(&under_file)], None, "plain-file", "");
    rejects("--out is a file", &["fit", "--quiet", "--data", data, "--out", s(&file)], None, "plain-file", "");

    // 64 KiB per file: the config and run record fit, the first checkpoint does not.
    let cfg = dir.path().join("short.toml");
    let mut c = avatarback::avatar::FitConfig::demo();
    c.stages = vec!["reconstruct".into()];
    c.train.iterations = 4;
    c.checkpoint.interval = 2;
    std::fs::write(&cfg, c.to_toml()).unwrap();
    let runs = dir.path().join("runs");
    let args = ["fit", "--quiet", "--data", data, "--config", s(&cfg), "--out", s(&runs)];
    rejects("full disk", &args, Some(64), "ckpt-00000002", "too large");
    let temporaries: Vec<_> = files_under(&runs).into_iter().filter(|p| s(p).contains(".tmp-")).collect();
    assert!(temporaries.is_empty(), "half-written files left: {temporaries:?}");
}

#[test]
fn capture_refuses_foreign_folders_and_leaves_nothing_partial() {
    let dir = tempfile::tempdir().unwrap();
    let foreign = dir.path().join("thesis");
    std::fs::create_dir(&foreign).unwrap();
    std::fs::write(foreign.join("chapter1.tex"), "precious").unwrap();
    let tiny = ["--scale", "0.05", "--timesteps", "2", "--test-timesteps", "1", "--back-views", "1"];
    let mut args = vec!["capture", "--out", s(&foreign)];
    args.extend(tiny);
    rejects("non-empty folder", &args, None, "thesis", "--force");
    assert_eq!(std::fs::read_to_string(foreign.join("chapter1.tex")).unwrap(), "precious");

    let file = dir.path().join("plain-file");
    std::fs::write(&file, "x").unwrap();
    let mut args = vec!["capture", "--out", s(&file)];
    args.extend(tiny);
    rejects("--out is a file", &args, None, "plain-file", "not a folder");
    let under = file.join("subject");
    let mut args = vec!["capture", "--out", s(&under)];
    args.extend(tiny);
    rejects("--out under a file", &args, None, "plain-file", "");

    let full = dir.path().join("full");
    let mut args = vec!["capture", "--out", s(&full)];
    args.extend(tiny);
    rejects("full disk", &args, Some(4), "full", "too large");
    let left: Vec<_> = std::fs::read_dir(dir.path()).unwrap().flatten().map(|e| e.file_name()).collect();
    assert!(!full.exists(), "a partial capture was left: {left:?}");
    assert!(left.iter().all(|n| !n.to_string_lossy().contains("partial")), "temporary folder left: {left:?}");

    // --force replaces the foreign folder with a complete capture.
    let mut args = vec!["capture", "--force", "--out", s(&foreign)];
    args.extend(tiny);
    let (code, err) = run(&args, None);
    assert_eq!(code, Some(0), "{err}");
    assert!(foreign.join("transforms_train.json").is_file() && !foreign.join("chapter1.tex").exists());
}

#[test]
fn render_generate_and_bench_reject_bad_files_and_outputs() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("plain-file");
    std::fs::write(&file, "x").unwrap();
    let ply = dir.path().join("scene.ply");
    let cloud = avatarback::splat::bench::head_scene(200, 1);
    avatarback::splat::ply::write_ply(&ply, &cloud).unwrap();
    let cam = dir.path().join("cam.json");
    std::fs::write(
        &cam,
        r#"{"w": 64, "h": 48, "fl_x": 60, "fl_y": 60, "cx": 32, "cy": 24,
            "transform_matrix": [[1,0,0,0],[0,-1,0,0],[0,0,-1,1.2],[0,0,0,1]]}"#,
    )
    .unwrap();
    let unwritable = file.join("out.png");
    rejects(
        "render to an unwritable path",
        &["render", "--ply", s(&ply), "--camera", s(&cam), "--out", s(&unwritable)],
        None,
        "plain-file",
        "",
    );
    let out = dir.path().join("full.png");
    rejects(
        "render on a full disk",
        &["render", "--ply", s(&ply), "--camera", s(&cam), "--out", s(&out), "--raw", s(&dir.path().join("r.st"))],
        Some(8),
        "r.st",
        "too large",
    );
    assert!(!dir.path().join("r.st").exists(), "a partial raw file was left");
    assert!(files_under(dir.path()).iter().all(|p| !s(p).contains(".tmp-")), "temporary files left");

    let junk = dir.path().join("junk.safetensors");
    std::fs::write(&junk, b"definitely not safetensors").unwrap();
    rejects("generate with junk weights", &["generate", "--prior", s(&junk)], None, "junk.safetensors", "");
    let tiny = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/panohead/tiny_a.safetensors");
    rejects(
        "generate into a file",
        &["generate", "--prior", tiny, "--yaws", "0", "--out", s(&file)],
        None,
        "plain-file",
        "",
    );

    let bad_ply = dir.path().join("bad.ply");
    std::fs::write(&bad_ply, b"ply\nformat ascii 1.0\nelement vertex 3\nend_header\n").unwrap();
    rejects("bench with a bad PLY", &["bench", "render", "--ply", s(&bad_ply), "--runs", "1"], None, "bad.ply", "");
    rejects(
        "bench to an unwritable JSON",
        &["bench", "render", "--ply", s(&ply), "--runs", "1", "--json", s(&file.join("b.json"))],
        None,
        "plain-file",
        "",
    );
}

#[test]
fn invert_and_train_prior_reject_bad_views_priors_and_configs() {
    let dir = tempfile::tempdir().unwrap();
    let tiny = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/panohead/tiny_a.safetensors");
    let img = image::RgbImage::from_pixel(20, 16, image::Rgb([200, 120, 90]));
    img.save(dir.path().join("a.png")).unwrap();
    let label: Vec<f32> = avatarback::prior::camera::sampler_label(0.0, 0.0, glam::Vec3::ZERO, 2.7).to_vec();
    let views = |name: &str, body: serde_json::Value| {
        let p = dir.path().join(name);
        std::fs::write(&p, body.to_string()).unwrap();
        p
    };
    let short = views("short.json", serde_json::json!({ "labels": [["a.png", &label[..24]]] }));
    let nan = views(
        "nan.json",
        serde_json::json!({ "labels": [["a.png", label.iter().enumerate().map(|(i, v)| if i == 3 { serde_json::Value::Null } else { serde_json::json!(v) }).collect::<Vec<_>>()]] }),
    );
    let missing = views("missing.json", serde_json::json!({ "labels": [["absent.png", label]] }));
    let not_json = dir.path().join("broken.json");
    std::fs::write(&not_json, "{\"labels\": [").unwrap();
    let out = dir.path().join("inv");
    let invert = |views: &Path| {
        vec![
            "invert".to_string(),
            "--quiet".into(),
            "--prior".into(),
            tiny.into(),
            "--views".into(),
            s(views).into(),
            "--out".into(),
            s(&out).into(),
            "--latent-steps".into(),
            "1".into(),
            "--weight-steps".into(),
            "0".into(),
        ]
    };
    let cases: [(&Path, &str, &str); 4] = [
        (&short, "short.json", "24 values, expected 25"),
        (&nan, "nan.json", "non-finite"),
        (&missing, "absent.png", "cannot read"),
        (&not_json, "broken.json", "not JSON"),
    ];
    for (path, names, says) in cases {
        let args = invert(path);
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        rejects(names, &args, None, names, says);
        assert!(!out.exists(), "{names}: an output folder was left behind");
    }
    // A prior of the wrong architecture (the LPIPS weights) and one with a non-finite weight.
    let wrong = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/lpips_random/alex.safetensors");
    let good = views("good.json", serde_json::json!({ "labels": [["a.png", label]] }));
    let mut args = invert(&good);
    args[3] = wrong.into();
    let args_ref: Vec<&str> = args.iter().map(String::as_str).collect();
    rejects("wrong architecture", &args_ref, None, "alex.safetensors", "tensor");
    let mut weights = avatarback::prior::weights::WeightMap::load(Path::new(tiny)).unwrap();
    weights.tensors.get_mut("decoder.net.0.bias").unwrap().data[0] = f32::NAN;
    let nan_prior = dir.path().join("nan_prior.safetensors");
    weights.save(&nan_prior).unwrap();
    args[3] = s(&nan_prior).into();
    let args_ref: Vec<&str> = args.iter().map(String::as_str).collect();
    rejects("non-finite weight", &args_ref, None, "nan_prior.safetensors", "non-finite");
    assert!(!out.exists());

    let cfg = dir.path().join("prior.toml");
    std::fs::write(&cfg, "name = \"p\"\nstepz = 3\n").unwrap();
    let runs = dir.path().join("runs");
    rejects(
        "unknown field",
        &["train-prior", "--quiet", "--config", s(&cfg), "--out", s(&runs)],
        None,
        "prior.toml",
        "stepz",
    );
    std::fs::write(&cfg, "name = \"p\"\n[population]\nsplit = \"held_out\"\n").unwrap();
    rejects(
        "held-out seeds",
        &["train-prior", "--quiet", "--config", s(&cfg), "--out", s(&runs)],
        None,
        "prior.toml",
        "training seeds",
    );
    assert!(files_under(&runs).is_empty(), "a run folder was left behind: {:?}", files_under(&runs));

    // eval-prior: a malformed --run, and a folder that is no finished run.
    let eval_out = dir.path().join("eval");
    let eval = |extra: &[&str]| {
        let mut a = vec!["eval-prior", "--prior", tiny, "--subjects", "1", "--out", s(&eval_out)];
        a.extend_from_slice(extra);
        a.into_iter().map(String::from).collect::<Vec<_>>()
    };
    let empty_run = format!("1000000={}", s(dir.path()));
    let cases: [(Vec<String>, &str, &str); 3] = [
        (eval(&["--run", "1000000"]), "--run", "SEED=RUN_DIR"),
        (eval(&["--run", "x=runs/a"]), "--run", "not a number"),
        (eval(&["--run", &empty_run]), "--run", "not a finished AvatarBack run"),
    ];
    for (args, names, says) in cases {
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        rejects(names, &args, None, names, says);
        assert!(!eval_out.exists(), "{names}: an output folder was left behind");
    }
}

#[test]
fn fit_checks_the_prior_and_refiner_files_before_anything_runs() {
    let dir = tempfile::tempdir().unwrap();
    let runs = dir.path().join("runs");
    let tiny = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/panohead/tiny_a.safetensors");
    let mut weights = avatarback::prior::weights::WeightMap::load(Path::new(tiny)).unwrap();
    weights.tensors.get_mut("decoder.net.2.bias").unwrap().data[1] = f32::INFINITY;
    let nan_prior = dir.path().join("inf_prior.safetensors");
    weights.save(&nan_prior).unwrap();
    let wrong = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/lpips_random/alex.safetensors"));
    let config = |prior: &Path, refiner: Option<&Path>| {
        let mut cfg = avatarback::avatar::FitConfig::demo();
        cfg.stages = ["reconstruct", "ssg", "synthesize", "refine"].map(String::from).to_vec();
        cfg.avatarback.prior = prior.to_path_buf();
        cfg.avatarback.refiner = refiner.map(Path::to_path_buf);
        let p = dir.path().join("ab.toml");
        std::fs::write(&p, cfg.to_toml()).unwrap();
        p
    };
    let absent = dir.path().join("absent.safetensors");
    let cases: [(PathBuf, Option<&Path>, &str, &str); 4] = [
        (absent.clone(), None, "absent.safetensors", "cannot read"),
        (wrong.clone(), None, "alex.safetensors", "tensor"),
        (nan_prior.clone(), None, "inf_prior.safetensors", "non-finite"),
        (PathBuf::from(tiny), Some(Path::new(tiny)), "tiny_a.safetensors", ""),
    ];
    for (prior, refiner, names, says) in cases {
        let cfg = config(&prior, refiner);
        rejects(
            names,
            &["fit", "--quiet", "--data", s(dataset()), "--config", s(&cfg), "--out", s(&runs)],
            None,
            names,
            says,
        );
        assert!(files_under(&runs).is_empty(), "{names}: a run folder was left behind");
    }
}
