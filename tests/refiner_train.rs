//! The built-in refiner's training (`avatarback::ssg::gcfsr::train`): a step lowers the loss on a tiny batch, a
//! stopped-and-resumed run ends byte-identical to an uninterrupted one (and really resumed), the quick config runs
//! end to end through the binary and its refiner loads with GCFSR's loader, the held-out seeds are refused, and bad
//! configs and files are one line with exit code 2.

use std::path::{Path, PathBuf};
use std::process::Command;

use avatarback::data::population::{PopulationImages, SeedSplit};
use avatarback::ssg::gcfsr::train::batch::batch_of_step;
use avatarback::ssg::gcfsr::train::eval::{evaluate, heldout_spec};
use avatarback::ssg::gcfsr::train::state::named_adam;
use avatarback::ssg::gcfsr::train::step::train_step;
use avatarback::ssg::gcfsr::train::{parse_config, train_refiner, TrainRefinerConfig, TrainRefinerOptions};
use avatarback::ssg::gcfsr::{Gcfsr, GcfsrKind};
use burn::prelude::*;

const BIN: &str = env!("CARGO_BIN_EXE_avatarback");
const QUICK: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/refiner_quick.toml");

fn quick_config() -> TrainRefinerConfig {
    let text = std::fs::read_to_string(QUICK).unwrap();
    parse_config(&text, Path::new(QUICK)).expect("configs/refiner_quick.toml parses")
}

