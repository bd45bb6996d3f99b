//! The CPU renderer (burn-flex and burn-ndarray): a tiled rasteriser in plain Rust, parallel over tiles with rayon.
//!
//! Pipeline: project every splat ([`math::project`]) → emit one (tile, depth) key per tile a splat touches →
//! sort → per-tile ranges → composite each tile front to back. Memory is proportional to the number of tile
//! intersections, never N × pixels. The backward replays every pixel back to front from its saved final
//! transmittance and last contributor, accumulates per-intersection gradients tile by tile, then reduces them per
//! splat in intersection order — a fixed order, so outputs and gradients are bitwise identical whatever the
//! number of threads.

use burn::backend::tensor::{FloatTensor, IntTensor};
use burn::backend::{read_sync, Backend, TensorMetadata};
use burn::prelude::TensorData;
use glam::{Vec2, Vec3};
use rayon::prelude::*;

use super::math::{self, ParamGrads, Projected, ProjectedGrad, SplatParams, PROJ_STRIDE, RASTER_GRAD_STRIDE};
use super::op::{RenderSetup, SplatGrads, SplatInputs, SplatState};
use super::{OUT_CHANNELS, TILE};

/// The splats' stored parameters, read back to host memory.
#[derive(Debug, Clone, Default)]
pub struct HostSplats {
    pub means: Vec<f32>,
    pub quats: Vec<f32>,
    pub log_scales: Vec<f32>,
    pub opacities: Vec<f32>,
    /// N·K·3.
    pub sh: Vec<f32>,
    pub background: [f32; 3],
    /// SH coefficients per channel.
    pub k: usize,
}

impl HostSplats {
    /// Number of splats.
    pub fn len(&self) -> usize {
        self.opacities.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.opacities.is_empty()
    }

    /// The parameters of splat `i`.
    pub fn params(&self, i: usize) -> SplatParams<'_> {
        let v3 = |v: &[f32]| Vec3::new(v[3 * i], v[3 * i + 1], v[3 * i + 2]);
        SplatParams {
            mean: v3(&self.means),
            quat: [self.quats[4 * i], self.quats[4 * i + 1], self.quats[4 * i + 2], self.quats[4 * i + 3]],
            log_scale: v3(&self.log_scales),
            logit_opacity: self.opacities[i],
            sh: &self.sh[i * self.k * 3..(i + 1) * self.k * 3],
        }
    }
}

/// The result of a CPU forward, in host memory.
#[derive(Debug, Clone, Default)]
pub struct HostForward {
    /// H·W·5: r, g, b, alpha, accumulated depth.
    pub image: Vec<f32>,
    pub radii: Vec<f32>,
    /// N·PROJ_STRIDE (zeros for culled splats).
    pub projected: Vec<f32>,
    pub isect_ids: Vec<u32>,
    /// tiles + 1.
    pub tile_offsets: Vec<u32>,
    pub final_t: Vec<f32>,
    /// Absolute end (exclusive) in `isect_ids` of the composited prefix, per pixel.
    pub last: Vec<u32>,
}

/// Gradients in host memory, laid out like the inputs.
#[derive(Debug, Clone, Default)]
pub struct HostGrads {
    pub means: Vec<f32>,
    pub quats: Vec<f32>,
    pub log_scales: Vec<f32>,
    pub opacities: Vec<f32>,
    pub sh: Vec<f32>,
    pub background: [f32; 3],
    /// ‖∂L/∂μ₂‖ in NDC units per splat.
    pub probe: Vec<f32>,
}

/// Projects every splat in parallel.
pub fn project_all(splats: &HostSplats, setup: &RenderSetup) -> Vec<Option<Projected>> {
    (0..splats.len()).into_par_iter().map(|i| math::project(&splats.params(i), setup)).collect()
}

/// The largest Gaussian power σ at which a splat of opacity `opacity` can still pass the alpha cut-off, with a
/// small margin so that this pre-test never disagrees with the exact one. Negative: the splat never passes.
fn max_power(opacity: f32, band: f32) -> f32 {
    let lowest = if band > 0.0 { math::ALPHA_THRESHOLD - band } else { math::ALPHA_THRESHOLD };
    if opacity > lowest {
        (opacity / lowest).ln() + 1e-3
    } else {
        -1.0
    }
}

