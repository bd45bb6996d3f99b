//! Generator weights: the safetensors file, PanoHead's `state_dict` key names, and the architecture they imply.
//!
//! A weights file holds PanoHead's `TriPlaneGenerator.state_dict()` tensors under their PyTorch names (optionally
//! behind a common prefix, as in the reference fixtures' `param.`), and in its metadata the JSON settings that shapes
//! cannot tell (`rendering_kwargs`, `init_kwargs`, `neural_rendering_resolution`). [`Architecture::from_shapes`]
//! reads every size (w_dim, channels, resolutions, super-resolution layout) from the shapes; [`Architecture::keys`]
//! lists every tensor that architecture needs, so loading checks the file exactly: a missing, extra or mis-shaped
//! tensor is an error naming it. The same key list drives [`WeightMap::random`] (randomly initialised weights of any
//! architecture, used by benchmarks) and the conformance test against the released checkpoint's 295 names.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use anyhow::Result;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::error::input_error;

/// One tensor as read from a file: shape (PyTorch order) and row-major f32 values.
#[derive(Debug, Clone)]
pub struct HostTensor {
    pub shape: Vec<usize>,
    pub data: Vec<f32>,
}

/// All tensors of a weights file (prefix stripped) plus its metadata.
#[derive(Debug, Clone, Default)]
pub struct WeightMap {
    pub tensors: BTreeMap<String, HostTensor>,
    pub metadata: HashMap<String, String>,
}

/// The prefix under which the reference fixtures store generator parameters.
pub const FIXTURE_PARAM_PREFIX: &str = "param.";

impl WeightMap {
    /// Reads a safetensors file. When the file stores its parameters behind the fixture prefix `param.`, only those
    /// are kept (prefix removed); otherwise every tensor is a parameter.
    pub fn load(path: &Path) -> Result<Self> {
        let bytes = std::fs::read(path).map_err(|e| input_error(path, format!("cannot read: {e}")))?;
        Self::from_bytes(&bytes, path)
    }

    /// Parses safetensors bytes; `path` only names the source in errors.
    pub fn from_bytes(bytes: &[u8], path: &Path) -> Result<Self> {
        let (_, header) = safetensors::SafeTensors::read_metadata(bytes)
            .map_err(|e| input_error(path, format!("not a safetensors file: {e}")))?;
        let st = safetensors::SafeTensors::deserialize(bytes)
            .map_err(|e| input_error(path, format!("not a safetensors file: {e}")))?;
        let metadata = header.metadata().clone().unwrap_or_default();
        let names: Vec<String> = st.names().into_iter().map(str::to_string).collect();
        let prefixed = names.iter().any(|n| n.starts_with(FIXTURE_PARAM_PREFIX));
        let mut tensors = BTreeMap::new();
        for name in names {
            let key = match (prefixed, name.strip_prefix(FIXTURE_PARAM_PREFIX)) {
                (true, Some(k)) => k.to_string(),
                (true, None) => continue,
                (false, _) => name.clone(),
            };
            let view = st.tensor(&name).map_err(|e| input_error(path, format!("tensor {name}: {e}")))?;
            let data = decode_f32(view.dtype(), view.data())
                .ok_or_else(|| input_error(path, format!("tensor {name}: unsupported dtype {:?}", view.dtype())))?;
            tensors.insert(key, HostTensor { shape: view.shape().to_vec(), data });
        }
        Ok(Self { tensors, metadata })
    }

    /// Shape of a tensor, if present.
    pub fn shape(&self, name: &str) -> Option<&[usize]> {
        self.tensors.get(name).map(|t| t.shape.as_slice())
    }

    /// Whether a tensor is present.
    pub fn has(&self, name: &str) -> bool {
        self.tensors.contains_key(name)
    }

