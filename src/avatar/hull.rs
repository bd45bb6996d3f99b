//! Seeding Gaussians where the head model has no surface: the shoulders and torso of a bust capture, a hair volume
//! far from the scalp. GaussianAvatars binds every Gaussian to a head-model triangle, so on real captures the
//! torso has to be grown from the neck faces by densification, which a short schedule never finishes.
//!
//! The training views' foreground masks carve a visual hull on a voxel grid around the head (a voxel survives when
//! every view that sees it has it inside the mask). Each masked pixel of the first training timestep's views then
//! marches its ray to the first surviving voxel: the hull's surface facing the cameras, with the pixel's colour.
//! Surface points within `min_distance` of the head mesh are dropped (its own Gaussians cover them); a seeded sample
//! of the rest becomes new Gaussians (or SurFhead surfels) bound to their nearest triangle (`Avatar::add_bound_points`).

use glam::Vec3;
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use super::model::Avatar;
use super::seed_points::SeedError;
use super::subject::Subject;
use crate::data::point_cloud::bounds;
use crate::splat::Camera;

/// How the hull is carved and sampled (`[train.hull]`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HullConfig {
    /// Gaussians to add (0: off, GaussianAvatars' initialisation alone).
    pub points: usize,
    /// Voxel edge, metres.
    pub voxel: f32,
    /// Margin of the grid around the head mesh's box: sideways, below, above, in depth (metres).
    pub margin: [f32; 4],
    /// Surface points closer than this to a head-model vertex are left to the head's own Gaussians (metres).
    pub min_distance: f32,
    /// Mask value above which a pixel is foreground.
    pub mask_threshold: f32,
}

impl Default for HullConfig {
    fn default() -> Self {
        Self { points: 0, voxel: 0.006, margin: [0.25, 0.30, 0.05, 0.20], min_distance: 0.02, mask_threshold: 0.5 }
    }
}

/// One view's camera and foreground mask (\[H·W\], row-major) with its image (\[H·W·3\]).
#[derive(Debug, Clone, Copy)]
pub struct MaskedView<'a> {
    /// The camera.
    pub camera: &'a Camera,
    /// Foreground in \[0, 1\].
    pub mask: &'a [f32],
    /// Colours in \[0, 1\].
    pub rgb: &'a [f32],
}

/// A point of the hull's surface and the colour of the pixel it was seen through.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HullPoint {
    /// World position, metres.
    pub position: Vec3,
    /// RGB in \[0, 1\].
    pub colour: Vec3,
}

/// The voxel grid of the carved hull.
struct Grid {
    origin: Vec3,
    voxel: f32,
    dims: [usize; 3],
    occupied: Vec<bool>,
}

impl Grid {
    fn centre(&self, [i, j, k]: [usize; 3]) -> Vec3 {
        self.origin + (Vec3::new(i as f32, j as f32, k as f32) + 0.5) * self.voxel
    }

    fn index_of(&self, p: Vec3) -> Option<usize> {
        let q = (p - self.origin) / self.voxel;
        if q.min_element() < 0.0 {
            return None;
        }
        let [i, j, k] = [q.x as usize, q.y as usize, q.z as usize];
        (i < self.dims[0] && j < self.dims[1] && k < self.dims[2]).then(|| (k * self.dims[1] + j) * self.dims[0] + i)
    }
}