/// The minimum of σ(μ₂ − p) over pixel centres p in the tile rectangle [x0, x1) × [y0, y1) (pixels), for the
/// positive-definite conic: 0 when μ₂ is inside, else the minimum over the four edges.
fn min_power_over_tile(xy: Vec2, conic: [f32; 3], x0: f32, x1: f32, y0: f32, y1: f32) -> f32 {
    let (dx_lo, dx_hi) = (xy.x - (x1 - 0.5), xy.x - (x0 + 0.5));
    let (dy_lo, dy_hi) = (xy.y - (y1 - 0.5), xy.y - (y0 + 0.5));
    if dx_lo <= 0.0 && dx_hi >= 0.0 && dy_lo <= 0.0 && dy_hi >= 0.0 {
        return 0.0;
    }
    let [a, b, c] = conic;
    let mut best = f32::INFINITY;
    for dx in [dx_lo, dx_hi] {
        let dy = (-b * dx / c).clamp(dy_lo, dy_hi);
        best = best.min(math::gaussian_power(conic, dx, dy));
    }
    for dy in [dy_lo, dy_hi] {
        let dx = (-b * dy / a).clamp(dx_lo, dx_hi);
        best = best.min(math::gaussian_power(conic, dx, dy));
    }
    best
}

/// Emits and sorts the (tile, depth) intersections; returns the splat index per intersection and the tile offsets.
/// A splat is emitted for each tile of its rectangle that it can reach with an alpha above the cut-off (an exact
/// ellipse–rectangle test), which leaves the image unchanged and skips the tiles it cannot affect.
pub fn sort_intersections(projected: &[Option<Projected>], setup: &RenderSetup) -> (Vec<u32>, Vec<u32>) {
    let (gw, gh) = setup.tile_grid();
    let band = setup.options.smooth_cutoff;
    let tile = TILE as f32;
    let per_splat: Vec<Vec<(u64, u32)>> = projected
        .par_iter()
        .enumerate()
        .map(|(i, p)| {
            let Some(p) = p else { return Vec::new() };
            let depth_bits = p.depth.to_bits() as u64;
            let limit = max_power(p.opacity, band);
            let mut keys = Vec::with_capacity(p.tile_count() as usize);
            for ty in p.rect[2]..p.rect[3] {
                for tx in p.rect[0]..p.rect[1] {
                    let (x0, y0) = (tx as f32 * tile, ty as f32 * tile);
                    if min_power_over_tile(p.xy, p.conic, x0, x0 + tile, y0, y0 + tile) > limit {
                        continue;
                    }
                    let tile_id = (ty * gw + tx) as u64;
                    keys.push(((tile_id << 32) | depth_bits, i as u32));
                }
            }
            keys
        })
        .collect();
    let mut keys: Vec<(u64, u32)> = per_splat.concat();
    keys.par_sort_unstable();
    let n_tiles = (gw * gh) as usize;
    let mut offsets = vec![0u32; n_tiles + 1];
    let mut cursor = 0usize;
    for (t, offset) in offsets.iter_mut().enumerate() {
        while cursor < keys.len() && ((keys[cursor].0 >> 32) as usize) < t {
            cursor += 1;
        }
        *offset = cursor as u32;
    }
    (keys.into_iter().map(|(_, id)| id).collect(), offsets)
}

/// A splat as the rasteriser reads it, gathered per tile for locality.
#[derive(Debug, Clone, Copy)]
struct LocalSplat {
    xy: Vec2,
    conic: [f32; 3],
    opacity: f32,
    color: [f32; 4],
    /// σ above which the splat is certainly cut off (see [`max_power`]).
    max_power: f32,
}

