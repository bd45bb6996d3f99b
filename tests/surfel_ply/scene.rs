//! Random surfel scenes for the surfel PLY tests: clouds with well-conditioned Jacobians (reflections included),
//! cameras, the CPU surfel render on host data and per-channel image differences.

use avatarback::splat::surfel::cpu;
use avatarback::splat::surfel::{SurfelCloud, SurfelOptions, SurfelSetup};
use avatarback::splat::Camera;
use glam::{EulerRot, Mat3, Mat4, Quat, Vec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A seeded generator.
pub fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

/// A uniformly random rotation.
fn random_rotation(rng: &mut ChaCha8Rng) -> Mat3 {
    let q = Quat::from_xyzw(
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
    );
    Mat3::from_quat(q.normalize())
}

/// J = R₁·diag(d)·R₂ with d in [0.5, 1.8] (condition number ≤ 3.6), a reflection for about half of them.
fn random_jacobian(rng: &mut ChaCha8Rng) -> [f32; 9] {
    let d = Vec3::new(rng.random_range(0.5..1.8), rng.random_range(0.5..1.8), rng.random_range(0.5..1.8));
    let sign = if rng.random_bool(0.5) { -1.0 } else { 1.0 };
    let j = random_rotation(rng) * Mat3::from_diagonal(d * sign) * random_rotation(rng);
    j.transpose().to_cols_array()
}

/// `n` random surfels of SH degree `degree` in a ball of radius 0.8 around the origin, with random Jacobians
/// (row-major) when `with_j`.
pub fn random_cloud(rng: &mut ChaCha8Rng, n: usize, degree: u32, with_j: bool) -> SurfelCloud {
    let k = ((degree + 1) * (degree + 1)) as usize;
    let mut c = SurfelCloud { sh_degree: degree, ..Default::default() };
    for _ in 0..n {
        let p = loop {
            let p = Vec3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
            if p.length() < 1.0 {
                break p * 0.8;
            }
        };
        c.means.extend(p.to_array());
        c.quats.extend((0..4).map(|_| rng.random_range(-1.5f32..1.5)));
        c.log_scales.extend((0..2).map(|_| rng.random_range(-2.8f32..-1.6)));
        c.opacities.push(rng.random_range(-0.5..3.0));
        c.sh.extend((0..3).map(|_| rng.random_range(-1.5f32..1.5)));
        c.sh.extend((3..k * 3).map(|_| rng.random_range(-0.2f32..0.2)));
    }
    if with_j {
        c.jacobians = Some((0..n).flat_map(|_| random_jacobian(rng)).collect());
    }
    c
}

/// A camera 3 units from the origin, looking at it obliquely, with an off-centre principal point.
pub fn test_camera(width: u32, height: u32) -> Camera {
    let rotation = Quat::from_euler(EulerRot::YXZ, 0.5, -0.35, 0.15);
    Camera {
        width,
        height,
        fx: 0.9 * width as f32,
        fy: 0.9 * width as f32,
        cx: width as f32 / 2.0 + 0.3,
        cy: height as f32 / 2.0 - 0.2,
        world_to_camera: Mat4::from_rotation_translation(rotation, Vec3::new(0.1, -0.05, 3.0)),
    }
}

/// A camera at the origin looking down +z (world = camera axes).
pub fn origin_camera(width: u32, height: u32, f: f32) -> Camera {
    let (cx, cy) = (width as f32 / 2.0, height as f32 / 2.0);
    Camera { width, height, fx: f, fy: f, cx, cy, world_to_camera: Mat4::IDENTITY }
}

/// The background of [`host_image`].
pub const BACKGROUND: [f32; 3] = [0.1, 0.2, 0.3];

/// The CPU surfel render of `cloud` over [`BACKGROUND`]: H·W·10 channels.
pub fn host_image(cloud: &SurfelCloud, cam: &Camera, opts: &SurfelOptions) -> Vec<f32> {
    let setup = SurfelSetup::new(*cam, *opts, cloud.sh_coeffs(), cloud.jacobians.is_some());
    cpu::surfel_forward_host(&cloud.host(BACKGROUND), &setup).image
}

/// The channels of a surfel render.
#[derive(Debug, Clone, Copy)]
pub enum Channel {
    Rgb,
    Alpha,
    Depth,
    Normal,
    MedianDepth,
    Distortion,
}

impl Channel {
    /// Every channel.
    pub const ALL: [Channel; 6] =
        [Self::Rgb, Self::Alpha, Self::Depth, Self::Normal, Self::MedianDepth, Self::Distortion];

    /// The lanes of the channel in a pixel's 10 values.
    fn lanes(self) -> std::ops::Range<usize> {
        match self {
            Self::Rgb => 0..3,
            Self::Alpha => 3..4,
            Self::Depth => 4..5,
            Self::Normal => 5..8,
            Self::MedianDepth => 8..9,
            Self::Distortion => 9..10,
        }
    }
}

/// The largest and the mean absolute difference of one channel of two renders.
pub fn channel_diffs(a: &[f32], b: &[f32], ch: Channel) -> (f32, f32) {
    let (mut max, mut sum, mut count) = (0f32, 0f32, 0usize);
    for (pa, pb) in a.chunks_exact(10).zip(b.chunks_exact(10)) {
        for l in ch.lanes() {
            let d = (pa[l] - pb[l]).abs();
            max = max.max(d);
            sum += d;
            count += 1;
        }
    }
    (max, sum / count.max(1) as f32)
}

/// The rotation matrix of a quaternion (w, x, y, z), normalised first.
pub fn quat_matrix(q: [f32; 4]) -> Mat3 {
    Mat3::from_quat(Quat::from_xyzw(q[1], q[2], q[3], q[0]).normalize())
}