    /// Checks the file holds exactly `expected` (name, shape) tensors; a PyTorch scalar `[]` matches `[1]`.
    pub fn validate(&self, expected: &[(String, Vec<usize>)], path: &Path) -> Result<()> {
        let mut wanted: HashMap<&str, &[usize]> = HashMap::new();
        for (name, shape) in expected {
            wanted.insert(name.as_str(), shape.as_slice());
            match self.tensors.get(name) {
                None => return Err(input_error(path, format!("missing tensor {name} (expected shape {shape:?})"))),
                Some(t) if !same_shape(&t.shape, shape) => {
                    return Err(input_error(path, format!("tensor {name} has shape {:?}, expected {shape:?}", t.shape)))
                }
                Some(t) if t.data.iter().any(|v| !v.is_finite()) => {
                    return Err(input_error(path, format!("tensor {name} holds non-finite values")))
                }
                _ => {}
            }
        }
        if let Some(extra) = self.tensors.keys().find(|k| !wanted.contains_key(k.as_str())) {
            return Err(input_error(path, format!("unexpected tensor {extra} (not part of the generator)")));
        }
        Ok(())
    }

    /// A tensor by name (after [`WeightMap::validate`] this cannot fail for expected names).
    pub fn get(&self, name: &str) -> Result<&HostTensor> {
        self.tensors.get(name).ok_or_else(|| anyhow::anyhow!("missing tensor {name}"))
    }

    /// Randomly initialised weights for `arch`, following StyleGAN2's initialisation (weights N(0,1)/lr_mul, biases
    /// 0, affine biases 1, the [1,3,3,1] filter, noise buffers N(0,1), noise strengths 0, zero `w_avg`).
    pub fn random(arch: &Architecture, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut tensors = BTreeMap::new();
        for (name, shape) in arch.keys() {
            let n: usize = shape.iter().product::<usize>().max(1);
            let data = random_init(&name, n, arch, &mut rng);
            tensors.insert(name, HostTensor { shape, data });
        }
        Self { tensors, metadata: HashMap::new() }
    }
}

fn random_init(name: &str, n: usize, arch: &Architecture, rng: &mut ChaCha8Rng) -> Vec<f32> {
    let normal = |rng: &mut ChaCha8Rng, scale: f32| -> Vec<f32> { (0..n).map(|_| gaussian(rng) * scale).collect() };
    if name.ends_with("resample_filter") {
        return resample_filter_4x4().to_vec();
    }
    if name.ends_with("noise_strength") || name.ends_with("w_avg") {
        return vec![0.0; n];
    }
    if name.ends_with("affine.bias") {
        return vec![1.0; n];
    }
    if name.ends_with(".bias") {
        return vec![0.0; n];
    }
    let is_mapping_fc = name.contains("backbone.mapping.fc");
    let lr_mul = if is_mapping_fc { arch.mapping_lr_mul } else { 1.0 };
    normal(rng, 1.0 / lr_mul)
}