fn gather_tile(projected: &[f32], ids: &[u32], band: f32) -> Vec<LocalSplat> {
    ids.iter()
        .map(|&id| {
            let p = &projected[id as usize * PROJ_STRIDE..(id as usize + 1) * PROJ_STRIDE];
            LocalSplat {
                xy: Vec2::new(p[0], p[1]),
                conic: [p[2], p[3], p[4]],
                opacity: p[5],
                color: [p[6], p[7], p[8], p[9]],
                max_power: max_power(p[5], band),
            }
        })
        .collect()
}

/// Pixel rectangle of tile `t`: (x0, y0, x1, y1).
fn tile_pixels(t: usize, setup: &RenderSetup) -> (u32, u32, u32, u32) {
    let (gw, _) = setup.tile_grid();
    let (tx, ty) = (t as u32 % gw, t as u32 / gw);
    let (w, h) = (setup.camera.width, setup.camera.height);
    (tx * TILE, ty * TILE, ((tx + 1) * TILE).min(w), ((ty + 1) * TILE).min(h))
}

/// Alpha of `s` at pixel centre `p`, after the cut-off; `None` when skipped.
#[inline]
fn splat_alpha(s: &LocalSplat, p: Vec2, max_alpha: f32, band: f32) -> Option<(f32, f32, f32, f32, f32)> {
    let dx = s.xy.x - p.x;
    let dy = s.xy.y - p.y;
    let sigma = math::gaussian_power(s.conic, dx, dy);
    if !(sigma >= 0.0 && sigma <= s.max_power) {
        return None;
    }
    let g = (-sigma).exp();
    let raw = s.opacity * g;
    let alpha = raw.min(max_alpha);
    let (used, d_used) = math::cutoff(alpha, band)?;
    let d_raw = if raw > max_alpha { 0.0 } else { d_used };
    Some((used, d_raw, g, dx, dy))
}

/// One pixel's compositing result.
struct PixelOut {
    rgbad: [f32; OUT_CHANNELS],
    final_t: f32,
    last: u32,
}

fn composite_pixel(local: &[LocalSplat], start: u32, p: Vec2, bg: [f32; 3], setup: &RenderSetup) -> PixelOut {
    let opts = &setup.options;
    let mut t = 1.0f32;
    let mut acc = [0.0f32; 4];
    let mut last = start;
    for (j, s) in local.iter().enumerate() {
        let Some((alpha, ..)) = splat_alpha(s, p, opts.max_alpha, opts.smooth_cutoff) else { continue };
        let t_next = t * (1.0 - alpha);
        if math::stops(t_next, opts.stop_rule) {
            break;
        }
        let w = alpha * t;
        for c in 0..4 {
            acc[c] += s.color[c] * w;
        }
        t = t_next;
        last = start + j as u32 + 1;
    }
    PixelOut { rgbad: [acc[0] + t * bg[0], acc[1] + t * bg[1], acc[2] + t * bg[2], 1.0 - t, acc[3]], final_t: t, last }
}

/// Composites every tile; fills the image, final transmittance and last-contributor buffers.
pub fn rasterize_forward(
    projected: &[f32],
    isect_ids: &[u32],
    tile_offsets: &[u32],
    background: [f32; 3],
    setup: &RenderSetup,
) -> (Vec<f32>, Vec<f32>, Vec<u32>) {
    let (w, h) = (setup.camera.width as usize, setup.camera.height as usize);
    let n_tiles = tile_offsets.len() - 1;
    let tiles: Vec<Vec<(usize, PixelOut)>> = (0..n_tiles)
        .into_par_iter()
        .map(|t| {
            let (start, end) = (tile_offsets[t], tile_offsets[t + 1]);
            let local = gather_tile(projected, &isect_ids[start as usize..end as usize], setup.options.smooth_cutoff);
            let (x0, y0, x1, y1) = tile_pixels(t, setup);
            let mut out = Vec::with_capacity(((x1 - x0) * (y1 - y0)) as usize);
            for y in y0..y1 {
                for x in x0..x1 {
                    let p = Vec2::new(x as f32 + 0.5, y as f32 + 0.5);
                    out.push((y as usize * w + x as usize, composite_pixel(&local, start, p, background, setup)));
                }
            }
            out
        })
        .collect();
    let mut image = vec![0.0f32; w * h * OUT_CHANNELS];
    let mut final_t = vec![1.0f32; w * h];
    let mut last = vec![0u32; w * h];
    for (pix, out) in tiles.into_iter().flatten() {
        image[pix * OUT_CHANNELS..(pix + 1) * OUT_CHANNELS].copy_from_slice(&out.rgbad);
        final_t[pix] = out.final_t;
        last[pix] = out.last;
    }
    (image, final_t, last)
}

