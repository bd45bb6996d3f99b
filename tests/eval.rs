//! `avatarback eval` on a tiny AvatarBack run: the scores it computes from the avatars it reads back agree with
//! the ones `fit` computed on the avatars in memory (so the re-imported avatar is posed exactly, held-out
//! timesteps included), the report has its tables and figures and loads in a real headless browser, and bad input
//! is one line with exit code 2 and no output folder.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::tiny_run::{capture, config};

const BIN: &str = env!("CARGO_BIN_EXE_avatarback");

/// A finished tiny AvatarBack run and its dataset.
fn tiny_run(root: &Path) -> (PathBuf, PathBuf) {
    let data = capture(root);
    let cfg_path = root.join("ab.toml");
    std::fs::write(&cfg_path, config().to_toml()).unwrap();
    let out = Command::new(BIN)
        .args(["fit", "--quiet", "--config"])
        .arg(&cfg_path)
        .arg("--data")
        .arg(&data)
        .arg("--out")
        .arg(root.join("runs"))
        .env_remove(avatarback::failpoint::KILL_AT_VAR)
        .output()
        .unwrap();
    assert!(out.status.success(), "fit: {}", String::from_utf8_lossy(&out.stderr));
    (root.join("runs/ab"), data)
}

fn eval(args: &[&std::ffi::OsStr]) -> std::process::Output {
    Command::new(BIN).arg("eval").arg("--quiet").args(args).output().unwrap()
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))).unwrap()
}