/// A standard normal sample (Box–Muller).
pub fn gaussian(rng: &mut impl Rng) -> f32 {
    let u1: f64 = rng.random::<f64>().max(1e-12);
    let u2: f64 = rng.random::<f64>();
    ((-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()) as f32
}

/// StyleGAN2's default resampling filter: outer([1,3,3,1], [1,3,3,1]) / 64, row-major.
pub fn resample_filter_4x4() -> [f32; 16] {
    let k = [1.0f32, 3.0, 3.0, 1.0];
    let mut f = [0.0; 16];
    for i in 0..4 {
        for j in 0..4 {
            f[i * 4 + j] = k[i] * k[j] / 64.0;
        }
    }
    f
}

fn same_shape(got: &[usize], want: &[usize]) -> bool {
    let squeeze = |s: &[usize]| -> Vec<usize> {
        if s.is_empty() {
            vec![1]
        } else {
            s.to_vec()
        }
    };
    squeeze(got) == squeeze(want)
}

fn decode_f32(dtype: safetensors::Dtype, bytes: &[u8]) -> Option<Vec<f32>> {
    use safetensors::Dtype;
    match dtype {
        Dtype::F32 => Some(bytes.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect()),
        Dtype::F64 => {
            Some(bytes.chunks_exact(8).map(|b| f64::from_le_bytes(b.try_into().expect("8 bytes")) as f32).collect())
        }
        Dtype::F16 => Some(bytes.chunks_exact(2).map(|b| f16_to_f32(u16::from_le_bytes([b[0], b[1]]))).collect()),
        Dtype::BF16 => Some(
            bytes.chunks_exact(2).map(|b| f32::from_bits((u16::from_le_bytes([b[0], b[1]]) as u32) << 16)).collect(),
        ),
        _ => None,
    }
}

fn f16_to_f32(h: u16) -> f32 {
    let sign = ((h >> 15) & 1) as u32;
    let exp = ((h >> 10) & 0x1f) as i32;
    let frac = (h & 0x3ff) as u32;
    let v = match exp {
        0 => (frac as f32) * 2f32.powi(-24),
        31 => {
            if frac == 0 {
                f32::INFINITY
            } else {
                f32::NAN
            }
        }
        e => (1.0 + frac as f32 / 1024.0) * 2f32.powi(e - 15),
    };
    if sign == 1 {
        -v
    } else {
        v
    }
}

/// One StyleGAN2 synthesis network: block resolutions (4, 8, …) and their channel counts.
#[derive(Debug, Clone, PartialEq)]
pub struct SynthesisArch {
    pub resolutions: Vec<usize>,
    pub channels: Vec<usize>,
    pub img_channels: usize,
}

impl SynthesisArch {
    /// StyleGAN2's channel rule min(channel_base / res, channel_max) for blocks 4 … `resolution`.
    pub fn from_rule(resolution: usize, channel_base: usize, channel_max: usize, img_channels: usize) -> Self {
        let resolutions: Vec<usize> = (2..=resolution.trailing_zeros()).map(|l| 1usize << l).collect();
        let channels = resolutions.iter().map(|r| (channel_base / r).min(channel_max)).collect();
        Self { resolutions, channels, img_channels }
    }

    /// Number of w vectors consumed: one per conv layer plus the last ToRGB.
    pub fn num_ws(&self) -> usize {
        1 + 2 * (self.resolutions.len() - 1) + 1
    }

    /// Output resolution.
    pub fn resolution(&self) -> usize {
        *self.resolutions.last().expect("at least one block")
    }
}

/// One super-resolution block: input/output channels and output resolution.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SrBlockArch {
    pub in_channels: usize,
    pub out_channels: usize,
    pub resolution: usize,
}

/// Everything about the generator's shapes, read from a weights file or built for a known configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct Architecture {
    pub z_dim: usize,
    pub c_dim: usize,
    pub w_dim: usize,
    pub embed_features: usize,
    pub mapping_layers: usize,
    pub mapping_lr_mul: f32,
    pub backbone: SynthesisArch,
    pub background: Option<SynthesisArch>,
    pub sr_blocks: Vec<SrBlockArch>,
    /// Resolution the super-resolution input is resized to (blocks at a higher resolution up-sample).
    pub sr_input_resolution: usize,
    pub decoder_in: usize,
    pub decoder_hidden: usize,
    pub decoder_out: usize,
    pub torgb_raw: bool,
    /// t_mapping (camera self-adaptation): (embed features, layers, output dim).
    pub t_mapping: Option<(usize, usize, usize)>,
}

impl Architecture {
    /// The released PanoHead configuration (docs/generator.md §1).
    pub fn released() -> Self {
        Self {
            z_dim: 512,
            c_dim: 25,
            w_dim: 512,
            embed_features: 512,
            mapping_layers: 2,
            mapping_lr_mul: 0.01,
            backbone: SynthesisArch::from_rule(256, 32768, 512, 288),
            background: Some(SynthesisArch::from_rule(128, 16384, 512, 32)),
            sr_blocks: vec![
                SrBlockArch { in_channels: 32, out_channels: 256, resolution: 256 },
                SrBlockArch { in_channels: 256, out_channels: 128, resolution: 512 },
            ],
            sr_input_resolution: 128,
            decoder_in: 32,
            decoder_hidden: 64,
            decoder_out: 33,
            torgb_raw: true,
            t_mapping: Some((3, 2, 3)),
        }
    }

