//! `avatarback bench inception`: time of the FID Inception's pool3 features at 299² on a given weights file.
//!
//! Seeded random images in [0, 1] of 299 × 299 (so the resize is the identity) go through
//! [`InceptionV3::pool3`] and the features are read back to the host; after one warm-up pass per batch size, the
//! median of `--repeats` timed passes is printed per image. Any weights file of the right shapes will do: the
//! fixture's random weights take exactly as long as the real ones.

use std::path::PathBuf;

use anyhow::Result;
use burn::prelude::*;
use burn::tensor::TensorData;
use rand::{Rng, SeedableRng};

use crate::device::{self, Backend};
use crate::metrics::fid::{FidError, InceptionV3, INPUT_SIZE};

/// Arguments of `bench inception`.
#[derive(Debug, clap::Args)]
pub struct InceptionBenchArgs {
    /// FID Inception weights (safetensors, torchvision names; see scripts/convert_inception.py).
    #[arg(long)]
    pub weights: PathBuf,
    /// Backends to run.
    #[arg(long, value_enum, value_delimiter = ',', default_value = "cpu")]
    pub device: Vec<Backend>,
    /// Batch sizes to time.
    #[arg(long, value_delimiter = ',', default_value = "1,8")]
    pub batch: Vec<usize>,
    /// Timed passes per case (median reported), after one warm-up.
    #[arg(long, default_value_t = 3)]
    pub repeats: usize,
}

/// Runs the benchmark and prints one line per backend and batch size.
pub fn run(args: InceptionBenchArgs) -> Result<()> {
    if let Some(b) = args.batch.iter().find(|&&b| b == 0) {
        return Err(crate::error::input_error("--batch", format!("batch size {b} is not positive")));
    }
    println!("{:>8} {:>6} {:>14} {:>14}  weights sha256", "device", "batch", "ms / image", "ms / batch");
    for backend in &args.device {
        let dev = device::open(*backend)?;
        let net = InceptionV3::load(&args.weights, &dev).map_err(FidError::into_anyhow)?;
        for &batch in &args.batch {
            let images = random_images(batch, &dev);
            let pass = || {
                let t0 = std::time::Instant::now();
                let features = net.pool3(images.clone()).try_into_vec_as::<f32>().expect("features read back");
                assert_eq!(features.len(), batch * 2048);
                t0.elapsed().as_secs_f64() * 1e3
            };
            pass();
            let mut times: Vec<f64> = (0..args.repeats.max(1)).map(|_| pass()).collect();
            times.sort_by(f64::total_cmp);
            let median = times[times.len() / 2];
            println!(
                "{:>8} {:>6} {:>14.1} {:>14.1}  {}",
                backend.to_string(),
                batch,
                median / batch as f64,
                median,
                &net.weights_sha256()[..16]
            );
        }
    }
    Ok(())
}

/// `n` seeded uniform images [n, 3, 299, 299] in [0, 1].
fn random_images(n: usize, device: &Device) -> Tensor<4> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(n as u64);
    let len = n * 3 * INPUT_SIZE * INPUT_SIZE;
    let data: Vec<f32> = (0..len).map(|_| rng.random::<f32>()).collect();
    Tensor::from_data(TensorData::new(data, [n, 3, INPUT_SIZE, INPUT_SIZE]), device)
}
