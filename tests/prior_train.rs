//! The built-in prior's training (`avatarback::prior::train`) and the inversion engine (`avatarback::ssg::invert`):
//! a step lowers the loss, a stopped-and-resumed run ends byte-identical to an uninterrupted one (and really
//! resumed), the exported generator loads back to the same generator, the held-out seeds are refused, and
//! inversion recovers a known latent.

use std::path::{Path, PathBuf};

use avatarback::data::population::{PopulationImages, PopulationSpec, SeedSplit};
use avatarback::prior::config::{NoiseMode, Sampling};
use avatarback::prior::generator::{Generator, SynthesisOptions};
use avatarback::prior::train::{train_prior, TrainPriorConfig, TrainPriorOptions};
use avatarback::ssg::invert::views::InversionView;
use avatarback::ssg::invert::{invert, InvertConfig, LatentSpace};
use burn::prelude::*;

fn quick_config() -> TrainPriorConfig {
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/configs/prior_quick.toml")).unwrap();
    toml::from_str(&text).expect("configs/prior_quick.toml parses")
}

fn scratch(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("prior-train-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn options(dir: &Path, resume: bool, stop_at: Option<u64>) -> TrainPriorOptions {
    TrainPriorOptions { run_dir: dir.to_path_buf(), resume, progress: false, device: Device::flex(), stop_at }
}

#[test]
fn a_stopped_and_resumed_run_ends_byte_identical_to_an_uninterrupted_one() {
    let mut cfg = quick_config();
    cfg.steps = 24;
    cfg.checkpoint_every = 8;
    let straight = scratch("straight");
    let full = train_prior(&cfg, &options(&straight, false, None)).unwrap();
    assert_eq!((full.resumed_from_step, full.steps_this_session), (0, 24));

    let parts = scratch("parts");
    let first = train_prior(&cfg, &options(&parts, false, Some(13))).unwrap();
    assert_eq!((first.steps, first.steps_this_session), (13, 13));
    assert!(first.generator.is_none(), "a stopped run writes no final generator");
    // A snapshot of the stopped run is a loadable generator with the checkpoint's weights.
    let snap = parts.join("snapshot.safetensors");
    assert_eq!(avatarback::prior::train::snapshot(&parts, &snap, &Device::flex()).unwrap(), 13);
    let g = Generator::load(&snap, &Device::flex()).unwrap();
    assert_eq!(g.arch, cfg.shape.architecture());
    std::fs::remove_file(&snap).unwrap();
    // The stop left a checkpoint at 13 (the last step run), which the resume must load and continue from.
    let second = train_prior(&cfg, &options(&parts, true, None)).unwrap();
    assert_eq!((second.resumed_from_step, second.steps_this_session), (13, 11));
    for file in ["generator.safetensors", "codes.safetensors", "curve.png", "samples/final.png"] {
        let a = std::fs::read(straight.join(file)).unwrap();
        let b = std::fs::read(parts.join(file)).unwrap();
        assert!(a == b, "{file} differs between the uninterrupted and the resumed run");
    }
    // A changed configuration is not resumed.
    let mut other = cfg.clone();
    other.seed = 9;
    let err = train_prior(&other, &options(&parts, true, None)).unwrap_err();
    assert!(format!("{err:#}").contains("differs"), "{err:#}");
    // A used folder is not overwritten.
    let err = train_prior(&cfg, &options(&parts, false, None)).unwrap_err();
    assert!(format!("{err:#}").contains("--resume"), "{err:#}");
}

#[test]
fn training_lowers_the_loss_and_the_exported_generator_loads_back_to_the_same_generator() {
    let mut cfg = quick_config();
    cfg.steps = 60;
    let dir = scratch("loss");
    let summary = train_prior(&cfg, &options(&dir, false, None)).unwrap();
    let checkpoint = avatarback::avatar::checkpoint::load_latest(&dir.join("checkpoints")).checkpoint.unwrap();
    let history: avatarback::prior::train::state::RunHistory =
        serde_json::from_value(checkpoint.state["history"].clone()).unwrap();
    let mean =
        |r: std::ops::Range<usize>| history.curve[r.clone()].iter().map(|(_, l)| l.total).sum::<f64>() / r.len() as f64;
    let (early, late) = (mean(0..10), mean(50..60));
    assert!(late < 0.8 * early, "loss {early:.4} -> {late:.4}");

    // The file loads through the same path as converted PanoHead weights and renders exactly what training had.
    let path = summary.generator.unwrap();
    let device = Device::flex();
    let g = Generator::load(&path, &device).unwrap();
    let again = Generator::load(&path, &device).unwrap();
    assert_eq!(g.arch, cfg.shape.architecture());
    assert_eq!(g.settings, cfg.shape.settings());
    let z = Tensor::<2>::random([1, g.arch.z_dim], burn::tensor::Distribution::Normal(0.0, 1.0), &device);
    let c = Tensor::<2>::from_data(
        TensorData::new(avatarback::prior::camera::sampler_label(1.0, 0.0, glam::Vec3::ZERO, 2.7).to_vec(), [1, 25]),
        &device,
    );
    let opts = SynthesisOptions { noise: NoiseMode::Const, sampling: Sampling::Deterministic, ..Default::default() };
    let ws = g.mapping(z, c.clone(), 1.0, None);
    let a = g.synthesis(ws.clone(), c.clone(), &opts).image.try_into_vec_as::<f32>().unwrap();
    let b = again.synthesis(ws, c, &opts).image.try_into_vec_as::<f32>().unwrap();
    assert!(a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()));
    // The export round-trips every tensor bit for bit.
    let exported = g.export_weights();
    let file = avatarback::prior::weights::WeightMap::load(&path).unwrap();
    assert_eq!(exported.tensors.len(), file.tensors.len());
    for (name, t) in &file.tensors {
        let e = &exported.tensors[name];
        assert!(e.data.iter().zip(&t.data).all(|(x, y)| x.to_bits() == y.to_bits()), "{name}");
    }
}