    /// Reads the architecture from tensor shapes; `path` names the file in errors.
    pub fn from_shapes(w: &WeightMap, path: &Path) -> Result<Self> {
        let need = |name: &str, rank: usize| -> Result<Vec<usize>> {
            match w.shape(name) {
                Some(s) if s.len() == rank => Ok(s.to_vec()),
                Some(s) => Err(input_error(path, format!("tensor {name} has shape {s:?}, expected rank {rank}"))),
                None => Err(input_error(path, format!("missing tensor {name}"))),
            }
        };
        let fc0 = need("backbone.mapping.fc0.weight", 2)?;
        let (c_dim, embed_features) = match w.shape("backbone.mapping.embed.weight") {
            Some(_) => {
                let e = need("backbone.mapping.embed.weight", 2)?;
                (e[1], e[0])
            }
            None => (0, 0),
        };
        let z_dim = fc0[1]
            .checked_sub(embed_features)
            .ok_or_else(|| input_error(path, "backbone.mapping.fc0.weight is narrower than the c embedding"))?;
        let mapping_layers = (0..).take_while(|i| w.has(&format!("backbone.mapping.fc{i}.weight"))).count();
        let w_dim = need(&format!("backbone.mapping.fc{}.weight", mapping_layers - 1), 2)?[0];
        let backbone = synthesis_from_shapes(w, "backbone.synthesis", path)?
            .ok_or_else(|| input_error(path, "missing tensor backbone.synthesis.b4.const"))?;
        let background = synthesis_from_shapes(w, "bcg_synthesis", path)?;
        let mut sr_blocks = Vec::new();
        for k in 0.. {
            let p = format!("superresolution.block{k}");
            if !w.has(&format!("{p}.conv0.weight")) {
                break;
            }
            let conv0 = need(&format!("{p}.conv0.weight"), 4)?;
            let noise = need(&format!("{p}.conv1.noise_const"), 2)?;
            sr_blocks.push(SrBlockArch { in_channels: conv0[1], out_channels: conv0[0], resolution: noise[0] });
        }
        if sr_blocks.is_empty() {
            return Err(input_error(path, "missing tensor superresolution.block0.conv0.weight"));
        }
        let meta_sr_input = metadata_json(w, "init_kwargs")
            .and_then(|v| v.get("sr_input_resolution").and_then(|x| x.as_u64()))
            .map(|x| x as usize);
        let sr_input_resolution = meta_sr_input.unwrap_or_else(|| sr_blocks[0].resolution.min(128));
        let dec0 = need("decoder.net.0.weight", 2)?;
        let dec2 = need("decoder.net.2.weight", 2)?;
        let t_mapping = if w.has("t_mapping.fc0.weight") {
            let e = need("t_mapping.embed.weight", 2)?;
            let layers = (0..).take_while(|i| w.has(&format!("t_mapping.fc{i}.weight"))).count();
            let out = need(&format!("t_mapping.fc{}.weight", layers - 1), 2)?[0];
            Some((e[0], layers, out))
        } else {
            None
        };
        let mapping_lr_mul = metadata_json(w, "init_kwargs")
            .and_then(|v| v.pointer("/mapping_kwargs/lr_multiplier").and_then(|x| x.as_f64()))
            .unwrap_or(0.01) as f32;
        Ok(Self {
            z_dim,
            c_dim,
            w_dim,
            embed_features,
            mapping_layers,
            mapping_lr_mul,
            backbone,
            background,
            sr_blocks,
            sr_input_resolution,
            decoder_in: dec0[1],
            decoder_hidden: dec0[0],
            decoder_out: dec2[0],
            torgb_raw: w.has("torgb.weight"),
            t_mapping,
        })
    }

