//! A small fitted run shared by the animation and export tests: a procedural capture of three timesteps at 10 %
//! size and a reconstruct-only fit of 45 iterations with densification (so faces carry several Gaussians) and SH
//! degree 1 (so exports at degree 3 must zero-pad). Made once per test process under the target's temporary
//! folder; folders older than an hour that earlier processes left are removed first.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use avatarback::avatar::FitConfig;
use avatarback::data::capture::{make_procedural_subject, CaptureConfig};
use avatarback::pipeline::{fit, FitOptions};
use burn::prelude::*;

/// Prefix of the folders this module makes.
const PREFIX: &str = "avatarback-small-fit-";

/// The shared folder of this process.
pub fn root() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let base = Path::new(env!("CARGO_TARGET_TMPDIR"));
        remove_stale(base);
        let dir = base.join(format!("{PREFIX}{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    })
}

/// A capture of `timesteps` timesteps of the procedural subject `seed` at `scale`, under [`root`].
pub fn capture(name: &str, seed: u64, scale: f32, timesteps: usize) -> PathBuf {
    let dir = root().join(name);
    let cfg = CaptureConfig {
        seed,
        scale,
        timesteps,
        test_timesteps: 1,
        back_views: 1,
        supersample: 1,
        ..CaptureConfig::default()
    };
    make_procedural_subject(&cfg, &dir).expect("capture");
    dir
}

/// The subject the run is fitted on (seed 3, 80×55 pixels, timesteps 0–1 train, 2 held out).
pub fn subject() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| capture("subject", 3, 0.1, 3))
}

/// The fitted run folder.
pub fn run() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let opts = FitOptions {
            data: Some(subject().to_path_buf()),
            config: config(),
            out: root().join("runs"),
            resume: None,
            head_model: None,
            init_from: None,
            device: Device::flex(),
            backend: avatarback::device::Backend::Cpu,
            progress: false,
            stop_at: None,
        };
        let summary = fit(&opts).expect("fit");
        assert!(summary.completed);
        summary.run_dir
    })
}

/// The fit's config: the demo recipe cut to 45 iterations.
fn config() -> FitConfig {
    let mut cfg = FitConfig::demo();
    cfg.name = "small".into();
    cfg.stages = vec!["reconstruct".into()];
    let t = &mut cfg.train;
    t.iterations = 45;
    t.position_lr_max_steps = 45;
    t.sh_degree = 1;
    t.sh_increase_interval = 15;
    t.densify_from_iter = 15;
    t.densification_interval = 10;
    t.densify_until_iter = 45;
    t.opacity_reset_interval = 100_000;
    // No visual-hull seeds: 45 iterations leave 3000 of them unconverged at opacity 0.1, a haze around the head
    // that blurs the per-timestep silhouettes the animation tests compare (tests/hull.rs covers the seeding).
    t.hull.points = 0;
    cfg.checkpoint.interval = 1000;
    cfg.eval.interval = 0;
    cfg.eval.turntable_frames = 1;
    cfg.eval.turntable_resolution = 16;
    cfg
}

fn remove_stale(base: &Path) {
    let hour = std::time::Duration::from_secs(3600);
    for entry in std::fs::read_dir(base).into_iter().flatten().flatten() {
        let stale = entry.metadata().and_then(|m| m.modified()).map(|t| t.elapsed().unwrap_or_default() > hour);
        if entry.file_name().to_string_lossy().starts_with(PREFIX) && stale.unwrap_or(false) {
            let _ = std::fs::remove_dir_all(entry.path());
        }
    }
}
