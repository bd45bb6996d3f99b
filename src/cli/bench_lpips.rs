//! `avatarback bench lpips`: time LPIPS forward and forward + backward (gradient with respect to one image, as in a
//! loss) on seeded random image pairs for a given weights file, and print the median of the timed runs.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Result;
use burn::prelude::*;
use burn::tensor::Distribution;

use crate::bench_util::median;
use crate::device::{self, Backend};
use crate::error::InputError;
use crate::metrics::lpips::{InputRange, Lpips};

/// Arguments of `bench lpips`.
#[derive(Debug, clap::Args)]
pub struct LpipsBenchArgs {
    /// LPIPS weights (safetensors, `scripts/convert_lpips.py`; the test fixtures serve for timing).
    #[arg(long)]
    pub weights: PathBuf,
    /// Backend.
    #[arg(long, value_enum, default_value = "cpu")]
    pub device: Backend,
    /// Image sides to time (square images, batch 1).
    #[arg(long, value_delimiter = ',', default_value = "256,512")]
    pub sizes: Vec<usize>,
    /// Timed runs per case (median reported), after one warm-up.
    #[arg(long, default_value_t = 5)]
    pub repeats: usize,
    /// Input range.
    #[arg(long, value_enum, default_value = "neg1_1")]
    pub input_range: InputRange,
}

/// Runs the benchmark and prints one line per image size.
pub fn run(args: LpipsBenchArgs) -> Result<()> {
    let device = device::open(args.device)?;
    let autodiff = device.clone().autodiff();
    let net = Lpips::load(&args.weights, &device).map_err(InputError::from)?;
    let net_ad = Lpips::load(&args.weights, &autodiff).map_err(InputError::from)?;
    if let Some(&s) = args.sizes.iter().find(|&&s| s < net.min_size()) {
        return Err(InputError::new(
            "--sizes",
            format!("LPIPS-{} needs a side of at least {}, not {s}", net.net(), net.min_size()),
        )
        .into());
    }
    println!("{:<6} {:>7} {:>9} {:>12} {:>16}", "net", "device", "size", "forward ms", "fwd+bwd ms");
    for &size in &args.sizes {
        let (fwd, bwd) = time_size(&net, &net_ad, size, args.repeats.max(1), args.input_range);
        println!(
            "{:<6} {:>7} {:>9} {:>12.1} {:>16.1}",
            net.net().as_str(),
            args.device.to_string(),
            format!("{size}²"),
            fwd,
            bwd
        );
    }
    Ok(())
}

/// Median milliseconds of forward and of forward + backward at `size`².
fn time_size(net: &Lpips, net_ad: &Lpips, size: usize, repeats: usize, range: InputRange) -> (f64, f64) {
    let image = |d: &Device| Tensor::<4>::random([1, 3, size, size], Distribution::Uniform(0.0, 1.0), d);
    let (a, b) = (image(net.device()), image(net.device()));
    let forward = timed(repeats, || {
        let _ = net.distance(a.clone(), b.clone(), range).into_scalar::<f32>();
    });
    let (a, b) = (image(net_ad.device()), image(net_ad.device()));
    let backward = timed(repeats, || {
        let x = a.clone().detach().require_grad();
        let grads = net_ad.distance(x.clone(), b.clone(), range).sum().backward();
        let _ = x.grad(&grads).expect("gradient of the image").sum().into_scalar::<f32>();
    });
    (forward, backward)
}

/// Median wall time in ms of `runs` calls of `f`, after one untimed warm-up.
fn timed<F: FnMut()>(runs: usize, mut f: F) -> f64 {
    f();
    median(
        (0..runs)
            .map(|_| {
                let t = Instant::now();
                f();
                t.elapsed().as_secs_f64() * 1e3
            })
            .collect(),
    )
}