/// Prints the time since `start` under `label` when `AVATARBACK_PROFILE` is set, and restarts the clock.
fn stage(label: &str, start: &mut std::time::Instant) {
    if std::env::var_os("AVATARBACK_PROFILE").is_some() {
        eprintln!("splat cpu {label}: {:.1} ms", start.elapsed().as_secs_f64() * 1e3);
    }
    *start = std::time::Instant::now();
}

/// Full CPU forward on host data.
pub fn forward_host(splats: &HostSplats, setup: &RenderSetup) -> HostForward {
    let mut clock = std::time::Instant::now();
    let projected = project_all(splats, setup);
    stage("project", &mut clock);
    let (isect_ids, tile_offsets) = sort_intersections(&projected, setup);
    stage("sort", &mut clock);
    let mut packed = vec![0.0f32; splats.len() * PROJ_STRIDE];
    let mut radii = vec![0.0f32; splats.len()];
    for (i, p) in projected.iter().enumerate() {
        if let Some(p) = p {
            packed[i * PROJ_STRIDE..(i + 1) * PROJ_STRIDE].copy_from_slice(&p.pack());
            radii[i] = p.radius;
        }
    }
    let (image, final_t, last) = rasterize_forward(&packed, &isect_ids, &tile_offsets, splats.background, setup);
    stage("rasterize", &mut clock);
    HostForward { image, radii, projected: packed, isect_ids, tile_offsets, final_t, last }
}

/// Per-tile backward: gradients per intersection of the tile (RASTER_GRAD_STRIDE each) and of the background.
fn backward_tile(
    t: usize,
    fwd: &HostForward,
    grad_image: &[f32],
    background: [f32; 3],
    setup: &RenderSetup,
) -> (Vec<f32>, [f32; 3]) {
    let opts = &setup.options;
    let w = setup.camera.width as usize;
    let (start, end) = (fwd.tile_offsets[t] as usize, fwd.tile_offsets[t + 1] as usize);
    let local = gather_tile(&fwd.projected, &fwd.isect_ids[start..end], opts.smooth_cutoff);
    let mut grads = vec![0.0f32; local.len() * RASTER_GRAD_STRIDE];
    let mut d_bg = [0.0f32; 3];
    let (x0, y0, x1, y1) = tile_pixels(t, setup);
    for y in y0..y1 {
        for x in x0..x1 {
            let pix = y as usize * w + x as usize;
            let g = &grad_image[pix * OUT_CHANNELS..(pix + 1) * OUT_CHANNELS];
            let g_color = [g[0], g[1], g[2], g[4]];
            let g_alpha = g[3];
            let t_final = fwd.final_t[pix];
            for c in 0..3 {
                d_bg[c] += t_final * g[c];
            }
            let bg_dot = background[0] * g[0] + background[1] * g[1] + background[2] * g[2];
            let p = Vec2::new(x as f32 + 0.5, y as f32 + 0.5);
            let mut t_cur = t_final;
            let mut behind = [0.0f32; 4];
            let last = fwd.last[pix] as usize;
            for j in (0..last.saturating_sub(start)).rev() {
                let s = &local[j];
                let Some((alpha, d_raw, gauss, dx, dy)) = splat_alpha(s, p, opts.max_alpha, opts.smooth_cutoff) else {
                    continue;
                };
                let one_minus = 1.0 - alpha;
                t_cur /= one_minus;
                let weight = alpha * t_cur;
                let out = &mut grads[j * RASTER_GRAD_STRIDE..(j + 1) * RASTER_GRAD_STRIDE];
                let mut d_alpha = 0.0;
                for c in 0..4 {
                    d_alpha += (s.color[c] * t_cur - behind[c] / one_minus) * g_color[c];
                }
                for c in 0..3 {
                    out[6 + c] += weight * g_color[c];
                }
                out[9] += weight * g_color[3];
                d_alpha += t_final / one_minus * (g_alpha - bg_dot);
                let d_raw_alpha = d_alpha * d_raw;
                if d_raw_alpha != 0.0 {
                    let d_sigma = -s.opacity * gauss * d_raw_alpha;
                    out[5] += gauss * d_raw_alpha;
                    out[2] += 0.5 * dx * dx * d_sigma;
                    out[3] += dx * dy * d_sigma;
                    out[4] += 0.5 * dy * dy * d_sigma;
                    out[0] += d_sigma * (s.conic[0] * dx + s.conic[1] * dy);
                    out[1] += d_sigma * (s.conic[1] * dx + s.conic[2] * dy);
                }
                for c in 0..4 {
                    behind[c] += s.color[c] * weight;
                }
            }
        }
    }
    (grads, d_bg)
}

