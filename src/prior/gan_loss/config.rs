//! The settings of PanoHead's `StyleGAN2Loss` that the adversarial phases use, with the released values, read
//! from the `loss_kwargs` / `rendering_kwargs` JSON a training run or fixture records; and StyleGAN2's lazy
//! regularisation (the R1 phase every `interval` iterations with gain `interval`, and the Adam settings scaled for it).

use serde_json::Value;

/// `StyleGAN2Loss` settings (released values in [`GanLossConfig::released`]).
#[derive(Debug, Clone, PartialEq)]
pub struct GanLossConfig {
    /// R1 weight of the image and raw-image gradients (`r1_gamma`, 1).
    pub r1_gamma: f32,
    /// R1 weight of the mask gradient (`r1_gamma_seg`, 1).
    pub r1_gamma_seg: f32,
    /// Blur sigma at the start of training, in image pixels (`blur_init_sigma`, 10).
    pub blur_init_sigma: f64,
    /// Images (in thousands) over which the blur fades to 0 (`blur_fade_kimg`, 200).
    pub blur_fade_kimg: f64,
    /// Whether the real raw image is blurred like the real image (`blur_raw_target`, true).
    pub blur_raw_target: bool,
    /// Weight of the camera self-adaptation penalty ‖mean δc‖² (`rendering_kwargs.trans_reg`, 10).
    pub trans_reg: f32,
    /// Final probability of swapping the generator's conditioning camera (`gpc_reg_prob`, 0.7).
    pub gpc_reg_prob: f64,
    /// Images (thousands) over which the swapping probability fades from 1 to `gpc_reg_prob` (1000).
    pub gpc_reg_fade_kimg: f64,
    /// Probability of swapping the background latent (`bcg_reg_prob`, 0.2).
    pub bcg_reg_prob: f64,
    /// Images (thousands) over which the density noise fades from 1 to 0 (`density_noise_fade_kimg`, 200).
    pub density_noise_fade_kimg: f64,
    /// Neural rendering resolution at the start (`neural_rendering_resolution_initial`, 64).
    pub nrr_initial: usize,
    /// Neural rendering resolution at the end of its fade, if it changes (`neural_rendering_resolution_final`).
    pub nrr_final: Option<usize>,
    /// Images (thousands) of the resolution fade (`neural_rendering_resolution_fade_kimg`, 1000).
    pub nrr_fade_kimg: f64,
}

impl GanLossConfig {
    /// The values of PanoHead's training command (README) and `train.py` defaults.
    pub fn released() -> Self {
        Self {
            r1_gamma: 1.0,
            r1_gamma_seg: 1.0,
            blur_init_sigma: 10.0,
            blur_fade_kimg: 200.0,
            blur_raw_target: true,
            trans_reg: 10.0,
            gpc_reg_prob: 0.7,
            gpc_reg_fade_kimg: 1000.0,
            bcg_reg_prob: 0.2,
            density_noise_fade_kimg: 200.0,
            nrr_initial: 64,
            nrr_final: None,
            nrr_fade_kimg: 1000.0,
        }
    }

    /// The settings in PanoHead's `loss_kwargs` (and `trans_reg` from `rendering_kwargs`); missing keys keep the
    /// released values.
    pub fn from_kwargs(loss_kwargs: &Value, rendering_kwargs: Option<&Value>) -> Self {
        let mut c = Self::released();
        let num = |key: &str| loss_kwargs.get(key).and_then(Value::as_f64);
        let set = |dst: &mut f64, key: &str| {
            if let Some(v) = num(key) {
                *dst = v;
            }
        };
        set(&mut c.blur_init_sigma, "blur_init_sigma");
        set(&mut c.blur_fade_kimg, "blur_fade_kimg");
        set(&mut c.gpc_reg_prob, "gpc_reg_prob");
        set(&mut c.gpc_reg_fade_kimg, "gpc_reg_fade_kimg");
        set(&mut c.bcg_reg_prob, "bcg_reg_prob");
        set(&mut c.density_noise_fade_kimg, "density_noise_fade_kimg");
        set(&mut c.nrr_fade_kimg, "neural_rendering_resolution_fade_kimg");
        c.r1_gamma = num("r1_gamma").map_or(c.r1_gamma, |v| v as f32);
        c.r1_gamma_seg = num("r1_gamma_seg").map_or(c.r1_gamma_seg, |v| v as f32);
        c.nrr_initial = num("neural_rendering_resolution_initial").map_or(c.nrr_initial, |v| v as usize);
        if let Some(v) = loss_kwargs.get("neural_rendering_resolution_final") {
            c.nrr_final = v.as_f64().map(|v| v as usize);
        }
        if let Some(b) = loss_kwargs.get("blur_raw_target").and_then(Value::as_bool) {
            c.blur_raw_target = b;
        }
        if let Some(t) = rendering_kwargs.and_then(|r| r.get("trans_reg")).and_then(Value::as_f64) {
            c.trans_reg = t as f32;
        }
        c
    }
}

/// StyleGAN2's lazy regularisation of D: the R1 phase runs every `interval` iterations with gain `interval`, and
/// the one Adam shared by the main and the regularisation phase is scaled by mb_ratio = interval/(interval + 1).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LazyRegularisation {
    /// Iterations between R1 phases (`D_reg_interval`, 16).
    pub interval: usize,
}

impl LazyRegularisation {
    /// PanoHead's D schedule: R1 every 16 iterations.
    pub const RELEASED: Self = Self { interval: 16 };

    /// Whether iteration `batch_idx` runs the regularisation phase (`batch_idx % interval == 0`).
    pub fn is_due(&self, batch_idx: u64) -> bool {
        batch_idx.is_multiple_of(self.interval.max(1) as u64)
    }

    /// The loss gain of the regularisation phase (the interval).
    pub fn gain(&self) -> f32 {
        self.interval as f32
    }

    /// interval / (interval + 1).
    pub fn mb_ratio(&self) -> f64 {
        self.interval as f64 / (self.interval as f64 + 1.0)
    }

    /// Adam's learning rate and betas for the shared optimiser: lr·r and βᵢ^r (D: 0.002·16/17, (0, 0.99^(16/17))).
    pub fn adam_settings(&self, lr: f64, betas: (f64, f64)) -> (f64, (f64, f64)) {
        let r = self.mb_ratio();
        (lr * r, (betas.0.powf(r), betas.1.powf(r)))
    }
}