fn scratch(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("refiner-train-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn options(dir: &Path, resume: bool, stop_at: Option<u64>) -> TrainRefinerOptions {
    TrainRefinerOptions { run_dir: dir.to_path_buf(), resume, progress: false, device: Device::flex(), stop_at }
}

#[test]
fn a_train_step_lowers_the_loss_on_a_tiny_batch() {
    let mut cfg = quick_config();
    cfg.population.subjects = 2;
    cfg.population.views.views_per_subject = 2;
    cfg.steps = 25;
    let images = PopulationImages::render(&cfg.population, &|| {}).unwrap();
    let device = Device::flex().autodiff();
    let batch = batch_of_step(&images, &cfg.degradation, cfg.seed, 1, cfg.batch_size, &device);
    let mut g = Gcfsr::random(&cfg.gcfsr_config(), cfg.seed, &device).unwrap();
    let mut adam = named_adam(&g, cfg.optim.betas);
    let mut losses = Vec::new();
    for step in 1..=cfg.steps {
        let (next, l) = train_step(g, &mut adam, &cfg, step, &batch).unwrap();
        g = next;
        losses.push(l.total);
    }
    let (first, last) = (losses[0], *losses.last().unwrap());
    assert!(last < 0.8 * first, "loss {first:.4} -> {last:.4}: {losses:?}");
    assert!(losses.windows(2).all(|w| w[1] < w[0]), "the loss falls at every step: {losses:?}");
    // Adam's moments are keyed by GCFSR's names, every parameter's.
    let state = adam.export();
    assert_eq!(state.step, cfg.steps as i32);
    let names: Vec<String> = g.named_params().into_iter().map(|p| p.name).collect();
    assert_eq!(state.moments.keys().cloned().collect::<Vec<_>>(), {
        let mut sorted = names.clone();
        sorted.sort();
        sorted
    });
}

#[test]
fn a_stopped_and_resumed_run_ends_byte_identical_to_an_uninterrupted_one() {
    let cfg = quick_config();
    assert_eq!((cfg.steps, cfg.checkpoint_every), (12, 4));
    let straight = scratch("straight");
    let full = train_refiner(&cfg, &options(&straight, false, None)).unwrap();
    assert_eq!((full.resumed_from_step, full.steps_this_session, full.steps), (0, 12, 12));

    let parts = scratch("parts");
    let first = train_refiner(&cfg, &options(&parts, false, Some(7))).unwrap();
    assert_eq!((first.steps, first.steps_this_session), (7, 7));
    assert!(first.refiner.is_none() && first.eval.is_none(), "a stopped run writes no final refiner");
    // The stop left a checkpoint at 7 (the last step run, between the periodic ones at 4 and 8).
    let second = train_refiner(&cfg, &options(&parts, true, None)).unwrap();
    assert_eq!((second.resumed_from_step, second.steps_this_session, second.steps), (7, 5, 12));
    for file in ["refiner.safetensors", "curve.png", "samples/final.png", "eval.json"] {
        let a = std::fs::read(straight.join(file)).unwrap();
        let b = std::fs::read(parts.join(file)).unwrap();
        assert!(a == b, "{file} differs between the uninterrupted and the resumed run");
    }
    assert_eq!(full.eval, second.eval);
    // A changed configuration is not resumed, and a used folder is not overwritten.
    let mut other = cfg.clone();
    other.seed = 9;
    let err = train_refiner(&other, &options(&parts, true, None)).unwrap_err();
    assert!(format!("{err:#}").contains("differs"), "{err:#}");
    let err = train_refiner(&cfg, &options(&parts, false, None)).unwrap_err();
    assert!(format!("{err:#}").contains("--resume"), "{err:#}");
}

#[test]
fn training_refuses_the_held_out_seeds_and_evaluation_the_training_seeds() {
    let mut cfg = quick_config();
    cfg.population.split = SeedSplit::HeldOut;
    let dir = scratch("held-out");
    let err = train_refiner(&cfg, &options(&dir, false, None)).unwrap_err();
    assert!(format!("{err:#}").contains("training seeds"), "{err:#}");
    assert!(!dir.exists(), "nothing rendered or written for a refused run");

    let cfg = quick_config();
    let spec = avatarback::data::population::PopulationSpec {
        subjects: 1,
        views: avatarback::data::population::ViewSpec { views_per_subject: 1, ..Default::default() },
        ..cfg.population.clone()
    };
    let train_images = PopulationImages::render(&spec, &|| {}).unwrap();
    let g = Gcfsr::random(&cfg.gcfsr_config(), 0, &Device::flex()).unwrap();
    let err = evaluate(&g, &cfg.degradation, &train_images, 0, &Device::flex()).unwrap_err();
    assert!(format!("{err:#}").contains("held-out seeds only"), "{err:#}");
    let heldout = PopulationImages::render(&heldout_spec(&spec, 1, 1), &|| {}).unwrap();
    let scores = evaluate(&g, &cfg.degradation, &heldout, 0, &Device::flex()).unwrap();
    assert_eq!(scores.seeds, vec![SeedSplit::HeldOut.seed(0)]);
    assert!(scores.bicubic.psnr > scores.input.psnr, "bicubic beats repeated pixels: {scores:?}");
}

fn run(args: &[&str]) -> (Option<i32>, String, String) {
    let out = Command::new(BIN).args(args).output().unwrap();
    let text = |b: &[u8]| String::from_utf8_lossy(b).into_owned();
    (out.status.code(), text(&out.stdout), text(&out.stderr))
}

#[test]
fn the_quick_config_runs_end_to_end_through_the_binary() {
    let out = scratch("binary");
    let (code, stdout, stderr) = run(&["train-refiner", "--config", QUICK, "--out", out.to_str().unwrap(), "--quiet"]);
    assert_eq!(code, Some(0), "{stderr}");
    assert!(stderr.contains("held-out evaluation") && stderr.contains("bicubic"), "{stderr}");
    let summary: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    assert_eq!(summary["steps"], 12);
    let path = out.join("refiner-quick/refiner.safetensors");
    for file in ["curve.png", "samples/final.png", "eval.json", "config.toml"] {
        assert!(out.join("refiner-quick").join(file).is_file(), "{file}");
    }
    // GCFSR's own loader reads it: the controllable kind at the configured size.
    let g = Gcfsr::load(&path, &Device::flex()).unwrap();
    let cfg = quick_config();
    assert_eq!(g.config, cfg.gcfsr_config());
    assert_eq!((g.config.kind, g.config.out_size), (GcfsrKind::Controllable, 32));
    let meta = avatarback::prior::weights::WeightMap::load(&path).unwrap().metadata;
    let recipe: serde_json::Value = serde_json::from_str(&meta["degradation"]).unwrap();
    assert_eq!(recipe["scale"], 2.0);
    // eval-refiner repeats the training run's own evaluation from the file alone.
    let (code, stdout, stderr) =
        run(&["eval-refiner", "--refiner", path.to_str().unwrap(), "--subjects", "2", "--views", "2"]);
    assert_eq!(code, Some(0), "{stderr}");
    let eval: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    assert_eq!(eval, summary["eval"]);
    assert_eq!(eval["seeds"][0], SeedSplit::HeldOut.seed(0));
    // --clean drops the blur and the noise: the same images, degraded less.
    let args = ["eval-refiner", "--refiner", path.to_str().unwrap(), "--subjects", "2", "--views", "2", "--clean"];
    let (code, stdout, stderr) = run(&args);
    assert_eq!(code, Some(0), "{stderr}");
    let clean: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    assert_eq!(clean["images"], 4);
    assert_ne!(clean["bicubic"], eval["bicubic"]);
}

/// Asserts the bad-input contract: exit 2, one line on stderr naming `names` and saying `says`, no panic.
fn rejects(what: &str, args: &[&str], names: &str, says: &str) {
    let (code, _, err) = run(args);
    assert_eq!(code, Some(2), "{what}: exit code {code:?}, stderr {err}");
    assert!(!err.contains("panicked"), "{what}: panic: {err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{what}: not one line:\n{err}");
    assert!(err.starts_with("error: "), "{what}: {err}");
    assert!(err.contains(names), "{what}: `{err}` does not name `{names}`");
    assert!(err.to_lowercase().contains(&says.to_lowercase()), "{what}: `{err}` does not say `{says}`");
}

#[test]
fn bad_configs_and_files_are_one_line_with_exit_code_2() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("runs");
    let quick = std::fs::read_to_string(QUICK).unwrap();
    let write = |name: &str, text: &str| {
        let p = dir.path().join(name);
        std::fs::write(&p, text).unwrap();
        p
    };
    let unknown = write("unknown.toml", &quick.replace("[loss]\n", "[loss]\nperceptual = 1.0\n"));
    let held_out = write("held_out.toml", &quick.replace("split = \"train\"", "split = \"held_out\""));
    let widths = write("widths.toml", &quick.replace("widths = [8, 8, 8, 4]", "widths = [8, 8]"));
    let scale = write("scale.toml", &quick.replace("scale = 2.0", "scale = 3.0"));
    let cases: [(&Path, &str, &str); 4] = [
        (&unknown, "unknown.toml", "unknown field `perceptual`"),
        (&held_out, "held_out.toml", "training seeds"),
        (&widths, "widths.toml", "model.widths"),
        (&scale, "scale.toml", "degradation.scale"),
    ];
    for (path, names, says) in cases {
        let args = ["train-refiner", "--config", path.to_str().unwrap(), "--out", out.to_str().unwrap(), "--quiet"];
        rejects(names, &args, names, says);
    }
    assert!(!out.exists(), "a refused config leaves nothing behind");
    // A GCFSR file without the refiner's recipe is not a refiner.
    let fixture = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/gcfsr/tiny.safetensors");
    rejects("fixture", &["eval-refiner", "--refiner", fixture], "tiny.safetensors", "not a refiner");
    let missing = dir.path().join("missing.safetensors");
    rejects("missing", &["eval-refiner", "--refiner", missing.to_str().unwrap()], "missing.safetensors", "");
}
