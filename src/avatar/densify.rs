//! Adaptive density control with binding inheritance (docs/avatar.md §4.3), as a host-side plan.
//!
//! From the accumulated view-space gradient statistic, the world scales and the opacities, [`plan_densify`] decides
//! which Gaussians are cloned (small ones), split in two (large ones; parents removed) and pruned (transparent or,
//! once the screen-size test is on, too large), and returns the new row order as a list of source rows plus the
//! overridden means and log-scales of split children. Children and clones keep their parent's face; a face is never
//! emptied by pruning. Applying the plan to every parameter group (and zeroing the moments of new rows) is the
//! trainer's job, so this module is plain data and exactly testable.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// Thresholds of one densify-and-prune call.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DensifyParams {
    /// Average screen-space gradient norm at or above which a Gaussian is densified (GA: 0.0002).
    pub grad_threshold: f32,
    /// Clone when max world scale ≤ `percent_dense`·extent, split otherwise (GA: 0.01).
    pub percent_dense: f32,
    /// Scene extent E (1.1 × the largest distance of a training camera from their mean).
    pub extent: f32,
    /// Prune when opacity is below this (GA: 0.005).
    pub min_opacity: f32,
    /// When set, also prune Gaussians whose largest screen radius exceeds it (pixels) or whose max world scale
    /// exceeds `big_extent_factor`·extent (GA: 20 px once past the first opacity reset).
    pub max_screen_size: Option<f32>,
    /// World-size pruning factor (GA: 0.1).
    pub big_extent_factor: f32,
}

/// Per-Gaussian inputs, all of length N (vectors of length 3N for xyz quantities).
#[derive(Debug, Clone)]
pub struct DensifyInput<'a> {
    /// Accumulated gradient norm sum.
    pub grad_accum: &'a [f32],
    /// Number of views in which the Gaussian was visible.
    pub denom: &'a [f32],
    /// Largest screen radius seen (pixels).
    pub max_radii: &'a [f32],
    /// Local means [N·3].
    pub local_means: &'a [f32],
    /// Local rotations, w,x,y,z [N·4].
    pub local_quats: &'a [f32],
    /// Local log scales [N·3].
    pub local_log_scales: &'a [f32],
    /// Log scales per primitive: 3 for Gaussians, 2 for surfels (whose split samples stay in the disk's plane).
    pub scale_dims: usize,
    /// Logit opacities \[N\].
    pub logit_opacity: &'a [f32],
    /// Face scale k_f of each Gaussian's face on the current posed mesh \[N\].
    pub face_scale: &'a [f32],
    /// Face index of each Gaussian \[N\].
    pub binding: &'a [u32],
    /// Number of faces.
    pub faces: usize,
}

/// The new set of rows: row j of every group is old row `source[j]`, except the overrides.
#[derive(Debug, Clone, PartialEq)]
pub struct DensifyPlan {
    /// Old row each new row is copied from.
    pub source: Vec<usize>,
    /// Whether each new row is new (clone or split child: zero Adam moments) rather than kept.
    pub fresh: Vec<bool>,
    /// Local means of split children, by new row index.
    pub mean_overrides: Vec<(usize, [f32; 3])>,
    /// Local log scales of split children, by new row index (the first `scale_dims` entries are used).
    pub log_scale_overrides: Vec<(usize, [f32; 3])>,
    /// New binding.
    pub binding: Vec<u32>,
    /// Gaussians cloned (small ones under a high gradient).
    pub cloned: usize,
    /// Gaussians split (large ones under a high gradient).
    pub split: usize,
    /// Gaussians pruned (transparent, or too large on screen or in the world).
    pub pruned: usize,
}

/// One row as it moves through clone, split and prune.
#[derive(Debug, Clone, Copy)]
struct Row {
    source: usize,
    fresh: bool,
    mean: Option<[f32; 3]>,
    log_scale: Option<[f32; 3]>,
}

/// Number of children a split Gaussian becomes (GA: 2).
const SPLIT_CHILDREN: usize = 2;