#[test]
fn eval_reproduces_fits_scores_and_writes_a_report_a_browser_loads() {
    let dir = tempfile::tempdir().unwrap();
    let (run, data) = tiny_run(dir.path());
    let out = eval(&["--run".as_ref(), run.as_os_str()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let m = json(&run.join("eval/metrics.json"));
    let variants = m["variants"].as_array().unwrap();
    assert_eq!(variants.iter().map(|v| v["key"].as_str().unwrap()).collect::<Vec<_>>(), ["baseline", "avatarback"]);
    for (v, fit_metrics) in variants.iter().zip(["baseline/metrics.json", "metrics.json"]) {
        let fit = json(&run.join(fit_metrics));
        for split in ["val", "test", "back"] {
            let ours = &v[split]["mean"]["unmasked"];
            let theirs = &fit[split];
            for (a, b) in [("psnr_mean_of_channels", "psnr"), ("ssim", "ssim")] {
                let (x, y) = (ours[a].as_f64().unwrap(), theirs[b].as_f64().unwrap());
                assert!((x - y).abs() < 1e-6, "{} {split} {a}: eval {x} vs fit {y}", v["key"]);
            }
            assert_eq!(v[split]["images"], fit[split]["images"], "{split}");
            let masked = v[split]["mean"]["masked"]["psnr_mean_of_channels"].as_f64().unwrap();
            assert!(masked.is_finite() && masked != ours["psnr_mean_of_channels"].as_f64().unwrap());
        }
        let whole = v["back"]["mean"]["unmasked"]["psnr_whole_image"].as_f64().unwrap();
        assert!(whole <= v["back"]["mean"]["unmasked"]["psnr_mean_of_channels"].as_f64().unwrap() + 1e-9);
    }
    assert_eq!(m["distribution"]["features"], "none", "no weights given: no distribution metric may be reported");
    for f in ["report.md", "report.html", "comparison.png", "back_psnr.svg"] {
        assert!(run.join("eval").join(f).is_file(), "missing {f}");
    }
    let md = std::fs::read_to_string(run.join("eval/report.md")).unwrap();
    assert!(md.contains("| AvatarBack |") && md.contains("Back of the head"), "{md}");
    report_loads_in_a_browser(&run.join("eval"));
    a_gaussian_avatars_export_scores_like_the_run(&run, &data, &m);
    judge_answers_survive_a_second_eval_and_enter_the_report(&run);
}

/// The final avatar exported as a GaussianAvatars folder and evaluated as an avatar made elsewhere (`--ply DIR
/// --data`) is posed per timestep from its `flame_param.npz` and scores as the run's own avatar does.
fn a_gaussian_avatars_export_scores_like_the_run(run: &Path, data: &Path, run_metrics: &serde_json::Value) {
    let ga = run.parent().unwrap().join("ga_export");
    let export = Command::new(BIN)
        .args(["export", "--format", "gaussian-avatars", "--run"])
        .arg(run)
        .arg("--out")
        .arg(&ga)
        .output()
        .unwrap();
    assert!(export.status.success(), "{}", String::from_utf8_lossy(&export.stderr));
    let out = run.parent().unwrap().join("ga_eval");
    let e = eval(&[
        "--ply".as_ref(),
        ga.as_os_str(),
        "--data".as_ref(),
        data.as_os_str(),
        "--out".as_ref(),
        out.as_os_str(),
    ]);
    assert!(e.status.success(), "{}", String::from_utf8_lossy(&e.stderr));
    let m = json(&out.join("metrics.json"));
    let external = &m["variants"][0];
    assert_eq!(external["key"], "external");
    let ours = run_metrics["variants"].as_array().unwrap().iter().find(|v| v["key"] == "avatarback").unwrap();
    for split in ["val", "test", "back"] {
        let (a, b) = (&external[split]["mean"]["unmasked"], &ours[split]["mean"]["unmasked"]);
        let (x, y) = (a["psnr_mean_of_channels"].as_f64().unwrap(), b["psnr_mean_of_channels"].as_f64().unwrap());
        assert!((x - y).abs() < 0.05, "{split}: export {x} dB vs run {y} dB");
    }
}

/// `--judge-packets` writes a packet per avatar; answers dropped into one by hand are kept when `eval` runs
/// again on the same renders, and their weighted score (hand-computed here) enters `metrics.json` and the report.
fn judge_answers_survive_a_second_eval_and_enter_the_report(run: &Path) {
    let args: Vec<&std::ffi::OsStr> = vec![
        "--run".as_ref(),
        run.as_os_str(),
        "--judge-packets".as_ref(),
        "--judge-resolution".as_ref(),
        "48".as_ref(),
    ];
    let first = eval(&args);
    assert!(first.status.success(), "{}", String::from_utf8_lossy(&first.stderr));
    let packet = run.join("eval/judge/avatarback");
    for f in ["front_ref.png", "view_135.png", "view_180.png", "view_225.png", "manifest.json", "request_180.json"] {
        assert!(packet.join(f).is_file(), "missing {f}");
        assert!(run.join("eval/judge/baseline").join(f).is_file(), "missing baseline {f}");
    }
    std::fs::create_dir_all(packet.join("responses")).unwrap();
    for (view, score) in [(135, 6), (180, 8), (225, 7)] {
        let answer = serde_json::json!({
            "view": view,
            "scores": {"clarity": score, "structural_integrity": score, "texture_quality": score,
                       "color_lighting": score, "overall": score},
            "rationale": "test"
        });
        let response = serde_json::json!({
            "model": "test-judge",
            "choices": [{"index": 0, "message": {"role": "assistant", "content": answer.to_string()},
                         "finish_reason": "stop"}]
        });
        std::fs::write(packet.join(format!("responses/r0_view{view}.json")), response.to_string()).unwrap();
    }
    let second = eval(&args);
    assert!(second.status.success(), "{}", String::from_utf8_lossy(&second.stderr));
    let m = json(&run.join("eval/metrics.json"));
    let entries = m["judge"].as_array().unwrap();
    let scored = entries.iter().find(|e| e["key"] == "avatarback").unwrap();
    // S = 0.5·8 + 0.25·6 + 0.25·7
    assert!((scored["score"]["overall"][0].as_f64().unwrap() - 7.25).abs() < 1e-12, "{scored}");
    assert!(scored["score"]["label"].as_str().unwrap().contains("test-judge"), "not named for the judge it is");
    assert!(entries.iter().find(|e| e["key"] == "baseline").unwrap()["score"].is_null());
    let md = std::fs::read_to_string(run.join("eval/report.md")).unwrap();
    assert!(md.contains("| Overall score ↑ | 7.250 |"), "{md}");
}

/// Opens a copy of `report.html` in headless chromium with a probe appended that, after the page loaded, writes
/// how many tables and images it found and how many images decoded; reads them from the DOM chromium dumps.
fn report_loads_in_a_browser(eval_dir: &Path) {
    let page = std::fs::read_to_string(eval_dir.join("report.html")).unwrap();
    let probe = "<script>window.addEventListener('load',()=>{const i=[...document.images];document.title=\
                 'probe tables='+document.querySelectorAll('table').length+' images='+i.length+' decoded='+\
                 i.filter(x=>x.complete&&x.naturalWidth>0).length+' svgs='+document.querySelectorAll('svg').length;});\
                 </script>";
    let probed = eval_dir.join("probe.html");
    std::fs::write(&probed, page.replace("</body>", &format!("{probe}</body>"))).unwrap();
    let browser = ["chromium", "chromium-browser", "google-chrome"]
        .into_iter()
        .find(|b| Command::new(b).arg("--version").output().is_ok_and(|o| o.status.success()))
        .expect("a headless browser (Debian: apt-get install chromium) to check the report");
    let out = Command::new(browser)
        .args(["--headless", "--no-sandbox", "--disable-gpu", "--allow-file-access-from-files", "--dump-dom"])
        .arg(format!("file://{}", probed.display()))
        .output()
        .unwrap();
    let dom = String::from_utf8_lossy(&out.stdout);
    let title = dom.split("<title>").nth(1).and_then(|t| t.split("</title>").next()).unwrap_or_default();
    let count = |key: &str| -> usize {
        title
            .split(&format!("{key}="))
            .nth(1)
            .and_then(|r| r.split(' ').next())
            .and_then(|n| n.parse().ok())
            .unwrap_or(0)
    };
    assert!(title.starts_with("probe"), "the page did not load: {}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(count("tables"), 3, "{title}");
    assert!(count("images") >= 2 && count("decoded") == count("images"), "{title}");
    assert!(count("svgs") >= 1, "{title}");
}

#[test]
fn bad_input_is_one_line_with_exit_code_2_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let out_dir = dir.path().join("out");
    let not_a_run = dir.path().join("empty");
    std::fs::create_dir_all(&not_a_run).unwrap();
    let missing_ply = dir.path().join("missing.ply");
    let not_lpips = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/inception/weights.safetensors");
    let (run, _) = tiny_run(dir.path());
    let cases: Vec<(Vec<&std::ffi::OsStr>, &str)> = vec![
        (vec!["--run".as_ref(), not_a_run.as_os_str(), "--out".as_ref(), out_dir.as_os_str()], "config.toml"),
        (vec!["--ply".as_ref(), missing_ply.as_os_str(), "--out".as_ref(), out_dir.as_os_str()], "--data"),
        (
            vec![
                "--run".as_ref(),
                run.as_os_str(),
                "--lpips".as_ref(),
                not_lpips.as_os_str(),
                "--out".as_ref(),
                out_dir.as_os_str(),
            ],
            "weights.safetensors",
        ),
        (
            vec![
                "--run".as_ref(),
                run.as_os_str(),
                "--inception".as_ref(),
                missing_ply.as_os_str(),
                "--out".as_ref(),
                out_dir.as_os_str(),
            ],
            "missing.ply",
        ),
    ];
    for (args, needle) in cases {
        let out = eval(&args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{err}");
        assert_eq!(err.trim().lines().count(), 1, "{err}");
        assert!(err.contains(needle), "{err}");
        assert!(!err.contains("panicked"), "{err}");
        assert!(!out_dir.exists(), "an output folder was written for bad input");
    }
}

/// With LPIPS-AlexNet weights and no Inception, the back's distribution metric is the named AlexNet substitute and
/// nothing is called FID; with the Inception weights it is FID/KID over 3 azimuths × 2 timesteps against the
/// capture's back views. The weights files' hashes are recorded as `sha256sum` computes them.
#[test]
fn distribution_metrics_are_named_for_the_features_they_use() {
    let dir = tempfile::tempdir().unwrap();
    let (run, _) = tiny_run(dir.path());
    let fixtures = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures");
    let alex = fixtures.join("lpips_random/alex.safetensors");
    let inception = fixtures.join("inception/weights.safetensors");
    let sha = |p: &Path| {
        let out = Command::new("sha256sum").arg(p).output().unwrap();
        String::from_utf8_lossy(&out.stdout).split_whitespace().next().unwrap().to_string()
    };

    let sub = dir.path().join("substitute");
    let out = eval(&[
        "--run".as_ref(),
        run.as_os_str(),
        "--lpips".as_ref(),
        alex.as_os_str(),
        "--out".as_ref(),
        sub.as_os_str(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let m = json(&sub.join("metrics.json"));
    assert_eq!(m["conventions"]["lpips"]["net"], "alex");
    assert_eq!(m["conventions"]["lpips"]["weights_sha256"].as_str().unwrap(), sha(&alex));
    assert_eq!(m["distribution"]["features"], "substitute_alexnet_conv5");
    for v in m["variants"].as_array().unwrap() {
        let lp = &v["val"]["mean"]["unmasked"]["lpips"];
        let (a, b) = (lp["neg1_1"].as_f64().unwrap(), lp["zero_one_quirk"].as_f64().unwrap());
        assert!(a >= 0.0 && b >= 0.0 && a != b, "{lp}");
        assert_eq!(v["distribution"]["fd_label"], "FD_AlexNet-conv5");
        assert!(v["distribution"]["fd"].as_f64().unwrap().is_finite());
    }
    let md = std::fs::read_to_string(sub.join("report.md")).unwrap();
    assert!(md.contains("FD_AlexNet-conv5 ↓") && !md.contains("| FID"), "{md}");

    let fid = dir.path().join("fid");
    let out = eval(&[
        "--run".as_ref(),
        run.as_os_str(),
        "--inception".as_ref(),
        inception.as_os_str(),
        "--back-step".as_ref(),
        "90".as_ref(),
        "--out".as_ref(),
        fid.as_os_str(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let m = json(&fid.join("metrics.json"));
    assert_eq!(m["distribution"]["features"], "fid_inception");
    assert_eq!(m["distribution"]["weights"][1].as_str().unwrap(), sha(&inception));
    let back_views = m["variants"][0]["back"]["images"].as_u64().unwrap();
    for v in m["variants"].as_array().unwrap() {
        let d = &v["distribution"];
        assert_eq!((d["fd_label"].as_str().unwrap(), d["kd_label"].as_str().unwrap()), ("FID", "KID"));
        assert_eq!(d["n_renders"], 3 * 2, "azimuths 90/180/270 at both timesteps");
        assert_eq!(d["n_reference"].as_u64().unwrap(), back_views);
        assert!(d["fd"].as_f64().unwrap() >= 0.0 && d["kd_full"].as_f64().unwrap().is_finite(), "{d}");
    }
}