/// Full CPU backward on host data.
pub fn backward_host(splats: &HostSplats, fwd: &HostForward, grad_image: &[f32], setup: &RenderSetup) -> HostGrads {
    let n = splats.len();
    let mut clock = std::time::Instant::now();
    let n_tiles = fwd.tile_offsets.len() - 1;
    let per_tile: Vec<(Vec<f32>, [f32; 3])> =
        (0..n_tiles).into_par_iter().map(|t| backward_tile(t, fwd, grad_image, splats.background, setup)).collect();

    stage("rasterize backward", &mut clock);
    // Reduce per splat in intersection order (deterministic).
    let mut raster = vec![0.0f32; n * RASTER_GRAD_STRIDE];
    let mut background = [0.0f32; 3];
    for (t, (grads, d_bg)) in per_tile.iter().enumerate() {
        let start = fwd.tile_offsets[t] as usize;
        for (j, g) in grads.chunks_exact(RASTER_GRAD_STRIDE).enumerate() {
            let id = fwd.isect_ids[start + j] as usize;
            for (acc, v) in raster[id * RASTER_GRAD_STRIDE..(id + 1) * RASTER_GRAD_STRIDE].iter_mut().zip(g) {
                *acc += v;
            }
        }
        for c in 0..3 {
            background[c] += d_bg[c];
        }
    }

    stage("reduce", &mut clock);
    let k3 = splats.k * 3;
    let (half_w, half_h) = (setup.camera.width as f32 * 0.5, setup.camera.height as f32 * 0.5);
    // SH gradients are written in place, one K·3 chunk per splat; the rest is collected per splat.
    let mut sh = vec![0.0f32; n * k3];
    let per_splat: Vec<(ParamGrads, f32)> = sh
        .par_chunks_mut(k3)
        .enumerate()
        .map(|(i, d_sh)| {
            if fwd.radii[i] <= 0.0 {
                return (ParamGrads::default(), 0.0);
            }
            let g = ProjectedGrad::unpack(&raster[i * RASTER_GRAD_STRIDE..(i + 1) * RASTER_GRAD_STRIDE]);
            let pg = math::project_backward(&splats.params(i), setup, &g, d_sh);
            let probe = ((g.xy.x * half_w).powi(2) + (g.xy.y * half_h).powi(2)).sqrt();
            (pg, probe)
        })
        .collect();

    let mut out = HostGrads {
        means: Vec::with_capacity(n * 3),
        quats: Vec::with_capacity(n * 4),
        log_scales: Vec::with_capacity(n * 3),
        opacities: Vec::with_capacity(n),
        sh,
        background,
        probe: Vec::with_capacity(n),
    };
    for (pg, probe) in per_splat {
        out.means.extend_from_slice(&pg.mean.to_array());
        out.quats.extend_from_slice(&pg.quat);
        out.log_scales.extend_from_slice(&pg.log_scale.to_array());
        out.opacities.push(pg.logit_opacity);
        out.probe.push(probe);
    }
    stage("project backward", &mut clock);
    out
}

// ---- burn glue -------------------------------------------------------------------------------------------------