#[test]
fn training_refuses_the_held_out_seeds() {
    let mut cfg = quick_config();
    cfg.population.split = SeedSplit::HeldOut;
    let err = train_prior(&cfg, &options(&scratch("held-out"), false, None)).unwrap_err();
    assert!(format!("{err:#}").contains("training seeds"), "{err:#}");
}

#[test]
fn the_population_cache_is_reused_only_for_the_same_spec() {
    let spec = PopulationSpec {
        subjects: 2,
        resolution: 16,
        supersample: 1,
        views: avatarback::data::population::ViewSpec { views_per_subject: 3, ..Default::default() },
        ..PopulationSpec::default()
    };
    let dir = scratch("cache");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("population.safetensors");
    let first = PopulationImages::cached(&path, &spec, &|| {}).unwrap();
    assert!(first.render_seconds > 0.0);
    let again = PopulationImages::cached(&path, &spec, &|| {}).unwrap();
    assert_eq!(again.render_seconds, 0.0, "same spec: read from the cache");
    assert_eq!((again.rgb, again.alpha, again.labels), (first.rgb.clone(), first.alpha.clone(), first.labels.clone()));
    let other = PopulationSpec { first: 5, ..spec };
    let third = PopulationImages::cached(&path, &other, &|| {}).unwrap();
    assert!(third.render_seconds > 0.0, "another spec is rendered afresh");
    assert_ne!(third.rgb, first.rgb);
}