    /// Checks that the parts fit together (the shapes of single tensors are checked by [`WeightMap::validate`]).
    pub fn check(&self, path: &Path) -> Result<()> {
        let fail = |msg: String| Err(input_error(path, msg));
        if self.z_dim == 0 || self.w_dim == 0 || self.decoder_in == 0 || self.decoder_out < 2 {
            return fail(format!(
                "degenerate sizes: z_dim {}, w_dim {}, decoder {} -> {}",
                self.z_dim, self.w_dim, self.decoder_in, self.decoder_out
            ));
        }
        if self.backbone.img_channels % (3 * self.decoder_in) != 0 {
            return fail(format!(
                "backbone output channels {} are not 3 planes x {} decoder features x depth",
                self.backbone.img_channels, self.decoder_in
            ));
        }
        let features = self.decoder_out - 1;
        if let Some(bcg) = &self.background {
            if bcg.img_channels != features {
                return fail(format!("bcg_synthesis has {} channels, the decoder {features}", bcg.img_channels));
            }
        }
        if self.sr_blocks[0].in_channels != features {
            return fail(format!(
                "superresolution.block0 takes {} channels, the decoder gives {features}",
                self.sr_blocks[0].in_channels
            ));
        }
        if let Some(k) = self.sr_blocks.windows(2).position(|w| w[1].in_channels != w[0].out_channels) {
            return fail(format!(
                "superresolution.block{} does not take block{k}'s {} channels",
                k + 1,
                self.sr_blocks[k].out_channels
            ));
        }
        Ok(())
    }

    /// Every tensor of the state dict with its shape, in a stable order.
    pub fn keys(&self) -> Vec<(String, Vec<usize>)> {
        let mut keys = Vec::new();
        let wd = self.w_dim;
        mapping_keys(
            &mut keys,
            "backbone.mapping",
            self.z_dim,
            self.c_dim,
            self.embed_features,
            wd,
            self.mapping_layers,
        );
        synthesis_keys(&mut keys, "backbone.synthesis", &self.backbone, wd);
        if let Some(bcg) = &self.background {
            synthesis_keys(&mut keys, "bcg_synthesis", bcg, wd);
        }
        for (k, b) in self.sr_blocks.iter().enumerate() {
            let p = format!("superresolution.block{k}");
            keys.push((format!("{p}.resample_filter"), vec![4, 4]));
            layer_keys(&mut keys, &format!("{p}.conv0"), b.in_channels, b.out_channels, 3, wd, Some(b.resolution));
            layer_keys(&mut keys, &format!("{p}.conv1"), b.out_channels, b.out_channels, 3, wd, Some(b.resolution));
            torgb_keys(&mut keys, &format!("{p}.torgb"), b.out_channels, 3, wd);
        }
        keys.push(("decoder.net.0.weight".into(), vec![self.decoder_hidden, self.decoder_in]));
        keys.push(("decoder.net.0.bias".into(), vec![self.decoder_hidden]));
        keys.push(("decoder.net.2.weight".into(), vec![self.decoder_out, self.decoder_hidden]));
        keys.push(("decoder.net.2.bias".into(), vec![self.decoder_out]));
        if self.torgb_raw {
            torgb_keys(&mut keys, "torgb", self.decoder_out - 1, 3, wd);
        }
        if let Some((embed, layers, out)) = self.t_mapping {
            mapping_keys(&mut keys, "t_mapping", self.z_dim, self.c_dim, embed, out, layers);
        }
        keys
    }

    /// Tri-grid depth D (backbone channels = 3 planes × features × D).
    pub fn triplane_depth(&self) -> usize {
        self.backbone.img_channels / (3 * self.decoder_in)
    }

    /// Number of parameters (learnable tensors, buffers excluded).
    pub fn num_params(&self) -> usize {
        self.keys().iter().filter(|(n, _)| !is_buffer(n)).map(|(_, s)| s.iter().product::<usize>().max(1)).sum()
    }
}

/// Whether a state-dict entry is a buffer (not learnable): filters, noise constants, `w_avg`.
pub fn is_buffer(name: &str) -> bool {
    name.ends_with("resample_filter") || name.ends_with("noise_const") || name.ends_with("w_avg")
}

/// The JSON value stored under `key` in the file metadata, if any.
pub fn metadata_json(w: &WeightMap, key: &str) -> Option<serde_json::Value> {
    w.metadata.get(key).and_then(|s| serde_json::from_str(s).ok())
}