/// Plans one densify-and-prune step. `rng` draws the split samples (in row order, so the plan is deterministic).
pub fn plan_densify(input: &DensifyInput, p: &DensifyParams, rng: &mut ChaCha8Rng) -> DensifyPlan {
    let n = input.binding.len();
    let avg_grad: Vec<f32> =
        (0..n).map(|i| if input.denom[i] > 0.0 { input.grad_accum[i] / input.denom[i] } else { 0.0 }).collect();
    let world_max: Vec<f32> = (0..n).map(|i| max_world_scale(input, i)).collect();
    let dense_limit = p.percent_dense * p.extent;
    let hot = |i: usize| avg_grad[i].is_finite() && avg_grad[i] >= p.grad_threshold;
    let clone_rows: Vec<usize> = (0..n).filter(|&i| hot(i) && world_max[i] <= dense_limit).collect();
    let split_rows: Vec<usize> = (0..n).filter(|&i| hot(i) && world_max[i] > dense_limit).collect();

    // Order as in GA: originals, clones, then all first children, then all second children; split parents removed.
    let mut rows: Vec<Row> = Vec::with_capacity(n + clone_rows.len() + split_rows.len() * SPLIT_CHILDREN);
    let split_set: Vec<bool> = mark(n, &split_rows);
    rows.extend((0..n).filter(|&i| !split_set[i]).map(|i| Row {
        source: i,
        fresh: false,
        mean: None,
        log_scale: None,
    }));
    rows.extend(clone_rows.iter().map(|&i| Row { source: i, fresh: true, mean: None, log_scale: None }));
    for _ in 0..SPLIT_CHILDREN {
        for &i in &split_rows {
            let (mean, log_scale) = split_child(input, i, rng);
            rows.push(Row { source: i, fresh: true, mean: Some(mean), log_scale: Some(log_scale) });
        }
    }

    let before_prune = rows.len();
    let rows = prune(rows, input, p);
    let pruned = before_prune - rows.len();
    let mut plan = DensifyPlan {
        source: Vec::with_capacity(rows.len()),
        fresh: Vec::with_capacity(rows.len()),
        mean_overrides: Vec::new(),
        log_scale_overrides: Vec::new(),
        binding: Vec::with_capacity(rows.len()),
        cloned: clone_rows.len(),
        split: split_rows.len(),
        pruned,
    };
    for (j, r) in rows.iter().enumerate() {
        plan.source.push(r.source);
        plan.fresh.push(r.fresh);
        plan.binding.push(input.binding[r.source]);
        if let Some(m) = r.mean {
            plan.mean_overrides.push((j, m));
        }
        if let Some(s) = r.log_scale {
            plan.log_scale_overrides.push((j, s));
        }
    }
    plan
}

fn mark(n: usize, rows: &[usize]) -> Vec<bool> {
    let mut m = vec![false; n];
    rows.iter().for_each(|&i| m[i] = true);
    m
}

/// max over axes of k_f·exp(s_local).
fn max_world_scale(input: &DensifyInput, i: usize) -> f32 {
    input.face_scale[i] * max_log_scale(log_scales_of(input, i)).exp()
}

/// The local log scales of primitive `i`.
fn log_scales_of<'a>(input: &DensifyInput<'a>, i: usize) -> &'a [f32] {
    let d = input.scale_dims;
    &input.local_log_scales[d * i..d * i + d]
}

/// The largest of a primitive's log scales.
fn max_log_scale(s: &[f32]) -> f32 {
    s.iter().fold(f32::NEG_INFINITY, |a, &b| a.max(b))
}