fn read_floats<B: Backend>(t: FloatTensor<B>) -> Vec<f32> {
    read_sync(B::float_into_data(t)).expect("read float tensor").try_into_vec_as::<f32>().expect("float data")
}

fn read_ints<B: Backend>(t: IntTensor<B>) -> Vec<u32> {
    let v = read_sync(B::int_into_data(t)).expect("read int tensor").try_into_vec_as::<i64>().expect("int data");
    v.into_iter().map(|x| x as u32).collect()
}

fn floats<B: Backend>(v: Vec<f32>, shape: Vec<usize>, device: &burn::backend::tensor::Device<B>) -> FloatTensor<B> {
    B::float_from_data(TensorData::new(v, shape), device)
}

fn ints<B: Backend>(v: Vec<u32>, device: &burn::backend::tensor::Device<B>) -> IntTensor<B> {
    let n = v.len();
    let v: Vec<i32> = v.into_iter().map(|x| x as i32).collect();
    B::int_from_data(TensorData::new(v, [n]), device)
}

/// Reads the op inputs into host memory.
pub fn read_inputs<B: Backend>(inputs: SplatInputs<B>, sh_coeffs: usize) -> HostSplats {
    let bg = read_floats::<B>(inputs.background);
    HostSplats {
        means: read_floats::<B>(inputs.means),
        quats: read_floats::<B>(inputs.quats),
        log_scales: read_floats::<B>(inputs.log_scales),
        opacities: read_floats::<B>(inputs.opacities),
        sh: read_floats::<B>(inputs.sh),
        background: [bg[0], bg[1], bg[2]],
        k: sh_coeffs,
    }
}

/// The op's forward on a CPU backend.
pub fn forward<B: Backend>(inputs: SplatInputs<B>, setup: &RenderSetup) -> SplatState<B> {
    let device = inputs.means.device();
    let mut clock = std::time::Instant::now();
    let host = read_inputs::<B>(inputs, setup.sh_coeffs);
    stage("read inputs", &mut clock);
    let f = forward_host(&host, setup);
    let (w, h) = (setup.camera.width as usize, setup.camera.height as usize);
    let n = host.len();
    let state = SplatState {
        image: floats::<B>(f.image, vec![h, w, OUT_CHANNELS], &device),
        radii: floats::<B>(f.radii, vec![n], &device),
        projected: floats::<B>(f.projected, vec![n, PROJ_STRIDE], &device),
        isect_ids: ints::<B>(f.isect_ids, &device),
        tile_offsets: ints::<B>(f.tile_offsets, &device),
        final_t: floats::<B>(f.final_t, vec![h * w], &device),
        last: ints::<B>(f.last, &device),
    };
    stage("write outputs", &mut clock);
    state
}

/// The op's backward on a CPU backend.
pub fn backward<B: Backend>(
    inputs: SplatInputs<B>,
    state: SplatState<B>,
    grad_image: FloatTensor<B>,
    setup: &RenderSetup,
) -> SplatGrads<B> {
    let device = inputs.means.device();
    let host = read_inputs::<B>(inputs, setup.sh_coeffs);
    let fwd = HostForward {
        image: Vec::new(),
        radii: read_floats::<B>(state.radii),
        projected: read_floats::<B>(state.projected),
        isect_ids: read_ints::<B>(state.isect_ids),
        tile_offsets: read_ints::<B>(state.tile_offsets),
        final_t: read_floats::<B>(state.final_t),
        last: read_ints::<B>(state.last),
    };
    let grad_image = read_floats::<B>(grad_image);
    let g = backward_host(&host, &fwd, &grad_image, setup);
    let n = host.len();
    SplatGrads {
        means: floats::<B>(g.means, vec![n, 3], &device),
        quats: floats::<B>(g.quats, vec![n, 4], &device),
        log_scales: floats::<B>(g.log_scales, vec![n, 3], &device),
        opacities: floats::<B>(g.opacities, vec![n], &device),
        sh: floats::<B>(g.sh, vec![n, host.k, 3], &device),
        background: floats::<B>(g.background.to_vec(), vec![3], &device),
        probe: floats::<B>(g.probe, vec![n], &device),
    }
}
