//! Rendering and sampling settings that tensor shapes cannot tell, with PanoHead's released values as defaults.
//!
//! A converted checkpoint stores PanoHead's `rendering_kwargs` (and `init_kwargs`, `neural_rendering_resolution`) as
//! JSON strings in the safetensors metadata; [`RenderSettings::from_metadata`] reads them under PanoHead's own key
//! names, so `scripts/convert_panohead.py` can dump the dictionaries unchanged. Plain metadata keys with the same names
//! (as the reference fixtures use, e.g. `neural_rendering_resolution`) are accepted too.

use std::collections::HashMap;

use serde_json::Value;

/// How the super-resolution and backbone noise inputs are drawn (StyleGAN2's `noise_mode`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum NoiseMode {
    /// Fresh N(0,1) noise on every call (PanoHead's default at inference).
    Random,
    /// The stored `noise_const` buffers (PTI scripts, the fixtures).
    #[default]
    Const,
    /// No noise.
    None,
}

impl NoiseMode {
    /// Parses PanoHead's names 'random', 'const', 'none'.
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "random" => Some(Self::Random),
            "const" => Some(Self::Const),
            "none" => Some(Self::None),
            _ => None,
        }
    }
}

/// Whether ray samples are jittered (PanoHead at inference) or fixed (tests, reproducible renders).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Sampling {
    /// Uniform jitter of the stratified depths and random u in the inverse CDF.
    Stochastic,
    /// linspace depths and the deterministic inverse CDF (`det=True`).
    #[default]
    Deterministic,
}

/// Settings of the renderer and the surrounding pipeline.
#[derive(Debug, Clone, PartialEq)]
pub struct RenderSettings {
    /// Stratified (coarse) samples per ray (PanoHead's `depth_resolution`).
    pub depth_resolution: usize,
    /// Importance (fine) samples per ray, drawn from the coarse weights (`depth_resolution_importance`).
    pub depth_resolution_importance: usize,
    /// Depth of the first coarse sample along each ray, in world units (`ray_start`).
    pub ray_start: f32,
    /// Depth of the last coarse sample along each ray, in world units (`ray_end`).
    pub ray_end: f32,
    /// Side of the cube the tri-grid spans, in world units: sample points are scaled by 2/box_warp into
    /// [−1, 1]³ (`box_warp`).
    pub box_warp: f32,
    /// Samples with |x| or |z| beyond (0.5 − triplane_crop)·box_warp get density −1000; 0 disables the crop
    /// (`triplane_crop`).
    pub triplane_crop: f32,
    /// Factor on the camera label before the mapping networks see it (`c_scale`).
    pub c_scale: f32,
    /// Condition the mapping networks on a zero label instead of the camera (`c_gen_conditioning_zero`).
    pub c_gen_conditioning_zero: bool,
    /// Equalised-lr multiplier of the decoder's layers (`decoder_lr_mul`).
    pub decoder_lr_mul: f32,
    /// Antialiased bilinear resizing of the super-resolution inputs and the background (`sr_antialias`).
    pub sr_antialias: bool,
    /// Noise of the super-resolution layers (PanoHead's `superresolution_noise_mode`, 'none' when released).
    pub sr_noise_mode: NoiseMode,
    /// Clamp of every super-resolution layer (PanoHead: 256 because its SR runs in fp16 on CUDA).
    pub sr_conv_clamp: Option<f32>,
    /// Reproduce PanoHead's in-place skip connection: when the raw image reaches the super-resolution network at its
    /// input resolution (no resize) and the first block does not up-sample, PanoHead's `img.add_(y)` writes block 0's
    /// ToRGB into the very tensor it returns as `image_raw`, so the returned raw image (and every loss on it) includes
    /// that contribution. On by default to match PanoHead; off gives the un-aliased raw image.
    pub sr_inplace_alias: bool,
    /// Composite onto white: 1 − Σw is added to the rendered features (`white_back`).
    pub white_back: bool,
    /// Side in pixels of the ray-marched image (r of the raw image [N, 3, r, r]), before super-resolution.
    pub neural_rendering_resolution: usize,
    /// Distance of the default orbit camera from its pivot, in world units (`avg_camera_radius`).
    pub avg_camera_radius: f32,
    /// Point [x, y, z] the default orbit camera looks at, in world coordinates (`avg_camera_pivot`).
    pub avg_camera_pivot: [f32; 3],
}

impl Default for RenderSettings {
    fn default() -> Self {
        Self {
            depth_resolution: 48,
            depth_resolution_importance: 48,
            ray_start: 2.25,
            ray_end: 3.3,
            box_warp: 1.0,
            triplane_crop: 0.1,
            c_scale: 1.0,
            c_gen_conditioning_zero: false,
            decoder_lr_mul: 1.0,
            sr_antialias: true,
            sr_noise_mode: NoiseMode::None,
            sr_conv_clamp: Some(256.0),
            sr_inplace_alias: true,
            white_back: false,
            neural_rendering_resolution: 64,
            avg_camera_radius: 2.7,
            avg_camera_pivot: [0.0, 0.0, 0.2],
        }
    }
}