/// A split child: μ = R(q_local)·ε + μ_local with ε ~ N(0, diag(k_f·exp(s_local))) (GA's quirk: a world-scale
/// sample added in the local frame), s_local − ln(0.8·N).
fn split_child(input: &DensifyInput, i: usize, rng: &mut ChaCha8Rng) -> ([f32; 3], [f32; 3]) {
    let s = log_scales_of(input, i);
    let mu = &input.local_means[3 * i..3 * i + 3];
    let q = &input.local_quats[4 * i..4 * i + 4];
    // A surfel has no third axis: its children are sampled in the disk's plane (2DGS pads the std with 0).
    let std: [f32; 3] = [0, 1, 2].map(|a| s.get(a).map_or(0.0, |v| input.face_scale[i] * v.exp()));
    let eps: [f32; 3] = std.map(|sd| sd * standard_normal(rng));
    let r = quat_to_matrix(q);
    let mut mean = [0.0f32; 3];
    for a in 0..3 {
        mean[a] = mu[a] + r[a][0] * eps[0] + r[a][1] * eps[1] + r[a][2] * eps[2];
    }
    let shrink = (0.8 * SPLIT_CHILDREN as f32).ln();
    let mut scales = [0.0f32; 3];
    scales.iter_mut().zip(s).for_each(|(o, v)| *o = v - shrink);
    (mean, scales)
}

/// A standard normal sample by Box–Muller (explicit, so the stream is stable across `rand` versions).
pub fn standard_normal(rng: &mut ChaCha8Rng) -> f32 {
    let u1: f64 = 1.0 - rng.random::<f64>();
    let u2: f64 = rng.random::<f64>();
    ((-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()) as f32
}

/// Rotation matrix (row-major) of a w,x,y,z quaternion, normalised first.
pub fn quat_to_matrix(q: &[f32]) -> [[f32; 3]; 3] {
    let n = (q.iter().map(|v| v * v).sum::<f32>()).sqrt().max(1e-12);
    let (w, x, y, z) = (q[0] / n, q[1] / n, q[2] / n, q[3] / n);
    [
        [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)],
        [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)],
        [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)],
    ]
}

fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

/// Drops transparent (and, when enabled, oversized) rows, but never all rows of a face.
fn prune(rows: Vec<Row>, input: &DensifyInput, p: &DensifyParams) -> Vec<Row> {
    let doomed: Vec<bool> = rows.iter().map(|r| should_prune(r, input, p)).collect();
    let mut survivors = vec![0usize; input.faces];
    for (r, d) in rows.iter().zip(&doomed) {
        if !d {
            survivors[input.binding[r.source] as usize] += 1;
        }
    }
    rows.into_iter()
        .zip(doomed)
        .filter(|(r, d)| !d || survivors[input.binding[r.source] as usize] == 0)
        .map(|(r, _)| r)
        .collect()
}

fn should_prune(r: &Row, input: &DensifyInput, p: &DensifyParams) -> bool {
    let i = r.source;
    if sigmoid(input.logit_opacity[i]) < p.min_opacity {
        return true;
    }
    let Some(max_screen) = p.max_screen_size else { return false };
    // New rows have no screen statistics yet (GA resets them on densification).
    let radius = if r.fresh { 0.0 } else { input.max_radii[i] };
    let d = input.scale_dims;
    let own = log_scales_of(input, i);
    let max = r.log_scale.map_or_else(|| max_log_scale(own), |s| max_log_scale(&s[..d]));
    let world = input.face_scale[i] * max.exp();
    radius > max_screen || world > p.big_extent_factor * p.extent
}