fn synthesis_from_shapes(w: &WeightMap, prefix: &str, path: &Path) -> Result<Option<SynthesisArch>> {
    let Some(c) = w.shape(&format!("{prefix}.b4.const")) else { return Ok(None) };
    if c.len() != 3 {
        return Err(input_error(path, format!("tensor {prefix}.b4.const has shape {c:?}, expected rank 3")));
    }
    let mut resolutions = Vec::new();
    let mut channels = Vec::new();
    let mut img_channels = 0;
    let mut res = 4;
    while let Some(s) = w.shape(&format!("{prefix}.b{res}.conv1.weight")) {
        resolutions.push(res);
        channels.push(s[0]);
        img_channels = w
            .shape(&format!("{prefix}.b{res}.torgb.weight"))
            .ok_or_else(|| input_error(path, format!("missing tensor {prefix}.b{res}.torgb.weight")))?[0];
        res *= 2;
    }
    if resolutions.is_empty() {
        return Err(input_error(path, format!("missing tensor {prefix}.b4.conv1.weight")));
    }
    Ok(Some(SynthesisArch { resolutions, channels, img_channels }))
}

fn mapping_keys(
    keys: &mut Vec<(String, Vec<usize>)>,
    p: &str,
    z_dim: usize,
    c_dim: usize,
    embed: usize,
    w_dim: usize,
    layers: usize,
) {
    if c_dim > 0 {
        keys.push((format!("{p}.embed.weight"), vec![embed, c_dim]));
        keys.push((format!("{p}.embed.bias"), vec![embed]));
    }
    let mut features = z_dim + if c_dim > 0 { embed } else { 0 };
    for i in 0..layers {
        keys.push((format!("{p}.fc{i}.weight"), vec![w_dim, features]));
        keys.push((format!("{p}.fc{i}.bias"), vec![w_dim]));
        features = w_dim;
    }
    keys.push((format!("{p}.w_avg"), vec![w_dim]));
}

fn synthesis_keys(keys: &mut Vec<(String, Vec<usize>)>, p: &str, arch: &SynthesisArch, w_dim: usize) {
    for (i, (&res, &ch)) in arch.resolutions.iter().zip(&arch.channels).enumerate() {
        let b = format!("{p}.b{res}");
        if i == 0 {
            keys.push((format!("{b}.const"), vec![ch, res, res]));
        } else {
            layer_keys(keys, &format!("{b}.conv0"), arch.channels[i - 1], ch, 3, w_dim, Some(res));
        }
        keys.push((format!("{b}.resample_filter"), vec![4, 4]));
        layer_keys(keys, &format!("{b}.conv1"), ch, ch, 3, w_dim, Some(res));
        torgb_keys(keys, &format!("{b}.torgb"), ch, arch.img_channels, w_dim);
    }
}

fn layer_keys(
    keys: &mut Vec<(String, Vec<usize>)>,
    p: &str,
    cin: usize,
    cout: usize,
    k: usize,
    w_dim: usize,
    noise_res: Option<usize>,
) {
    keys.push((format!("{p}.weight"), vec![cout, cin, k, k]));
    keys.push((format!("{p}.bias"), vec![cout]));
    keys.push((format!("{p}.affine.weight"), vec![cin, w_dim]));
    keys.push((format!("{p}.affine.bias"), vec![cin]));
    keys.push((format!("{p}.resample_filter"), vec![4, 4]));
    if let Some(r) = noise_res {
        keys.push((format!("{p}.noise_const"), vec![r, r]));
        keys.push((format!("{p}.noise_strength"), vec![]));
    }
}

fn torgb_keys(keys: &mut Vec<(String, Vec<usize>)>, p: &str, cin: usize, cout: usize, w_dim: usize) {
    keys.push((format!("{p}.weight"), vec![cout, cin, 1, 1]));
    keys.push((format!("{p}.bias"), vec![cout]));
    keys.push((format!("{p}.affine.weight"), vec![cin, w_dim]));
    keys.push((format!("{p}.affine.bias"), vec![cin]));
}