/// What [`seed_avatar`] did.
#[derive(Debug, Clone, PartialEq)]
pub enum Seeding {
    /// `points = 0`: nothing to do.
    Off,
    /// These points became Gaussians (appended after the avatar's own, in this order).
    Seeded(Vec<HullPoint>),
    /// Seeding does not apply; the reason, for a warning.
    Skipped(&'static str),
}

/// Seeds a fresh avatar of `subject` as `cfg` says: the hull carved by the training views of the first timestep and
/// seen from them, bound at that timestep, the sample drawn from a stream seeded by `seed`, as Gaussians or as
/// surfels, whichever the avatar is made of. Datasets without foreground masks (all-ones masks would carve nothing
/// and seed the grid's edge) are skipped.
pub fn seed_avatar(avatar: &mut Avatar, subject: &Subject, cfg: &HullConfig, seed: u64) -> Result<Seeding, SeedError> {
    if cfg.points == 0 {
        return Ok(Seeding::Off);
    }
    if subject.train_masks.iter().all(|m| m.iter().all(|&x| x >= 1.0)) {
        return Ok(Seeding::Skipped(
            "it needs foreground masks (fg_masks/); the dataset has none, so no Gaussians are seeded",
        ));
    }
    let Some(t0) = subject.train.iter().map(|v| v.timestep).min() else { return Ok(Seeding::Off) };
    let first: Vec<(&crate::avatar::train::View, &Vec<f32>)> =
        subject.train.iter().zip(&subject.train_masks).filter(|(v, _)| v.timestep == t0).collect();
    let rgb: Vec<Vec<f32>> =
        first.iter().map(|(v, _)| v.image.clone().try_into_vec_as::<f32>().expect("f32")).collect();
    let views: Vec<MaskedView> =
        first.iter().zip(&rgb).map(|((v, mask), rgb)| MaskedView { camera: &v.camera, mask, rgb }).collect();
    let params = avatar.head_params_at(&avatar.head_values(), t0);
    let head: Vec<Vec3> =
        crate::head::vertices_to_host(avatar.head.forward(&params)).into_iter().map(Vec3::from).collect();
    let points = hull_surface_points(&views, &head, cfg, &mut ChaCha8Rng::seed_from_u64(seed ^ 0x4855_4c4c));
    let seeds: Vec<(Vec3, Vec3)> = points.iter().map(|p| (p.position, p.colour)).collect();
    avatar.add_bound_points(&seeds, cfg.voxel, t0)?;
    Ok(Seeding::Seeded(points))
}

/// Surface points of the visual hull of `views` (carved by all of them, and their masked pixels marched), farther
/// than `min_distance` from every vertex of `head`, sampled down to `cfg.points`.
pub fn hull_surface_points(
    views: &[MaskedView],
    head: &[Vec3],
    cfg: &HullConfig,
    rng: &mut ChaCha8Rng,
) -> Vec<HullPoint> {
    if cfg.points == 0 || head.is_empty() {
        return Vec::new();
    }
    let grid = carve(views, head, cfg);
    let mut points: Vec<HullPoint> = views.iter().flat_map(|v| first_hits(&grid, v, cfg)).collect();
    let near_head = VertexBins::new(head, cfg.min_distance);
    points.retain(|p| !near_head.has_within(p.position, cfg.min_distance));
    dedupe_by_voxel(&grid, &mut points);
    points.shuffle(rng);
    points.truncate(cfg.points);
    points
}

/// Carves the grid: a voxel is kept when at least two views see it and each of them has it in the mask.
fn carve(views: &[MaskedView], head: &[Vec3], cfg: &HullConfig) -> Grid {
    let (lo, hi) = bounds(head);
    let [side, below, above, depth] = cfg.margin;
    let origin = Vec3::new(lo.x - side, lo.y - below, lo.z - depth);
    let top = Vec3::new(hi.x + side, hi.y + above, hi.z + depth);
    let dims = ((top - origin) / cfg.voxel).ceil().to_array().map(|d| d.max(1.0) as usize);
    let mut grid = Grid { origin, voxel: cfg.voxel, dims, occupied: Vec::new() };
    let n = dims[0] * dims[1] * dims[2];
    grid.occupied = (0..n)
        .into_par_iter()
        .map(|idx| {
            let (i, j, k) = (idx % dims[0], (idx / dims[0]) % dims[1], idx / (dims[0] * dims[1]));
            let p = grid.centre([i, j, k]);
            let mut seen = 0;
            for v in views {
                match mask_at(v, p) {
                    Some(m) if m < cfg.mask_threshold => return false,
                    Some(_) => seen += 1,
                    None => {}
                }
            }
            seen >= 2
        })
        .collect();
    grid
}

/// The mask value at the pixel `p` projects to, or `None` when it is behind the camera or outside the image.
fn mask_at(v: &MaskedView, p: Vec3) -> Option<f32> {
    let (x, y) = pixel_of(v.camera, p)?;
    Some(v.mask[y * v.camera.width as usize + x])
}

fn pixel_of(camera: &Camera, p: Vec3) -> Option<(usize, usize)> {
    let q = camera.world_to_camera.transform_point3(p);
    if q.z <= 1e-4 {
        return None;
    }
    let u = camera.fx * q.x / q.z + camera.cx;
    let v = camera.fy * q.y / q.z + camera.cy;
    let inside = u >= 0.0 && v >= 0.0 && u < camera.width as f32 && v < camera.height as f32;
    inside.then_some((u as usize, v as usize))
}

/// For every foreground pixel of `view` (every second row and column), the first occupied voxel along its ray.
fn first_hits(grid: &Grid, view: &MaskedView, cfg: &HullConfig) -> Vec<HullPoint> {
    let cam = view.camera;
    let (w, h) = (cam.width as usize, cam.height as usize);
    let to_world = cam.world_to_camera.inverse();
    let eye = to_world.transform_point3(Vec3::ZERO);
    // March from the eye up to twice the grid's diagonal-ish span past its centre (the seeding runs once per fit).
    let far = (grid.dims[0] + grid.dims[1] + grid.dims[2]) as f32 * grid.voxel;
    let near = ((grid.centre([grid.dims[0] / 2, grid.dims[1] / 2, grid.dims[2] / 2]) - eye).length() - far).max(0.0);
    let step = grid.voxel * 0.5;
    let pixels: Vec<(usize, usize)> = (0..h).step_by(2).flat_map(|y| (0..w).step_by(2).map(move |x| (x, y))).collect();
    pixels
        .into_par_iter()
        .filter(|&(x, y)| view.mask[y * w + x] >= cfg.mask_threshold)
        .filter_map(|(x, y)| {
            let d = Vec3::new((x as f32 + 0.5 - cam.cx) / cam.fx, (y as f32 + 0.5 - cam.cy) / cam.fy, 1.0);
            let dir = (to_world.transform_vector3(d)).normalize();
            let mut t = near;
            while t < near + 2.0 * far {
                let p = eye + dir * t;
                if grid.index_of(p).is_some_and(|i| grid.occupied[i]) {
                    let c = (y * w + x) * 3;
                    return Some(HullPoint {
                        position: p,
                        colour: Vec3::new(view.rgb[c], view.rgb[c + 1], view.rgb[c + 2]),
                    });
                }
                t += step;
            }
            None
        })
        .collect()
}

/// Keeps the first point of each voxel.
fn dedupe_by_voxel(grid: &Grid, points: &mut Vec<HullPoint>) {
    let mut taken = vec![false; grid.occupied.len()];
    points.retain(|p| match grid.index_of(p.position) {
        Some(i) if !taken[i] => {
            taken[i] = true;
            true
        }
        _ => false,
    });
}

/// Head vertices hashed into cubes of one radius, for the "near the head" test.
struct VertexBins {
    cell: f32,
    bins: std::collections::HashMap<[i32; 3], Vec<Vec3>>,
}

impl VertexBins {
    fn new(points: &[Vec3], cell: f32) -> Self {
        let cell = cell.max(1e-4);
        let mut bins: std::collections::HashMap<[i32; 3], Vec<Vec3>> = Default::default();
        for &p in points {
            bins.entry(Self::key(p, cell)).or_default().push(p);
        }
        Self { cell, bins }
    }