/// Number of Gaussians bound to each face.
pub fn face_counts(binding: &[u32], faces: usize) -> Vec<u32> {
    let mut c = vec![0u32; faces];
    binding.iter().for_each(|&f| c[f as usize] += 1);
    c
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    struct Fixture {
        grad: Vec<f32>,
        denom: Vec<f32>,
        radii: Vec<f32>,
        means: Vec<f32>,
        quats: Vec<f32>,
        scales: Vec<f32>,
        opacity: Vec<f32>,
        k: Vec<f32>,
        binding: Vec<u32>,
    }

    impl Fixture {
        fn input(&self) -> DensifyInput<'_> {
            DensifyInput {
                grad_accum: &self.grad,
                denom: &self.denom,
                max_radii: &self.radii,
                local_means: &self.means,
                local_quats: &self.quats,
                local_log_scales: &self.scales,
                scale_dims: 3,
                logit_opacity: &self.opacity,
                face_scale: &self.k,
                binding: &self.binding,
                faces: 3,
            }
        }
    }

    /// Rows: 0 hot & small (clone), 1 hot & big (split), 2 cold, 3 transparent alone on face 2 (kept), 4 transparent.
    fn fixture() -> Fixture {
        let n = 5;
        Fixture {
            grad: vec![0.003, 0.003, 0.0, 0.0, 0.0],
            denom: vec![10.0, 10.0, 10.0, 1.0, 1.0],
            radii: vec![1.0; n],
            means: vec![0.0; 3 * n],
            quats: [1.0, 0.0, 0.0, 0.0].repeat(n),
            scales: vec![-6.0, -6.0, -6.0, 1.0, 1.0, 1.0, -6.0, -6.0, -6.0, -6.0, -6.0, -6.0, -6.0, -6.0, -6.0],
            opacity: vec![0.0, 0.0, 0.0, -9.0, -9.0],
            k: vec![0.01; n],
            binding: vec![0, 1, 1, 2, 0],
        }
    }

    fn params() -> DensifyParams {
        DensifyParams {
            grad_threshold: 0.0002,
            percent_dense: 0.01,
            extent: 1.0,
            min_opacity: 0.005,
            max_screen_size: None,
            big_extent_factor: 0.1,
        }
    }

    #[test]
    fn clone_split_prune_with_binding_inheritance() {
        let f = fixture();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let plan = plan_densify(&f.input(), &params(), &mut rng);
        // Kept 0, 2, 3 (4 pruned; 3 is the only one on face 2), clone of 0, two children of 1.
        assert_eq!(plan.source, vec![0, 2, 3, 0, 1, 1]);
        assert_eq!(plan.fresh, vec![false, false, false, true, true, true]);
        assert_eq!(plan.binding, vec![0, 1, 2, 0, 1, 1]);
        assert_eq!((plan.cloned, plan.split, plan.pruned), (1, 1, 1));
        let shrink = 1.6f32.ln();
        for (row, s) in &plan.log_scale_overrides {
            assert!(*row == 4 || *row == 5);
            assert!(s.iter().all(|v| (v - (1.0 - shrink)).abs() < 1e-6));
        }
        assert_eq!(plan.mean_overrides.len(), 2);
        // Every face still has a Gaussian, and counts follow the binding.
        assert_eq!(face_counts(&plan.binding, 3), vec![2, 3, 1]);
    }

    #[test]
    fn plans_are_deterministic_for_a_seed() {
        let f = fixture();
        let a = plan_densify(&f.input(), &params(), &mut ChaCha8Rng::seed_from_u64(7));
        let b = plan_densify(&f.input(), &params(), &mut ChaCha8Rng::seed_from_u64(7));
        assert_eq!(a, b);
        // The split children's positions are drawn from the stream: another seed moves them, nothing else.
        let c = plan_densify(&f.input(), &params(), &mut ChaCha8Rng::seed_from_u64(8));
        assert_ne!(a.mean_overrides, c.mean_overrides);
        assert_eq!((a.source, a.binding, a.log_scale_overrides), (c.source, c.binding, c.log_scale_overrides));
    }

    #[test]
    fn screen_size_pruning_spares_the_last_gaussian_of_a_face() {
        let mut f = fixture();
        f.radii = vec![50.0; 5];
        let p = DensifyParams { max_screen_size: Some(20.0), ..params() };
        let plan = plan_densify(&f.input(), &p, &mut ChaCha8Rng::seed_from_u64(1));
        // Old rows are all too large on screen; each face keeps its old rows when nothing else survives there.
        assert!(face_counts(&plan.binding, 3).iter().all(|&c| c > 0), "{:?}", plan.binding);
        // Without screen-size pruning only row 4 goes (transparent); with it, the too-large old rows of faces 0
        // and 1 go as well, since their new clone / split children survive there; row 3 is face 2's only one.
        let without = plan_densify(&f.input(), &params(), &mut ChaCha8Rng::seed_from_u64(1));
        assert_eq!(without.pruned, 1);
        assert!(plan.pruned > without.pruned, "screen-size pruning removed nothing: {plan:?}");
        assert!(plan.source.contains(&3) && !plan.binding.is_empty());
    }
}
