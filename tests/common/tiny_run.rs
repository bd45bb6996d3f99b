//! A tiny AvatarBack run shared by the tests that need one: a procedural capture of two timesteps at 8 % size,
//! and a config running every AvatarBack stage for a few iterations with the tiny PanoHead fixture as the prior
//! (a random generator: these runs check plumbing, cameras, files and resume, not quality).

use std::path::{Path, PathBuf};

use avatarback::avatar::FitConfig;
use avatarback::data::capture::{make_procedural_subject, CaptureConfig};

/// Makes the tiny capture in `<root>/capture`.
pub fn capture(root: &Path) -> PathBuf {
    let dir = root.join("capture");
    let cfg = CaptureConfig {
        scale: 0.08,
        timesteps: 2,
        test_timesteps: 1,
        back_views: 2,
        supersample: 1,
        ..CaptureConfig::small(5)
    };
    make_procedural_subject(&cfg, &dir).expect("capture");
    dir
}

/// The tiny AvatarBack config (name `ab`).
pub fn config() -> FitConfig {
    let mut cfg = FitConfig::demo();
    cfg.name = "ab".into();
    cfg.stages = ["reconstruct", "ssg", "synthesize", "refine"].map(String::from).to_vec();
    let t = &mut cfg.train;
    t.iterations = 30;
    t.position_lr_max_steps = 30;
    t.densify_from_iter = 100_000;
    t.sh_increase_interval = 10;
    cfg.checkpoint.interval = 5;
    cfg.eval.interval = 0;
    cfg.eval.turntable_frames = 2;
    cfg.eval.turntable_resolution = 16;
    let ab = &mut cfg.avatarback;
    ab.prior = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/panohead/tiny_a.safetensors"));
    ab.refiner = Some(PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/models/refiner/refiner.safetensors")));
    ab.ssg.real_views = 2;
    ab.ssg.hybrid_azimuths = vec![80.0];
    ab.ssg.invert.w_avg_samples = 64;
    ab.ssg.invert.latent.steps = 3;
    ab.ssg.invert.weights.steps = 2;
    ab.synthesize.azimuth_step = 90.0;
    ab.refine.iterations = 12;
    cfg
}