#[test]
fn inversion_recovers_a_known_latent() {
    // PanoHead's own tiny architecture with random weights: every part of the generator responds to w.
    let path = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/panohead/tiny_a.safetensors"));
    let g = Generator::load(path, &Device::flex().autodiff()).unwrap();
    let device = g.mapping.w_avg.device();
    // The target: the generator's own views of a latent away from w_avg.
    let stats = avatarback::ssg::invert::engine::latent_statistics(&g, 500, 1);
    let w_avg = Tensor::<1>::from_data(TensorData::new(stats.w_avg.clone(), [g.arch.w_dim]), &device);
    let z: Vec<f32> = {
        use rand::SeedableRng;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        (0..g.arch.z_dim).map(|_| avatarback::prior::weights::gaussian(&mut rng)).collect()
    };
    let z = Tensor::<2>::from_data(TensorData::new(z, [1, g.arch.z_dim]), &device);
    // Half-way from w_avg to a mapped sample: a head the prior finds typical, far enough to be told apart.
    let w_sample = g.mapping(z, Tensor::zeros([1, 25], &device), 1.0, None).detach();
    let centre = w_avg.clone().reshape([1, 1, g.arch.w_dim]);
    let w_true = (centre.clone() + (w_sample - centre).mul_scalar(0.5)).detach();
    let yaws = [0.0f32, 1.2, -1.2, std::f32::consts::PI];
    let views: Vec<InversionView> = yaws
        .iter()
        .map(|&yaw| {
            let label = avatarback::prior::camera::sampler_label(yaw, 0.0, glam::Vec3::ZERO, 2.7);
            let c = Tensor::<2>::from_data(TensorData::new(label.to_vec(), [1, 25]), &device);
            let out = avatarback::ssg::invert::engine::render_views(&g, w_true.clone(), c);
            let r = out.image.dims()[3];
            InversionView {
                name: format!("yaw {yaw}"),
                resolution: r,
                image: out.image.detach().try_into_vec_as::<f32>().unwrap(),
                mask: None,
                label,
            }
        })
        .collect();
    let cfg = InvertConfig {
        space: LatentSpace::W,
        w_avg_samples: 500,
        w_avg_seed: 1,
        views_per_step: 2,
        latent: avatarback::ssg::invert::config::LatentStage { steps: 160, lr: 0.05, ..Default::default() },
        weights: avatarback::ssg::invert::config::WeightStage { steps: 0, lr: 3e-4 },
        loss: avatarback::ssg::invert::config::InversionLoss { w_reg: 0.0, ..Default::default() },
        // The views were rendered from their labels as given, so no camera self-adaptation.
        camera_adaptation: false,
        ..InvertConfig::default()
    };
    let inv = invert(g, &views, &cfg, &mut |_| {}).unwrap();
    // Judged on views the inversion never saw: renders of the found latent against renders of the known one.
    let g = &inv.generator;
    let unseen = |ws: &Tensor<3>| -> f32 {
        [0.6f32, -0.6, 2.2]
            .iter()
            .map(|&yaw| {
                let label = avatarback::prior::camera::sampler_label(yaw, 0.0, glam::Vec3::ZERO, 2.7);
                let c = || Tensor::<2>::from_data(TensorData::new(label.to_vec(), [1, 25]), &device);
                let a = avatarback::ssg::invert::engine::render_views(g, ws.clone(), c()).image;
                let b = avatarback::ssg::invert::engine::render_views(g, w_true.clone(), c()).image;
                (a - b).square().mean().into_scalar::<f32>()
            })
            .sum::<f32>()
            / 3.0
    };
    let wd = inv.ws.dims()[2];
    let at_avg = unseen(&w_avg.reshape([1, 1, wd]).expand([1, inv.ws.dims()[1], wd]));
    let found = unseen(&inv.ws);
    let losses: Vec<String> = inv.curve.iter().step_by(20).map(|s| format!("{:.4}", s.loss)).collect();
    println!("unseen-view MSE: {at_avg:.5} at w_avg -> {found:.5} inverted; loss {losses:?}");
    assert!(found < 0.2 * at_avg, "unseen-view MSE {at_avg:.5} at w_avg -> {found:.5} after inversion");
    let (first, last) = (inv.curve.first().unwrap().loss, inv.curve.last().unwrap().loss);
    assert!(last < 0.3 * first, "loss {first:.4} -> {last:.4}");
}