    fn key(p: Vec3, cell: f32) -> [i32; 3] {
        (p / cell).floor().to_array().map(|c| c as i32)
    }

    fn has_within(&self, p: Vec3, radius: f32) -> bool {
        let [x, y, z] = Self::key(p, self.cell);
        (-1..=1).any(|dx| {
            (-1..=1).any(|dy| {
                (-1..=1).any(|dz| {
                    self.bins.get(&[x + dx, y + dy, z + dz]).is_some_and(|b| b.iter().any(|q| q.distance(p) < radius))
                })
            })
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    /// A unit-less scene: a "head" sphere of radius 0.1 at the origin on a "torso" box below it.
    const BOX_LO: Vec3 = Vec3::new(-0.18, -0.40, -0.10);
    const BOX_HI: Vec3 = Vec3::new(0.18, -0.15, 0.10);

    fn hits_scene(eye: Vec3, dir: Vec3) -> bool {
        let b = eye.dot(dir);
        let sphere = b * b - (eye.length_squared() - 0.01) >= 0.0 && -b > 0.0;
        let inv = dir.recip();
        let (t0, t1) = ((BOX_LO - eye) * inv, (BOX_HI - eye) * inv);
        let (near, far) = (t0.min(t1).max_element(), t0.max(t1).min_element());
        sphere || (near <= far && far > 0.0)
    }

    /// Cameras on a frontal arc at 1 m and their exact masks.
    fn rig() -> Vec<(Camera, Vec<f32>, Vec<f32>)> {
        (0..9)
            .map(|i| {
                let az = (-60.0f32 + 15.0 * i as f32).to_radians();
                let eye = Vec3::new(az.sin(), -0.1, az.cos());
                let cam = Camera::look_at(eye, Vec3::new(0.0, -0.12, 0.0), Vec3::Y, 120, 100, 90.0, 90.0);
                let to_world = cam.world_to_camera.inverse();
                let mut mask = vec![0.0; 120 * 100];
                for y in 0..100 {
                    for x in 0..120 {
                        let d = Vec3::new((x as f32 + 0.5 - cam.cx) / cam.fx, (y as f32 + 0.5 - cam.cy) / cam.fy, 1.0);
                        let dir = to_world.transform_vector3(d).normalize();
                        mask[y * 120 + x] = f32::from(hits_scene(cam.center(), dir));
                    }
                }
                (cam, mask, vec![0.5; 120 * 100 * 3])
            })
            .collect()
    }

    #[test]
    fn the_hull_surface_lies_on_the_torso_facing_the_cameras_and_off_the_head() {
        let rig = rig();
        let views: Vec<MaskedView> = rig.iter().map(|(c, m, rgb)| MaskedView { camera: c, mask: m, rgb }).collect();
        // The head "mesh": points on the sphere.
        let head: Vec<Vec3> = (0..400)
            .map(|i| {
                let (u, v) =
                    ((i % 20) as f32 / 20.0 * std::f32::consts::TAU, (i / 20) as f32 / 19.0 * std::f32::consts::PI);
                Vec3::new(v.sin() * u.cos(), v.cos(), v.sin() * u.sin()) * 0.1
            })
            .collect();
        let cfg = HullConfig { points: 100_000, voxel: 0.01, ..HullConfig::default() };
        let points = hull_surface_points(&views, &head, &cfg, &mut ChaCha8Rng::seed_from_u64(1));
        assert!(points.len() > 300, "{} points", points.len());
        let mut on_surface = 0;
        for p in &points {
            let q = p.position;
            assert!(q.length() > 0.1 + cfg.min_distance - cfg.voxel, "{q} is on the head");
            let within = q.cmpge(BOX_LO - 0.015).all() && q.cmple(BOX_HI + 0.015).all();
            let on_front = (q.z - BOX_HI.z).abs() < 0.015;
            let on_top = (q.y - BOX_HI.y).abs() < 0.015;
            let on_side = (q.x.abs() - BOX_HI.x).abs() < 0.015;
            let on_a_face = within && (on_front || on_top || on_side);
            on_surface += usize::from(on_a_face);
            // Otherwise it is the hull's own excess in front of the flat front face: the wedge that cameras at most
            // 60° off its normal cannot carve, (half-width − |x|)·cot 60° deep.
            let wedge = (BOX_HI.x - q.x.abs()) / 60f32.to_radians().tan() + 0.015;
            let in_wedge = q.z > BOX_HI.z && q.z - BOX_HI.z < wedge && q.y > BOX_LO.y - 0.015 && q.y < BOX_HI.y + 0.015;
            assert!(on_a_face || in_wedge, "{q} is neither on a visible face of the torso nor in its uncarved wedge");
        }
        let fraction = on_surface as f32 / points.len() as f32;
        eprintln!(
            "{} points, {:.1} % on the torso's visible faces, the rest in the front wedge",
            points.len(),
            100.0 * fraction
        );
        assert!(fraction > 0.5, "only {fraction} of the points are on the torso's faces");
        // Sampling keeps exactly `points` and is seeded.
        let few = HullConfig { points: 50, ..cfg };
        let a = hull_surface_points(&views, &head, &few, &mut ChaCha8Rng::seed_from_u64(2));
        let b = hull_surface_points(&views, &head, &few, &mut ChaCha8Rng::seed_from_u64(2));
        assert_eq!(a.len(), 50);
        assert_eq!(a, b);
    }
}