impl RenderSettings {
    /// Defaults overridden by `rendering_kwargs` / `init_kwargs` JSON and plain keys of the file metadata.
    pub fn from_metadata(meta: &HashMap<String, String>) -> Self {
        let mut s = Self::default();
        let mut merged: serde_json::Map<String, Value> = serde_json::Map::new();
        for (k, v) in meta {
            merged.insert(k.clone(), serde_json::from_str(v).unwrap_or(Value::String(v.clone())));
        }
        for key in ["init_kwargs", "rendering_kwargs"] {
            if let Some(Value::Object(obj)) = merged.get(key).cloned() {
                if let Some(Value::Object(rk)) = obj.get("rendering_kwargs") {
                    merged.extend(rk.clone());
                }
                merged.extend(obj);
            }
        }
        s.apply(&merged);
        s
    }

    fn apply(&mut self, m: &serde_json::Map<String, Value>) {
        let num = |k: &str| m.get(k).and_then(as_f64);
        let set_usize = |k: &str, dst: &mut usize| {
            if let Some(v) = num(k) {
                *dst = v as usize;
            }
        };
        set_usize("depth_resolution", &mut self.depth_resolution);
        set_usize("depth_resolution_importance", &mut self.depth_resolution_importance);
        set_usize("neural_rendering_resolution", &mut self.neural_rendering_resolution);
        let set_f32 = |k: &str, dst: &mut f32| {
            if let Some(v) = num(k) {
                *dst = v as f32;
            }
        };
        set_f32("ray_start", &mut self.ray_start);
        set_f32("ray_end", &mut self.ray_end);
        set_f32("box_warp", &mut self.box_warp);
        set_f32("triplane_crop", &mut self.triplane_crop);
        set_f32("c_scale", &mut self.c_scale);
        set_f32("decoder_lr_mul", &mut self.decoder_lr_mul);
        set_f32("avg_camera_radius", &mut self.avg_camera_radius);
        let flag = |k: &str| m.get(k).and_then(as_bool);
        if let Some(v) = flag("c_gen_conditioning_zero") {
            self.c_gen_conditioning_zero = v;
        }
        if let Some(v) = flag("sr_antialias") {
            self.sr_antialias = v;
        }
        if let Some(v) = flag("white_back") {
            self.white_back = v;
        }
        if let Some(v) = flag("sr_inplace_alias") {
            self.sr_inplace_alias = v;
        }
        if let Some(mode) = m.get("superresolution_noise_mode").and_then(|v| v.as_str()).and_then(NoiseMode::parse) {
            self.sr_noise_mode = mode;
        }
        if let Some(Value::Array(p)) = m.get("avg_camera_pivot") {
            if p.len() == 3 {
                for (i, v) in p.iter().enumerate() {
                    self.avg_camera_pivot[i] = as_f64(v).unwrap_or(0.0) as f32;
                }
            }
        }
        if let Some(v) = m.get("sr_num_fp16_res").and_then(as_f64) {
            self.sr_conv_clamp = if v > 0.0 { Some(256.0) } else { None };
        }
        if let Some(v) = m.get("sr_conv_clamp") {
            self.sr_conv_clamp = as_f64(v).map(|x| x as f32);
        }
    }
}

impl RenderSettings {
    /// The file metadata [`RenderSettings::from_metadata`] (and [`super::Architecture::from_shapes`]) read back to
    /// these settings and `arch`'s metadata-only sizes, under PanoHead's key names.
    pub fn to_metadata(&self, arch: &super::Architecture) -> HashMap<String, String> {
        let noise = match self.sr_noise_mode {
            NoiseMode::Random => "random",
            NoiseMode::Const => "const",
            NoiseMode::None => "none",
        };
        let rendering = serde_json::json!({
            "depth_resolution": self.depth_resolution,
            "depth_resolution_importance": self.depth_resolution_importance,
            "ray_start": self.ray_start,
            "ray_end": self.ray_end,
            "box_warp": self.box_warp,
            "triplane_crop": self.triplane_crop,
            "c_scale": self.c_scale,
            "c_gen_conditioning_zero": self.c_gen_conditioning_zero,
            "decoder_lr_mul": self.decoder_lr_mul,
            "sr_antialias": self.sr_antialias,
            "superresolution_noise_mode": noise,
            "sr_conv_clamp": self.sr_conv_clamp,
            "sr_inplace_alias": self.sr_inplace_alias,
            "white_back": self.white_back,
            "avg_camera_radius": self.avg_camera_radius,
            "avg_camera_pivot": self.avg_camera_pivot,
        });
        let init = serde_json::json!({
            "sr_input_resolution": arch.sr_input_resolution,
            "mapping_kwargs": { "lr_multiplier": arch.mapping_lr_mul },
        });
        HashMap::from([
            ("rendering_kwargs".to_string(), rendering.to_string()),
            ("init_kwargs".to_string(), init.to_string()),
            ("neural_rendering_resolution".to_string(), self.neural_rendering_resolution.to_string()),
        ])
    }
}

fn as_f64(v: &Value) -> Option<f64> {
    match v {
        Value::Number(n) => n.as_f64(),
        Value::String(s) => s.trim().parse().ok(),
        _ => None,
    }
}

fn as_bool(v: &Value) -> Option<bool> {
    match v {
        Value::Bool(b) => Some(*b),
        Value::String(s) => match s.trim().to_ascii_lowercase().as_str() {
            "true" | "1" => Some(true),
            "false" | "0" => Some(false),
            _ => None,
        },
        Value::Number(n) => n.as_f64().map(|x| x != 0.0),
        _ => None,
    }
}
